r"""Sliding windows over events, with the paper's parameter names, built lazily.

Parameters: ``feature_win`` (H), ``target_win`` (T), ``intersect`` (I), ``stride``
(default 1), ``reverse_input`` (default True). The model learns p(K_t | F_t … F_{t+H−1}):
the input is the force window that *starts* at sample t, the target is the kinematics
from t on. For an event of length L with forces F(·) and kinematics K(·):

- input   x[i] = F(t + H − 1 − i)  if ``reverse_input`` else F(t + i),   i = 0 … H−1;
- target  y[j] = K(t + I − 1 + j),                                      j = 0 … T−1;
- valid t: t ≥ max(0, 1 − I), t + H ≤ L and t + I − 1 + T ≤ L; t runs from the first
  valid value in steps of ``stride``.

With ``reverse_input`` the last input step x[H−1] is F(t), the sample next to the target
time: this is the official code's ``flip_history``. With I = 1 the target is K(t) (aligned
with x[H−1]); with I = 0 it is K(t − 1), one sample before the window.

Number of windows (stride 1): t ∈ [max(0, 1−I), min(L−H, L−T−I+1)]. For I ≤ 1 and T = 1
this is L − H + I windows = the official count L − H + I − T + 1 (I=1 → L−H+1, I=0 → L−H).

Exact mapping to the official code (Hadar933/AdaptiveSpectrumLayer, ``flip_history=True``):
the official loader reverses each whole event, f'(s) = F(L−1−s), k'(s) = K(L−1−s), and
window w (w = 0, 1, …) takes features f'[w : w+H] and target k'[w+H−I : w+H−I+T]. In
original time, with t = L − H − w:

- official x[i] = f'(w + i) = F(L−1−w−i) = F(t + H − 1 − i)   → our reversed input at t;
- official y[j] = k'(w+H−I+j) = K(t + I − 1 − j)             → our y[j] for j = 0;
- official valid w ∈ [0, L−H−T+I]  ⇔  t ∈ [T−I, L−H].

So for T = 1 our window at t is exactly the official window w = L − H − t (same input,
same target, same set of windows; only the order of windows differs). For T > 1 the
official targets run *backward* in time from K(t+I−1) (y[j] = K(t+I−1−j)), ours run
forward (y[j] = K(t+I−1+j)); the first target step is the same, and the sets of valid t
differ (official needs t ≥ T−I, ours t + I − 1 + T ≤ L), so the counts differ as well:
official L − H + I − T + 1, ours min(L−H, L−T−I+1) − max(0, 1−I) + 1. Without
``flip_history`` the official input is F(t … t+H−1) in forward order, our
``reverse_input=False``; the official target is then K(t+H−I+j), i.e. after the window.
We keep the causal-at-the-start definition above for both settings.

Windows are never materialised: :class:`WindowedEvents` keeps the events concatenated and
an int index table of (event, t); :meth:`WindowedEvents.gather` builds a batch with one
fancy-indexing operation.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import numpy as np

from flapinv.data.dataset import Dataset, Event
from flapinv.errors import FlapinvError

log = logging.getLogger(__name__)


def _check_int(name: str, value: Any, minimum: int | None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise FlapinvError(f"{name}={value!r} must be an integer")
    if minimum is not None and value < minimum:
        raise FlapinvError(f"{name}={value} must be at least {minimum}")
    return int(value)


def window_starts(
    length: int, feature_win: int, target_win: int = 1, intersect: int = 1, stride: int = 1
) -> np.ndarray:
    """The valid window start times t (int64) for one event of ``length`` samples."""
    t_min = max(0, 1 - intersect)
    t_max = min(length - feature_win, length - target_win - intersect + 1)
    if t_max < t_min:
        return np.zeros(0, dtype=np.int64)
    return np.arange(t_min, t_max + 1, stride, dtype=np.int64)


def min_event_length(feature_win: int, target_win: int = 1, intersect: int = 1) -> int:
    """The shortest event that yields at least one window."""
    return max(0, 1 - intersect) + max(feature_win, target_win + intersect - 1)


class WindowedEvents:
    """All (input, target) windows of a list of events, indexed lazily.

    ``events`` are :class:`Event` objects (forces [L_e, M], kinematics [L_e, 3]); use
    :meth:`from_arrays` for plain arrays and :meth:`from_dataset` for a dataset. Window k
    is ``index[k] = (event, t)`` with ``event`` the position in ``events``; windows are
    ordered by event, then by t. Items are float32 numpy arrays x [H, M], y [T, 3] (a torch
    ``DataLoader`` collates them into tensors). Events too short for one window are
    skipped: see ``skipped_events``.
    """

    def __init__(
        self,
        events: Sequence[Event],
        *,
        feature_win: int,
        target_win: int = 1,
        intersect: int = 1,
        stride: int = 1,
        reverse_input: bool = True,
    ) -> None:
        self.feature_win = _check_int("feature_win", feature_win, 1)
        self.target_win = _check_int("target_win", target_win, 1)
        self.intersect = _check_int("intersect", intersect, None)
        self.stride = _check_int("stride", stride, 1)
        self.reverse_input = bool(reverse_input)
        if len(events) == 0:
            raise FlapinvError("no events to window; give at least one event")
        f_list = [np.asarray(e.forces, dtype=np.float32) for e in events]
        k_list = [np.asarray(e.kinematics, dtype=np.float32) for e in events]
        for e, (f, k) in enumerate(zip(f_list, k_list)):
            if f.ndim != 2 or k.ndim != 2 or f.shape[0] != k.shape[0]:
                raise FlapinvError(
                    f"event {e}: forces {tuple(f.shape)} and kinematics {tuple(k.shape)} must be "
                    "[L, M] and [L, C] with the same L"
                )
        widths = {f.shape[1] for f in f_list}
        if len(widths) != 1:
            raise FlapinvError(f"events have different numbers of force channels {sorted(widths)}")
        self.n_events = len(f_list)
        self.lengths = np.array([f.shape[0] for f in f_list], dtype=np.int64)
        self.offsets = np.zeros(self.n_events + 1, dtype=np.int64)
        np.cumsum(self.lengths, out=self.offsets[1:])
        self._forces = np.ascontiguousarray(np.concatenate(f_list, axis=0))
        self._kinematics = np.ascontiguousarray(np.concatenate(k_list, axis=0))

        starts = [
            window_starts(int(L), self.feature_win, self.target_win, self.intersect, self.stride) for L in self.lengths
        ]
        counts = np.array([s.size for s in starts], dtype=np.int64)
        self.skipped_events: list[int] = [int(e) for e in np.flatnonzero(counts == 0)]
        if counts.sum() == 0:
            need = min_event_length(self.feature_win, self.target_win, self.intersect)
            raise FlapinvError(
                f"feature_win={self.feature_win} is longer than every event (max length "
                f"{int(self.lengths.max())}; a window with target_win={self.target_win}, "
                f"intersect={self.intersect} needs {need} samples); lower feature_win"
            )
        if self.skipped_events:
            log.warning(
                "%d of %d events are shorter than one window and were skipped",
                len(self.skipped_events),
                self.n_events,
            )
        self._window_offsets = np.zeros(self.n_events + 1, dtype=np.int64)
        np.cumsum(counts, out=self._window_offsets[1:])
        event_ids = np.repeat(np.arange(self.n_events, dtype=np.int64), counts)
        self.index = np.stack([event_ids, np.concatenate(starts)], axis=1)
        self.index.setflags(write=False)
        if self.reverse_input:
            self._x_steps = np.arange(self.feature_win - 1, -1, -1, dtype=np.int64)
        else:
            self._x_steps = np.arange(self.feature_win, dtype=np.int64)
        self._y_steps = np.arange(self.target_win, dtype=np.int64) + (self.intersect - 1)

    @classmethod
    def from_arrays(
        cls,
        forces: Sequence[np.ndarray],
        kinematics: Sequence[np.ndarray],
        **window_args: Any,
    ) -> WindowedEvents:
        """Windows over per-event arrays ``forces[e]`` [L_e, M] and ``kinematics[e]`` [L_e, 3]."""
        if len(forces) != len(kinematics):
            raise FlapinvError(
                f"{len(forces)} force events but {len(kinematics)} kinematic events; give one of each per event"
            )
        return cls([Event(f, k) for f, k in zip(forces, kinematics)], **window_args)

    @classmethod
    def from_dataset(
        cls,
        dataset: Dataset,
        indices: Sequence[int] | None = None,
        **window_args: Any,
    ) -> WindowedEvents:
        """Windows over ``dataset`` (or its events at ``indices``, in that order)."""
        events = dataset.events if indices is None else [dataset.events[int(i)] for i in indices]
        return cls(events, **window_args)

    @property
    def n_skipped(self) -> int:
        """How many events were too short for a single window."""
        return len(self.skipped_events)

    @property
    def n_force_channels(self) -> int:
        return int(self._forces.shape[1])

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def __getitem__(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Window ``k`` as (x [H, M], y [T, 3]) float32."""
        n = len(self)
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise TypeError(f"window index must be an integer, got {type(k).__name__}")
        if not -n <= k < n:
            raise IndexError(f"window {k} out of range for {n} windows")
        x, y = self.gather(np.array([k % n]))
        return x[0], y[0]

    def gather(self, indices: Sequence[int] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Windows at ``indices`` as x [B, H, M] and y [B, T, 3], float32, in one gather."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        n = len(self)
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise IndexError(f"window indices must lie in [0, {n}); got {idx.min()}..{idx.max()}")
        ev, t = self.index[idx, 0], self.index[idx, 1]
        base = self.offsets[ev] + t
        x = self._forces[base[:, None] + self._x_steps[None, :]]
        y = self._kinematics[base[:, None] + self._y_steps[None, :]]
        return x, y

    def event_window_slices(self) -> list[slice]:
        """For each event, the slice of window indices it owns (empty for skipped events)."""
        w = self._window_offsets
        return [slice(int(w[e]), int(w[e + 1])) for e in range(self.n_events)]

    def event_windows(self, event: int) -> tuple[np.ndarray, np.ndarray]:
        """All windows of one event, in time order (for per-event evaluation)."""
        if not 0 <= event < self.n_events:
            raise IndexError(f"event {event} out of range for {self.n_events} events")
        s = self.event_window_slices()[event]
        return self.gather(np.arange(s.start, s.stop))

    def target_starts(self, indices: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
        """Sample index (within its event) of the first target step, per window [B] (all if None)."""
        t = self.index[:, 1] if indices is None else self.index[np.asarray(indices, dtype=np.int64), 1]
        return t + (self.intersect - 1)
