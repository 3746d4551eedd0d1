"""The split-cycle yaw channel: desired (lift, split-cycle δ) → force window, and the model's answer → δ.

Two symmetric wings can barely yaw the pair (≈ 2 % of a useful authority from the lift's tilt):
a symmetric stroke's drag cancels over the wingbeat. A split-cycle stroke
(:func:`flapinv.sim.kinematics.split_cycle_phase`) makes one half-stroke faster than the other,
so each wing's wingbeat-mean force gains a stroke-direction part and its moment about the stroke
axis a yaw part; opposite δ on the two wings is a yaw torque (docs/learned-policy.md §8). The
lookup table and the quasi-steady inversion are parametric in (Φ, K, φ0) and stay symmetric; the
learned policy asks its model for the kinematics of a *wingbeat-resolved* force window, which
can carry the split.

- :class:`SplitSweep`: the steady characterization of the nominal wing at a few δ (one
  :class:`~flapinv.controller.characterization.WingCharacterization` per δ, same amplitude grid).
- :class:`SplitForceWindows`: the force window of a wing asked for mean lift L and split δ: the
  window of lift L from each of the two sweep columns that bracket δ, blended linearly in δ.
- :class:`SplitDecoder`: δ from the model's stroke predictions at the policy's wingbeat phases,
  by least squares on the phase-invariant second-harmonic feature z = c₂·c̄₁²/|c₁|³ (c_k the
  k-th Fourier coefficient of the predicted φ; a time shift of the whole prediction leaves z
  unchanged). :meth:`SplitDecoder.kinematic` fits it on the split-cycle stroke *formula* itself
  (the predicted stroke's own half-stroke timing: the model's own answer, nothing from the plant);
  :meth:`SplitDecoder.fit` on the model's answers to the sweep's templates (a correction fitted on
  the plant's sweep, flown only by the sweep-calibrated policy).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from flapinv.controller.characterization import WingCharacterization, grid_bracket
from flapinv.controller.force_windows import ForceWindows
from flapinv.errors import FlapinvError

Array = np.ndarray

DEFAULT_SPLITS: tuple[float, ...] = (-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3)
"""The sweep's split-cycle δ grid (inside the ±0.35 of the ``bench-air-split`` training data)."""

MAX_SPLIT = 0.3
"""The largest |δ| the allocation asks for and the policy flies (the sweep's last column)."""


@dataclass(frozen=True)
class SplitSweep:
    """``columns[s]`` is the steady characterization at split-cycle δ = ``splits[s]`` (increasing,
    0 among them), all on one amplitude grid, frequency and K."""

    splits: Array
    columns: tuple[WingCharacterization, ...]

    def __post_init__(self) -> None:
        s = np.asarray(self.splits, dtype=np.float64)
        if len(s) != len(self.columns) or len(s) < 2 or np.any(np.diff(s) <= 0) or 0.0 not in s:
            raise FlapinvError("split sweep: need >= 2 increasing split values including 0, one column each")

    @property
    def zero(self) -> int:
        """Index of the δ = 0 column."""
        return int(np.flatnonzero(np.asarray(self.splits) == 0.0)[0])

    @property
    def symmetric(self) -> WingCharacterization:
        """The δ = 0 column (the ordinary characterization)."""
        return self.columns[self.zero]

    def bracket(self, split: float) -> tuple[int, float]:
        """Column ``s`` and weight μ ∈ [0, 1] with δ = (1 − μ)δ_s + μδ_{s+1} (clipped to the grid)."""
        return grid_bracket(np.asarray(self.splits, dtype=np.float64), split)

    def unit_wrench(self, lift: float, split: float) -> Array:
        """Mean unit wrench [6] of a wing making mean ``lift`` at split ``split`` (bilinear)."""
        s, mu = self.bracket(split)
        out = np.zeros(6)
        for col, w in ((self.columns[s], 1.0 - mu), (self.columns[s + 1], mu)):
            j, lam = col.bracket(lift)
            out += w * ((1.0 - lam) * col.unit_wrench[j] + lam * col.unit_wrench[j + 1])
        return out

    def amplitude_for_lift(self, lift: float, split: float) -> float:
        """Stroke amplitude (rad) whose steady mean lift at split ``split`` is ``lift`` (each
        bracketing column's amplitude for the lift, blended linearly in δ)."""
        s, mu = self.bracket(split)
        lo, hi = self.columns[s], self.columns[s + 1]
        return (1.0 - mu) * lo.amplitude_for_lift(lift) + mu * hi.amplitude_for_lift(lift)

    def split_derivative(self, lift: float) -> Array:
        """∂(mean unit wrench)/∂δ [6] at δ = 0 and constant mean ``lift`` (central difference over
        the two columns next to δ = 0)."""
        lo, hi = max(self.zero - 1, 0), min(self.zero + 1, len(self.splits) - 1)
        d = float(self.splits[hi] - self.splits[lo])
        return (self.unit_wrench(lift, float(self.splits[hi])) - self.unit_wrench(lift, float(self.splits[lo]))) / d


