"""Allocated per-wing targets → the force window the inverse model consumes.

A target is one wing's wingbeat-mean lift (N) inside its envelope. Its force window is H samples
× the four cell channels at the dataset rate, in forward time order, built from the steady
waveform templates of :mod:`flapinv.controller.characterize`: the two templates whose mean lifts
bracket the target are blended linearly (same frequency and K, so the blend is phase-coherent),
and the blend is shifted by a constant per channel so that its wingbeat mean equals the target's
mean cell readings exactly (the mean cells interpolated the same way). The window is the
periodic waveform sampled at the window's own times and wingbeat phases.

Tolerance (stated and tested): the template's wingbeat mean equals the target to 1e-12 N per
channel (float64 arithmetic); the float32 window's mean over its first whole wingbeat equals it
within 1 % of the channel's peak-to-peak (a wingbeat is not an integer number of samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flapinv.controller.characterize import WingCharacter

Array = np.ndarray

MEAN_TOLERANCE_N = 1e-12
WINDOW_MEAN_TOLERANCE = 0.01


@dataclass(frozen=True)
class ForceWindows:
    """Force windows of ``feature_win`` samples at ``fs`` Hz from one wing character."""

    character: WingCharacter
    fs: float
    feature_win: int

    def target_cells(self, lift: float) -> Array:
        """Mean cell readings [4] (N) of a wing producing mean ``lift`` (N)."""
        j, lam = self.character.bracket(lift)
        m = self.character.mean_cells
        return (1.0 - lam) * m[j] + lam * m[j + 1]

    def waveform(self, lift: float) -> Array:
        """One wingbeat [P, 4] (N) at phases k/P whose mean is exactly :meth:`target_cells`."""
        j, lam = self.character.bracket(lift)
        w = self.character.cell_waveforms
        blend = (1.0 - lam) * w[j] + lam * w[j + 1]
        return blend + (self.target_cells(lift) - blend.mean(axis=0))

    def window(self, lift: float, t_start: float, t_beat: float) -> Array:
        """The window [H, 4] float32 starting at absolute time ``t_start`` (s); wingbeat phase 0
        at ``t_beat`` (s)."""
        wave = self.waveform(lift)
        p = wave.shape[0]
        t = t_start + np.arange(self.feature_win) / self.fs
        phase = np.mod((t - t_beat) * self.character.flap_hz, 1.0) * p
        k0 = np.floor(phase).astype(np.int64) % p
        frac = (phase - np.floor(phase))[:, None]
        return ((1.0 - frac) * wave[k0] + frac * wave[(k0 + 1) % p]).astype(np.float32)

    def windows(self, lifts: Array, starts: Array, t_beat: float) -> Array:
        """Windows for every wing and start time: [len(lifts) · len(starts), H, 4], wing-major."""
        return np.stack([self.window(float(lift), float(s), t_beat) for lift in lifts for s in starts])
