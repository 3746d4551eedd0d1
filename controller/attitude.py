"""Wingbeat-averaged attitude and altitude control: setpoints → body wrench command.

Runs once per wingbeat on the state averaged over the previous wingbeat (the stroke command is a
per-wingbeat parameter set, and averaging removes the wingbeat-frequency attitude ripple).

Attitude: PID on the body-frame attitude error e = 2·sgn(q_e,w)·q_e,vec of q_e = q_ref⁻¹ ⊗ q,
τ = −(K_p e + K_d(ω − ω_ref) + K_i ∫e dt), per axis by pole placement on the damped body
I·θ̈ + D·θ̇ = τ (D = the vehicle's rate damping, the flapping counter-torque) for a dominant
closed-loop pole at −ω_c: if D ≥ 2Iω_c (damping-dominated, as for both presets: D/I ≈ 19 s⁻¹)
K_d = 0 and K_p = ω_c(D − Iω_c), which puts the poles at −ω_c and −(D/I − ω_c); otherwise
K_d = 2ζIω_c − D and K_p = Iω_c². K_i = K_p·ω_c/``integral_ratio``. Defaults: ω_c = 2π·0.65 Hz
(4.1 rad/s), ζ = 0.9, integral_ratio = 5 — ω_c is limited by the 12 Hz update with ≈ 1.5
wingbeats of latency (half a wingbeat of averaging plus the wingbeat the command is held),
which costs ≈ 30° of phase at ω_c. The attitude reference passes a first-order prefilter at
ω_c (so the PI zero does not make steps overshoot). Nonzero reference body rates ω_ref (the yaw
turn) are fed forward as D·ω_ref, the damping torque the reference rate needs, which the PI would
otherwise have to build up from a tracking error (K_d is 0 on the damped axes, so the rate term
alone carries no feed-forward); with zero reference rates nothing changes. Advancing the
prefiltered reference with ω_ref as well was tried and not kept: it made the pair's split-cycle
yaw turn saturate δ and roll more (docs/learned-policy.md §8). Axes the vehicle cannot actuate
(``actuated`` from the allocation problem) get no torque command.
Altitude: thrust = m(g + k_p(z_ref − z) − k_d v_z + k_i ∫(z_ref − z)dt)/(R_zz), the same
second-order design at ω_z = 2π·0.5 Hz, ζ = 0.9. The integrators are frozen while the body is
held during spin-up.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flapinv.controller.vehicle import VehicleParams
from flapinv.sim.hinge import GRAVITY

Array = np.ndarray


@dataclass(frozen=True)
class AttitudeGains:
    """Closed-loop design targets: dominant pole (Hz) and damping ratio of the attitude loop,
    natural frequency (Hz) and damping ratio of the altitude loop, and K_p·ω/K_i
    (``integral_ratio``, –)."""

    attitude_hz: float = 0.65
    attitude_zeta: float = 0.9
    altitude_hz: float = 0.5
    altitude_zeta: float = 0.9
    integral_ratio: float = 5.0


Quat = tuple[float, float, float, float]
Vec = tuple[float, float, float]


def quat_multiply(a: Sequence[float], b: Sequence[float]) -> Quat:
    """Hamilton product of quaternions (w, x, y, z). The helpers of this loop work on Python
    floats: a few values per call, where numpy's per-call cost would dominate (the same IEEE
    operations in the same order, so the same bits as their array form)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def euler_to_quat(roll: float, pitch: float, yaw: float) -> Array:
    """Quaternion (w, x, y, z) of ZYX Euler angles (rad)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def rotation_quat(v: Sequence[float]) -> Quat:
    """Quaternion of the rotation vector ``v`` (rad)."""
    x, y, z = (float(c) for c in v)
    angle = float(np.linalg.norm(np.array([x, y, z])))  # numpy's norm (its dot's summation)
    if angle < 1e-12:
        return (1.0, 0.5 * x, 0.5 * y, 0.5 * z)
    s = math.sin(angle / 2)
    return (math.cos(angle / 2), s * x / angle, s * y / angle, s * z / angle)


def attitude_error(q: Sequence[float], q_ref: Sequence[float]) -> Vec:
    """Body-frame rotation vector (rad, small-angle) from the reference to the current attitude."""
    rw, rx, ry, rz = q_ref
    e = quat_multiply((rw, -rx, -ry, -rz), q)
    sign = 2.0 * math.copysign(1.0, e[0])
    return (sign * e[1], sign * e[2], sign * e[3])


class AttitudeController:
    """PID attitude + altitude loops of one vehicle, updated every ``period`` seconds."""

    def __init__(
        self, vehicle: VehicleParams, period: float, gains: AttitudeGains | None = None, actuated: Array | None = None
    ) -> None:
        self.vehicle = vehicle
        self.period = period
        self.gains = g = gains or AttitudeGains()
        w = 2.0 * math.pi * g.attitude_hz
        inertia = np.asarray(vehicle.inertia, dtype=np.float64)
        damping = np.asarray(vehicle.rate_damping, dtype=np.float64)
        self.damping = damping
        damped = damping >= 2.0 * inertia * w
        self.kp = np.where(damped, w * (damping - inertia * w), inertia * w * w)
        self.kd = np.where(damped, 0.0, np.maximum(2.0 * g.attitude_zeta * inertia * w - damping, 0.0))
        self.ki = self.kp * w / g.integral_ratio
        wz = 2.0 * math.pi * g.altitude_hz
        self.kp_z, self.kd_z, self.ki_z = wz * wz, 2.0 * g.altitude_zeta * wz, wz**3 / g.integral_ratio
        self.integral = [0.0, 0.0, 0.0]
        self.integral_z = 0.0
        self.torque_axes = np.ones(3, bool) if actuated is None else np.asarray(actuated[1:], bool)
        self.prefilter = 1.0 - math.exp(-w * period)
        self.q_filtered: Quat | None = None
        self._kp, self._kd, self._ki = self.kp.tolist(), self.kd.tolist(), self.ki.tolist()
        self._damping, self._axes = self.damping.tolist(), self.torque_axes.tolist()

    def command(
        self,
        q: Array,
        rates: Array,
        velocity: Array,
        position: Array,
        q_ref: Array,
        rates_ref: Array,
        z_ref: float,
        hold: bool = False,
        saturated: bool = False,
    ) -> Array:
        """(thrust N, roll, pitch, yaw N·m) for the wingbeat-mean state; ``hold`` freezes the
        integrators and commands hover (body held during spin-up); ``saturated`` (the previous
        allocation hit a bound) freezes the integrators (anti-windup)."""
        weight = self.vehicle.weight
        if hold:
            return np.array([weight, 0.0, 0.0, 0.0])
        w_ref, x_ref, y_ref, z_q = (float(c) for c in q_ref)
        reference: Quat = (w_ref, x_ref, y_ref, z_q)
        filtered = reference if self.q_filtered is None else self.q_filtered
        rr = [float(c) for c in rates_ref]
        moving = any(c != 0.0 for c in rr)
        step = attitude_error(reference, filtered)
        filtered = self.q_filtered = quat_multiply(filtered, rotation_quat([self.prefilter * c for c in step]))
        axes = self._axes
        e = [c if on else 0.0 for c, on in zip(attitude_error([float(c) for c in q], filtered), axes)]
        if not saturated:
            self.integral = [i + c * self.period for i, c in zip(self.integral, e)]
        torque = [
            -(kp * c + kd * (float(r) - r_ref) + ki * i)
            for kp, kd, ki, c, r, r_ref, i in zip(self._kp, self._kd, self._ki, e, rates, rr, self.integral)
        ]
        if moving:
            torque = [t + d * r_ref for t, d, r_ref in zip(torque, self._damping, rr)]
        torque = [t if on else 0.0 for t, on in zip(torque, axes)]
        ez = z_ref - float(position[2])
        if not saturated:
            self.integral_z += ez * self.period
        az = self.kp_z * ez - self.kd_z * float(velocity[2]) + self.ki_z * self.integral_z
        w, x, y, _ = (float(c) for c in q)
        r_zz = max(1.0 - 2.0 * (x * x + y * y), 0.5)
        thrust = self.vehicle.mass * (GRAVITY + az) / r_zz
        return np.array([thrust, *torque])
