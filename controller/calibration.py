"""A monotone calibration of the learned inverse on the chain's steady templates.

Why: the model's decoded stroke amplitude on steady force windows is a smooth, repeatable but
biased function of the amplitude that made them (a quick bench-air model answers
Φ̂ ≈ 0.46·Φ + 19°: it compresses). The chain knows the true amplitude of each of its steady
templates (:mod:`flapinv.controller.sim.characterize` made them with the nominal wing), so when the
chain is built it runs the model once on the template windows, fits Φ̂(Φ) by isotonic regression
(monotone non-decreasing, least squares) and flies the inverse Φ = g(Φ̂), linear between
templates and clipped to the templates' range. The model's stroke-offset answer on the same
(zero-offset) templates is kept and reported as its offset bias.

The calibration is deterministic (same model, same templates → same numbers), costs one batched
inference of 2·G windows, and is reported (:meth:`AmplitudeCalibration.summary`) with every run.
Inverting a flat fit amplifies the model's noise by 1/slope; the summary states that gain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import isotonic_regression

from flapinv.errors import FlapinvError

Array = np.ndarray

MIN_SPREAD_RAD = 1e-6
"""The decoded amplitude must vary by more than this over the templates, or no inverse exists."""


@dataclass(frozen=True)
class AmplitudeCalibration:
    """Template amplitudes ``truth`` [G] (rad, increasing), the model's decoded amplitude
    ``predicted`` [G] and offset ``offsets`` [G] (rad) on their steady windows, and the monotone
    fit ``fitted`` [G] of ``predicted`` on ``truth``."""

    truth: Array
    predicted: Array
    offsets: Array
    fitted: Array

    @classmethod
    def fit(cls, truth: Array, predicted: Array, offsets: Array) -> AmplitudeCalibration:
        """Isotonic fit of ``predicted`` on ``truth``; raises :class:`FlapinvError` when the answer
        is not finite or does not vary with the amplitude (then it cannot be inverted)."""
        truth, predicted, offsets = (np.asarray(a, dtype=np.float64) for a in (truth, predicted, offsets))
        if not (np.isfinite(predicted).all() and np.isfinite(offsets).all()):
            raise FlapinvError(
                "learned inverse: the model answers non-finite angles on the steady templates; "
                "retrain it or fly with --calibration none"
            )
        fitted = np.asarray(isotonic_regression(predicted, increasing=True).x, dtype=np.float64)
        if fitted[-1] - fitted[0] <= MIN_SPREAD_RAD:
            raise FlapinvError(
                "learned inverse: the model's stroke amplitude does not change over the steady templates "
                f"({math.degrees(predicted.min()):.2f}–{math.degrees(predicted.max()):.2f}°), so it cannot be "
                "calibrated; retrain it or fly with --calibration none"
            )
        return cls(truth=truth, predicted=predicted, offsets=offsets, fitted=fitted)

    @cached_property
    def _knots(self) -> tuple[Array, Array]:
        """Strictly increasing fitted values and the mean template amplitude at each (ties of the
        isotonic fit collapse into one knot); computed once (it was ~0.2 ms of every wingbeat)."""
        knots, inverse = np.unique(self.fitted, return_inverse=True)
        truth = np.bincount(inverse, weights=self.truth) / np.bincount(inverse)
        return knots, truth

    def amplitude(self, raw: Array) -> Array:
        """The calibrated amplitude g(Φ̂) (rad) of decoded amplitudes ``raw``."""
        knots, truth = self._knots
        return np.interp(np.asarray(raw, dtype=np.float64), knots, truth)

    def summary(self) -> dict[str, object]:
        """JSON-able report: template and decoded amplitudes (deg), the linear fit
        Φ̂ ≈ slope·Φ + intercept, the noise gain 1/slope, the largest correction |g(Φ̂) − Φ̂| (deg),
        whether the raw answer was already increasing, and the model's offsets (deg)."""
        slope, intercept = np.polyfit(self.truth, self.predicted, 1)
        deg = np.degrees
        return {
            "method": "isotonic on the steady templates",
            "template_amplitude_deg": [round(float(x), 4) for x in deg(self.truth)],
            "decoded_amplitude_deg": [round(float(x), 4) for x in deg(self.predicted)],
            "decoded_offset_deg": [round(float(x), 4) for x in deg(self.offsets)],
            "slope": float(slope),
            "intercept_deg": float(deg(intercept)),
            "noise_gain": float(1.0 / slope) if slope > 0 else math.inf,
            "max_correction_deg": float(deg(np.max(np.abs(self.amplitude(self.predicted) - self.predicted)))),
            "raw_increasing": bool(np.all(np.diff(self.predicted) > 0)),
        }
