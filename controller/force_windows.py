"""Allocated per-wing targets → the force window the inverse model consumes.

A target is one wing's wingbeat-mean lift (N) inside its envelope. Its force window is H samples
× the four cell channels at the dataset rate, in forward time order, built from the steady
waveform templates of :mod:`flapinv.controller.characterization`: the two templates whose mean lifts
bracket the target are blended linearly (same frequency and K, so the blend is phase-coherent),
and the blend is shifted by a constant per channel so that its wingbeat mean equals the target's
mean cell readings exactly (the mean cells interpolated the same way). The window is the
periodic waveform sampled at the window's own times and wingbeat phases.

Tolerance (stated and tested): the template's wingbeat mean equals the target to 1e-12 N per
channel (float64 arithmetic); the float32 window's mean over its first whole wingbeat equals it
within 1 % of the channel's peak-to-peak (a wingbeat is not an integer number of samples).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from flapinv.controller.characterization import WingCharacterization
from flapinv.controller.window_c import PhaseWindows, blend

Array = np.ndarray

MEAN_TOLERANCE_N = 1e-12
WINDOW_MEAN_TOLERANCE = 0.01


@dataclass(frozen=True)
class ForceWindows:
    """Force windows of ``feature_win`` samples at ``fs`` Hz from one wing characterization."""

    characterization: WingCharacterization
    fs: float
    feature_win: int

    def target_cells(self, lift: float) -> Array:
        """Mean cell readings [4] (N) of a wing producing mean ``lift`` (N)."""
        j, lam = self.characterization.bracket(lift)
        m = self.characterization.mean_cells
        return (1.0 - lam) * m[j] + lam * m[j + 1]

    def waveform(self, lift: float) -> Array:
        """One wingbeat [P, 4] (N) at phases k/P whose mean is exactly :meth:`target_cells`."""
        j, lam = self.characterization.bracket(lift)
        w = self.characterization.cell_waveforms
        blend = (1.0 - lam) * w[j] + lam * w[j + 1]
        return blend + (self.target_cells(lift) - blend.mean(axis=0))

    def window(self, lift: float, t_start: float, t_beat: float) -> Array:
        """The window [H, 4] float32 starting at absolute time ``t_start`` (s); wingbeat phase 0
        at ``t_beat`` (s)."""
        wave = self.waveform(lift)
        p = wave.shape[0]
        t = t_start + np.arange(self.feature_win) / self.fs
        phase = np.mod((t - t_beat) * self.characterization.flap_hz, 1.0) * p
        k0 = np.floor(phase).astype(np.int64) % p
        frac = (phase - np.floor(phase))[:, None]
        return ((1.0 - frac) * wave[k0] + frac * wave[(k0 + 1) % p]).astype(np.float32)

    def windows(self, lifts: Array, starts: Array, t_beat: float) -> Array:
        """Windows for every wing and start time: [len(lifts) · len(starts), H, 4], wing-major;
        the same numbers as :meth:`window` per pair, one waveform per wing and one phase grid
        for all starts; in C (:mod:`flapinv.controller.window_c`, the same float64 steps,
        bit-identical) when gcc is available, else :meth:`windows_numpy`."""
        return self.keyed_windows(lifts, starts, t_beat)[0]

    def keyed_windows(self, lifts: Array, starts: Array, t_beat: float) -> tuple[Array, list[int] | None]:
        """:meth:`windows` and their :func:`~flapinv.controller.window_c.row_keys` (None on the
        numpy path), made in one C call."""
        kernel = self._kernel
        if not kernel.available():
            return self.windows_numpy(lifts, starts, t_beat), None
        rows, weights = self._brackets(lifts)
        waves = None if kernel.c_blend else self._waveforms_numpy(rows, weights)
        return kernel(rows, weights, starts, t_beat, waves)

    @cached_property
    def _kernel(self) -> PhaseWindows:
        c = self.characterization
        return PhaseWindows(c.cell_waveforms, c.mean_cells, self.feature_win, self.fs, c.flap_hz)

    def windows_numpy(self, lifts: Array, starts: Array, t_beat: float) -> Array:
        """:meth:`windows` in numpy (the reference the C resampling is tested against)."""
        starts = np.asarray(starts, dtype=np.float64)
        p = self.characterization.cell_waveforms.shape[1]
        t = starts[:, None] + np.arange(self.feature_win) / self.fs
        phase = np.mod((t - t_beat) * self.characterization.flap_hz, 1.0) * p
        k0 = np.floor(phase).astype(np.int64) % p
        k1 = (k0 + 1) % p
        frac = (phase - np.floor(phase))[..., None]
        out = np.empty((len(lifts), len(starts), self.feature_win, 4), dtype=np.float32)
        for i, wave in enumerate(self._waveforms_numpy(*self._brackets(lifts))):
            out[i] = (1.0 - frac) * wave[k0] + frac * wave[k1]
        return out.reshape(-1, self.feature_win, 4)

    def _waveforms(self, lifts: Array) -> Array:
        """:meth:`waveform` of every lift [n, P, 4] (the same arithmetic, brackets in plain floats;
        the blend in C when available, :func:`flapinv.controller.window_c.blend`)."""
        rows, weights = self._brackets(lifts)
        c = self.characterization
        fast = blend(c.cell_waveforms, c.mean_cells, rows, weights)
        return self._waveforms_numpy(rows, weights) if fast is None else fast

    def _brackets(self, lifts: Array) -> tuple[Array, Array]:
        """The template row below each lift (clipped to the grid) and its blend weight."""
        grid = self._grid
        lo, hi, last = grid[0], grid[-1], len(grid) - 2
        js, lams = [], []
        for lift in lifts:
            x = min(max(float(lift), lo), hi)
            j = min(max(bisect.bisect_left(grid, x) - 1, 0), last)
            lam = (x - grid[j]) / (grid[j + 1] - grid[j])
            js.append(j)
            lams.append(min(max(lam, 0.0), 1.0))
        return np.asarray(js, dtype=np.int64), np.asarray(lams, dtype=np.float64)

    @cached_property
    def _grid(self) -> tuple[float, ...]:
        """The template lifts as Python floats (bisect on a numpy array indexes it per probe)."""
        return tuple(float(v) for v in self.characterization.lifts)

    def _waveforms_numpy(self, rows: Array, lams: Array) -> Array:
        """The blends of :meth:`_waveforms` in numpy (the reference of the C blend)."""
        w, m = self.characterization.cell_waveforms, self.characterization.mean_cells
        weights = lams[:, None, None]
        mixed = (1.0 - weights) * w[rows] + weights * w[rows + 1]
        target = (1.0 - weights[:, 0]) * m[rows] + weights[:, 0] * m[rows + 1]
        return mixed + (target[:, None, :] - mixed.mean(axis=1, keepdims=True))
