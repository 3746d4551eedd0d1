"""The closed-loop scenarios: attitude/altitude setpoints and disturbances over time.

Scenario time t = 0 is the release after the spin-up (body held while the wings reach periodic
flapping). Angles in rad, torques N·m, forces N. Disturbance sizes scale with the vehicle weight
W so the same scenario fits both presets.

- ``hover``: level, altitude 0, 2 s.
- ``step-roll`` / ``step-pitch``: a 10° step at t = 0.3 s, 3 s.
- ``yaw-turn``: yaw ramps at 30°/s from t = 0.3 s to 1.3 s (30° turn), 2.5 s.
- ``gust``: a side gust hitting above the CG, a 1 − cos pulse of 0.2 s from t = 0.5 s of lateral
  force 0.2·W (body y, in world axes at release) and roll torque 0.2·W·10 mm, 2 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flapinv.errors import FlapinvError

Array = np.ndarray
SCENARIO_NAMES: tuple[str, ...] = ("hover", "step-roll", "step-pitch", "yaw-turn", "gust")
STEP_TIME = 0.3
STEP_SIZE = math.radians(10.0)
YAW_RATE = math.radians(30.0)
YAW_END = 1.3
GUST_START, GUST_LENGTH = 0.5, 0.2


@dataclass(frozen=True)
class Setpoint:
    """Reference Euler angles (roll, pitch, yaw) [3] (rad), feed-forward body rates [3] (rad/s)
    and altitude (m)."""

    euler: Array
    rates: Array
    altitude: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """One scenario: ``name``, default ``duration`` (s), and for the metrics the ``step_axis``
    (0 roll, 1 pitch, 2 yaw; None = regulation), the time the reference stops moving
    ``settle_from`` (s) and its final value ``step_size`` (rad)."""

    name: str
    duration: float
    step_axis: int | None = None
    settle_from: float = 0.0
    step_size: float = 0.0

    @property
    def disturbed(self) -> bool:
        """Whether the scenario applies a disturbance (the plant is then integrated in
        sub-wingbeat segments so the disturbance is resolved)."""
        return self.name == "gust"

    def setpoint(self, t: float) -> Setpoint:
        euler = np.zeros(3)
        rates = np.zeros(3)
        if self.name in ("step-roll", "step-pitch") and t >= STEP_TIME:
            euler[self.step_axis] = STEP_SIZE
        if self.name == "yaw-turn" and t >= STEP_TIME:
            euler[2] = YAW_RATE * (min(t, YAW_END) - STEP_TIME)
            if t < YAW_END:
                rates[2] = YAW_RATE
        return Setpoint(euler, rates)

    def disturbance(self, t: float, weight: float) -> tuple[Array, Array]:
        """(force world [3] N, torque body [3] N·m) at time ``t``."""
        force, torque = np.zeros(3), np.zeros(3)
        if self.name == "gust" and GUST_START <= t <= GUST_START + GUST_LENGTH:
            shape = 0.5 * (1.0 - math.cos(2.0 * math.pi * (t - GUST_START) / GUST_LENGTH))
            force[1] = 0.2 * weight * shape
            torque[0] = 0.2 * weight * 0.010 * shape
        return force, torque


def scenario_by_name(name: str) -> Scenario:
    """A scenario by name; raises :class:`FlapinvError` naming the valid ones."""
    table = {
        "hover": Scenario("hover", 2.0),
        "step-roll": Scenario("step-roll", 3.0, 0, STEP_TIME, STEP_SIZE),
        "step-pitch": Scenario("step-pitch", 3.0, 1, STEP_TIME, STEP_SIZE),
        "yaw-turn": Scenario("yaw-turn", 2.5, 2, YAW_END, YAW_RATE * (YAW_END - STEP_TIME)),
        "gust": Scenario("gust", 2.0, None, GUST_START + GUST_LENGTH, 0.0),
    }
    if name not in table:
        raise FlapinvError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIO_NAMES)}")
    return table[name]
