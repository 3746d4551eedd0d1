"""Content checks of every message the bridge consumes: a well-framed message can still lie.

The bridge (:mod:`~flapinv.mavlink_bridge.core`) passes each consumed message through one check;
a check returns the values the bridge uses (converted to the controller's NWU/FLU frames) or
raises :class:`Rejected` with a reason ``MESSAGE.field: problem``, which the bridge counts per
reason and otherwise ignores — it keeps its last good state (which then ages into the failsafe)
and keeps running. A reason never holds the offending value, so the counters stay a short list.
What is refused:

- ATTITUDE_QUATERNION: q not finite or not a unit quaternion (``|‖q‖ − 1| >``
  :data:`QUAT_NORM_TOL`), a rate not finite or beyond :data:`MAX_RATE` rad/s;
- LOCAL_POSITION_NED: a position not finite or beyond :data:`MAX_POSITION` m, a velocity beyond
  :data:`MAX_SPEED` m/s;
- SET_ATTITUDE_TARGET: the attitude ignored (type_mask bit 128: the bridge has no other input),
  q or a body rate (unless its ignore bit 1/2/4 is set) as for the state, thrust (unless bit 64)
  not finite or outside the normalised [−1, 1];
- FLAPINV_WRENCH_SETPOINT: a component not finite or beyond :data:`WRENCH_LIMIT` × the
  allocation's axis scale (weight for thrust, torque authority for the torques);
- ``time_boot_ms`` of any of these and SYSTEM_TIME, once the autopilot published its clock: more
  than the tolerance away from that clock (:class:`BootClock`).

HEARTBEAT and TIMESYNC carry nothing the bridge uses beyond their arrival (TIMESYNC's ``ts1`` is
only echoed), and the ATTITUDE_QUATERNION display offset ``repr_offset_q`` is not used.
"""

from __future__ import annotations

import math
import statistics
import sys
from collections import deque
from typing import Any

import numpy as np

from flapinv.mavlink_bridge.frames import flip_wxyz, flip_xyz

Array = np.ndarray
QUAT_NORM_TOL = 0.1
MAX_RATE = 100.0
MAX_POSITION = 1e4
MAX_SPEED = 100.0
WRENCH_LIMIT = 100.0
IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_YAW_RATE, IGNORE_THROTTLE, IGNORE_ATTITUDE = 1, 2, 4, 64, 128


class Rejected(Exception):
    """A message whose content the bridge cannot use; ``reason`` is ``MESSAGE.field: problem``."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _finite(kind: str, fields: dict[str, float], limit: float | None = None, unit: str = "") -> None:
    """Raise :class:`Rejected` for the first field that is not finite or beyond ±``limit``."""
    bound = sys.float_info.max if limit is None else limit
    for name, value in fields.items():
        if not abs(value) <= bound:  # one comparison passes a good value (NaN compares false)
            if not math.isfinite(value):
                raise Rejected(f"{kind}.{name}: not finite")
            raise Rejected(f"{kind}.{name}: beyond ±{limit:g} {unit}".rstrip())


def _unit_quaternion(kind: str, name: str, components: dict[str, float]) -> tuple[float, ...]:
    """The quaternion ``components`` (w, x, y, z; NED/FRD) as a normalised NWU/FLU quaternion
    (:func:`~flapinv.mavlink_bridge.frames.flip_wxyz`); Rejected if a component
    is not finite or the quaternion is not a unit one (field ``name``)."""
    _finite(kind, components)
    w, x, y, z = components.values()
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not abs(norm - 1.0) <= QUAT_NORM_TOL:
        raise Rejected(f"{kind}.{name}: not a unit quaternion")
    return tuple(c / norm for c in flip_wxyz(w, x, y, z))


def attitude_state(msg: Any) -> tuple[tuple[float, ...], tuple[float, float, float]]:
    """(attitude quaternion, body rates rad/s) of an ATTITUDE_QUATERNION, NWU/FLU."""
    kind = "ATTITUDE_QUATERNION"
    q = _unit_quaternion(kind, "q1..q4", {"q1": msg.q1, "q2": msg.q2, "q3": msg.q3, "q4": msg.q4})
    rates = {"rollspeed": msg.rollspeed, "pitchspeed": msg.pitchspeed, "yawspeed": msg.yawspeed}
    _finite(kind, rates, MAX_RATE, "rad/s")
    return q, flip_xyz(*rates.values())


def position_state(msg: Any) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(position m, velocity m/s) of a LOCAL_POSITION_NED, NWU."""
    kind = "LOCAL_POSITION_NED"
    _finite(kind, {"x": msg.x, "y": msg.y, "z": msg.z}, MAX_POSITION, "m")
    _finite(kind, {"vx": msg.vx, "vy": msg.vy, "vz": msg.vz}, MAX_SPEED, "m/s")
    return flip_xyz(msg.x, msg.y, msg.z), flip_xyz(msg.vx, msg.vy, msg.vz)


