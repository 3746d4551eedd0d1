"""Per-wing stroke commands and the interface of every lift-target → stroke policy.

A policy turns each wing's allocated targets (mean lift and stroke offset) into the next
wingbeat's Berman–Wang stroke command (peak-to-peak amplitude Φ, shape K, offset φ0) for that
wing's motor. The learned inverse model (:mod:`flapinv.controller.inverse`) and the two
baselines (:mod:`flapinv.controller.baselines`) implement it, so the rest of the loop is
identical for all three.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

Array = np.ndarray
CALIBRATIONS: tuple[str, ...] = ("none", "templates")
"""What the learned policy flies: ``none`` the model's own answer (the amplitude and split-cycle δ
decoded from its predictions by the stroke formula, the default: the closed loop measures the
model), ``templates`` the sweep-calibrated answer (amplitude calibration, δ decoder and per-split
calibration fitted on the plant's steady templates; a separate, labelled row)."""
EXPORT_BACKENDS: tuple[str, ...] = ("auto", "onnxruntime", "c")
"""What runs the learned policy's exported model: ``auto`` = the exported C kernel for an
MCU-sized fp32 export (:func:`flapinv.controller.inverse_c.choose_backend`), else onnxruntime;
``c`` the C kernel (:mod:`flapinv.controller.inverse_c`, fp32 exports only)."""
BACKENDS: tuple[str, ...] = ("onnxruntime", "torch", "c", "auto")
"""``backend`` of :func:`flapinv.controller.inverse.open_model`: :data:`EXPORT_BACKENDS` and
``torch`` (a run directory only)."""


@dataclass
class StrokeCommand:
    """``strokes`` [N, 3] (Φ rad, K, φ0 rad), or [N, 4] with split-cycle δ (the yaw channel),
    for the wingbeat starting at ``t_beat``;
    ``predicted`` [N, J, 3] angles (φ, θ, ψ rad) the policy expects at wingbeat phases
    ``phases`` [J] (empty for policies that predict none); ``fallback`` [N] wings whose command
    is a fallback; ``clipped`` [N] wings whose command was clipped to the bounds."""

    strokes: Array
    t_beat: float
    phases: Array = field(default_factory=lambda: np.zeros(0))
    predicted: Array | None = None
    fallback: Array | None = None
    clipped: Array | None = None


class StrokePolicy(Protocol):
    """Lift targets [N] (N), stroke offsets [N] (rad) and, with the yaw channel, split-cycle
    targets [N] (–) → :class:`StrokeCommand` for the wingbeat starting at ``t_beat``. A policy
    without split-cycle strokes (the baselines) ignores ``splits``."""

    name: str

    def command(self, lifts: Array, offsets: Array, t_beat: float, splits: Array | None = None) -> StrokeCommand: ...