@dataclass(frozen=True)
class SplitForceWindows:
    """Force windows of ``feature_win`` samples at ``fs`` Hz for (lift, δ) targets from a sweep."""

    sweep: SplitSweep
    fs: float
    feature_win: int

    @cached_property
    def columns(self) -> tuple[ForceWindows, ...]:
        """One :class:`ForceWindows` per sweep column."""
        return tuple(ForceWindows(c, self.fs, self.feature_win) for c in self.sweep.columns)

    def windows(self, lifts: Array, splits: Array, starts: Array, t_beat: float) -> Array:
        """[len(lifts) · len(starts), H, 4] float32, wing-major as
        :meth:`ForceWindows.windows`: per wing, the lift windows of the two δ columns that
        bracket its split, blended linearly."""
        cols = self.columns
        starts = np.asarray(starts, dtype=np.float64)
        out = []
        for lift, split in zip(np.asarray(lifts, np.float64), np.asarray(splits, np.float64), strict=True):
            s, mu = self.sweep.bracket(float(split))
            a = cols[s].windows(np.array([lift]), starts, t_beat).astype(np.float64)
            b = cols[s + 1].windows(np.array([lift]), starts, t_beat).astype(np.float64)
            out.append(((1.0 - mu) * a + mu * b).astype(np.float32))
        return np.concatenate(out)


def harmonic_feature(phi: Array, phases: Array) -> Array:
    """z = c₂·c̄₁²/|c₁|³ [n] of stroke samples ``phi`` [n, J] at wingbeat ``phases`` [J] (see the
    module docstring): phase-invariant, ∝ the second harmonic relative to the first."""
    basis1 = np.exp(-2j * np.pi * phases)
    c1 = phi @ basis1 / len(phases)
    c2 = phi @ (basis1**2) / len(phases)
    mag = np.maximum(np.abs(c1), 1e-12)
    return c2 * np.conj(c1) ** 2 / mag**3


@dataclass(frozen=True)
class SplitDecoder:
    """δ ≈ a·Re z + b·Im z + c, the least-squares fit over the sweep's templates (``residual``: its
    RMS error in δ on them)."""

    coef: Array
    residual: float

    @classmethod
    def fit(cls, features: Array, splits: Array) -> SplitDecoder:
        design = np.stack([features.real, features.imag, np.ones(len(features))], axis=1)
        coef, *_ = np.linalg.lstsq(design, splits, rcond=None)
        resid = float(np.sqrt(np.mean((design @ coef - splits) ** 2)))
        return cls(coef=coef, residual=resid)

    @classmethod
    def kinematic(cls, bw_k: float, phases: Array, max_split: float = 0.35, n_split: int = 15) -> SplitDecoder:
        """The fit on the Berman–Wang split-cycle strokes of shape ``bw_k`` at δ ∈ ±``max_split``,
        sampled at ``phases`` under 16 time shifts each (sampled at J phases the feature is
        phase-invariant only up to aliasing; the shifts average that out)."""
        splits = np.linspace(-max_split, max_split, n_split)
        shifts = np.arange(16) / (16 * len(phases))
        features, truth = [], []
        for split in splits:
            phi = np.stack([split_stroke(np.asarray(phases) + s, bw_k, float(split)) for s in shifts])
            features.append(harmonic_feature(phi, np.asarray(phases)))
            truth.append(np.full(len(shifts), split))
        return cls.fit(np.concatenate(features), np.concatenate(truth))

    def split(self, features: Array) -> Array:
        return self.coef[0] * features.real + self.coef[1] * features.imag + self.coef[2]


def split_stroke(phase: Array, bw_k: float, split: float) -> Array:
    """The stroke of unit peak-to-peak amplitude, shape ``bw_k`` and split-cycle ``split`` at wingbeat
    ``phase`` (the plant's command formula, :func:`flapinv.sim.kinematics.split_cycle_phase`)."""
    from flapinv.sim.kinematics import berman_wang_angle, split_cycle_phase

    warped = split_cycle_phase(np.asarray(phase, dtype=np.float64), split) if split != 0.0 else phase
    return berman_wang_angle(np.asarray(warped, dtype=np.float64), 1.0, bw_k, 1.0)


def first_harmonic_gain(bw_k: float, splits: Array, n: int = 4096) -> Array:
    """h1(K, δ) [len(splits)]: 2|c₁| of :func:`split_stroke` (its first-harmonic amplitude per unit
    half-amplitude: 1 for a sine, 8/π² for a triangle), so that Φ̂ = 2|c₁(φ̂)| / h1 decodes a
    prediction's amplitude whatever its split."""
    phase = (np.arange(n) + 0.5) / n
    basis = np.exp(-2j * np.pi * phase)
    return np.array([4.0 * abs(np.mean(split_stroke(phase, bw_k, float(d)) * basis)) for d in splits])