def attitude_setpoint(msg: Any) -> tuple[tuple[float, ...], tuple[float, float, float], float | None]:
    """(attitude reference, body-rate reference rad/s, normalised thrust or None if ignored) of a
    SET_ATTITUDE_TARGET, NWU/FLU; an ignored body rate is 0."""
    kind = "SET_ATTITUDE_TARGET"
    mask = int(msg.type_mask)
    if mask & IGNORE_ATTITUDE:
        raise Rejected(f"{kind}.type_mask: attitude ignored (bit 128); the bridge needs an attitude")
    q_ref = _unit_quaternion(kind, "q", dict(zip(("q[0]", "q[1]", "q[2]", "q[3]"), msg.q, strict=True)))
    rates = {
        "body_roll_rate": 0.0 if mask & IGNORE_ROLL_RATE else msg.body_roll_rate,
        "body_pitch_rate": 0.0 if mask & IGNORE_PITCH_RATE else msg.body_pitch_rate,
        "body_yaw_rate": 0.0 if mask & IGNORE_YAW_RATE else msg.body_yaw_rate,
    }
    _finite(kind, rates, MAX_RATE, "rad/s")
    thrust = None
    if not mask & IGNORE_THROTTLE:
        _finite(kind, {"thrust": msg.thrust}, 1.0, "(normalised)")
        thrust = float(msg.thrust)
    return q_ref, flip_xyz(*rates.values()), thrust


def wrench_setpoint(msg: Any, axis_scale: Array) -> Array:
    """(thrust N, roll, pitch, yaw N·m) of a FLAPINV_WRENCH_SETPOINT, each within
    :data:`WRENCH_LIMIT` × its ``axis_scale``."""
    kind = "FLAPINV_WRENCH_SETPOINT"
    names = ("thrust", "torque_x", "torque_y", "torque_z")
    for name, scale in zip(names, axis_scale):
        unit = "N" if name == "thrust" else "N·m"
        _finite(kind, {name: getattr(msg, name)}, WRENCH_LIMIT * float(scale), unit)
    return np.array([getattr(msg, n) for n in names], dtype=np.float64)


class BootClock:
    """The autopilot's boot clock as seen by the bridge: ``offset`` = core µs − boot µs.

    Every time-stamped message (``time_boot_ms``) implies an offset (its own, plus the link delay);
    the median of the last :attr:`WINDOW` of them is a centre that a minority of bad stamps cannot
    move. ``offset`` is the min filter over the SYSTEM_TIME samples (the smallest link delay)
    that agree with the centre, and is replaced by a sample when the centre has moved away from it
    (a bad first SYSTEM_TIME, a rebooted autopilot). Once the autopilot has published its clock
    (a SYSTEM_TIME was accepted), a stamp more than ``tolerance_us`` from the centre is refused.
    """

    WINDOW = 15
    MIN_SAMPLES = 3

    def __init__(self, tolerance_us: float) -> None:
        self.tolerance_us = tolerance_us
        self.recent: deque[float] = deque(maxlen=self.WINDOW)
        self.offset: float | None = None

    def _agrees(self, implied: float) -> bool:
        """Record ``implied`` and tell whether it lies within the tolerance of the centre (True
        while too few stamps have been seen to tell)."""
        self.recent.append(implied)
        if len(self.recent) < self.MIN_SAMPLES:
            return True
        return abs(implied - statistics.median(self.recent)) <= self.tolerance_us

    def stamp(self, kind: str, time_boot_ms: int, now_us: int) -> None:
        """Check the ``time_boot_ms`` of a ``kind`` message received at ``now_us``."""
        if not self._agrees(now_us - time_boot_ms * 1000.0) and self.offset is not None:
            raise Rejected(f"{kind}.time_boot_ms: disagrees with the autopilot clock")

    def system_time(self, time_boot_ms: int, now_us: int) -> None:
        """Take a SYSTEM_TIME sample into the offset, or reject it."""
        implied = now_us - time_boot_ms * 1000.0
        if not self._agrees(implied):
            raise Rejected("SYSTEM_TIME.time_boot_ms: disagrees with the autopilot clock")
        stale = (
            self.offset is not None
            and len(self.recent) >= self.MIN_SAMPLES
            and abs(self.offset - statistics.median(self.recent)) > self.tolerance_us
        )
        self.offset = implied if self.offset is None or stale else min(self.offset, implied)
