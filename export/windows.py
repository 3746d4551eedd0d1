"""Raw force windows for calibration (training split) and parity (test split), deterministic.

Windows are in sensor units and in the model's input order (``reverse_input``), i.e.
exactly what the deployed model takes. Calibration takes ``n`` windows evenly spaced over
all stride-1 training windows (no random generator), so an export is reproducible.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from flapinv.data.dataset import Dataset
from flapinv.data.windowing import WindowedEvents
from flapinv.errors import FlapinvError
from flapinv.train.config import TrainConfig


@dataclass
class WindowSet:
    """Windows x [N, H, F] (raw), targets y [N, T, 3] (rad), and where each came from."""

    x: np.ndarray
    y: np.ndarray
    events: np.ndarray
    starts: np.ndarray

    def digest(self) -> str:
        """sha256 of the window index table and the window data (identifies the set in reports)."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(np.stack([self.events, self.starts], 1).astype(np.int64)).tobytes())
        h.update(np.ascontiguousarray(self.x).tobytes())
        return h.hexdigest()


def _windowed(cfg: TrainConfig, ds: Dataset, events: list[int], stride: int) -> WindowedEvents:
    return WindowedEvents(
        [ds.events[i] for i in events],
        feature_win=cfg.feature_win,
        target_win=cfg.target_win,
        intersect=cfg.intersect,
        stride=stride,
        reverse_input=cfg.reverse_input,
    )


def split_windows(cfg: TrainConfig, ds: Dataset, events: list[int], stride: int, limit: int | None = None) -> WindowSet:
    """All windows of ``events`` at ``stride`` (evenly thinned to ``limit`` if given)."""
    if not events:
        raise FlapinvError("data.json: the split has no events; re-run training with a larger split")
    w = _windowed(cfg, ds, list(events), stride)
    idx = np.arange(len(w))
    if limit is not None and limit < len(w):
        idx = np.unique(np.linspace(0, len(w) - 1, limit).round().astype(np.int64))
    x, y = w.gather(idx)
    ev = np.asarray(events, dtype=np.int64)[w.index[idx, 0]]
    return WindowSet(x, y, ev, w.index[idx, 1].copy())


def calibration_windows(cfg: TrainConfig, ds: Dataset, train_events: list[int], n: int) -> WindowSet:
    """``n`` training windows, evenly spaced over every stride-1 training window."""
    if n < 1:
        raise FlapinvError(f"--calibration {n}: needs at least 1 window")
    return split_windows(cfg, ds, train_events, stride=1, limit=n)
