"""Stroke command and motor servo of the air rig.

Berman & Wang (2007) stroke: φ(t) = (Φ/2)·asin(K sin 2πft)/asin K, peak-to-peak amplitude Φ;
K → 0 is a sine, K → 1 a triangle wave (docs/physics.md §2.3). The command is faded in from rest by
a raised-cosine ramp, and the motor follows it as a second-order position servo
φ̈ = ω_s²(φ_cmd − φ) − 2ζ_s ω_s φ̇ with a torque (acceleration) limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

Array = np.ndarray

_K_SINE_LIMIT = 1e-9


def berman_wang(t: Array, freq: Array, k: Array, amplitude: Array) -> tuple[Array, Array, Array]:
    """Angle, rate and acceleration of the Berman–Wang stroke (rad, rad/s, rad/s²).

    ``freq`` in Hz, ``k`` ∈ [0, 1] (shape parameter), ``amplitude`` = peak-to-peak Φ (rad);
    all broadcast together. K below 1e-9 uses the exact sine limit; at K = 1 the rate is a
    square wave and the acceleration is infinite at reversal (returned as 0 there), which the
    servo rounds off since it only uses the angle.
    """
    t, freq, k, amplitude = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (t, freq, k, amplitude)))
    w = 2.0 * np.pi * freq
    s, c = np.sin(w * t), np.cos(w * t)
    half = amplitude / 2.0
    sine = k < _K_SINE_LIMIT
    k_safe = np.where(sine, 0.5, np.minimum(k, 1.0))
    asin_k = np.arcsin(k_safe)
    ks = k_safe * s
    root = np.sqrt(np.clip(1.0 - ks**2, 1e-24, None))
    scale = half * k_safe * w / asin_k
    phi = np.where(sine, half * s, half * np.arcsin(np.clip(ks, -1.0, 1.0)) / asin_k)
    singular = root < 1e-9
    phi_d = np.where(sine, half * w * c, np.where(singular, 0.0, scale * c / root))
    phi_dd = np.where(sine, -half * w * w * s, np.where(singular, 0.0, scale * w * s * (k_safe**2 - 1.0) / root**3))
    return phi, phi_d, phi_dd


def start_ramp(t: Array, duration: Array) -> Array:
    """Raised-cosine fade-in from 0 (t ≤ 0) to 1 (t ≥ duration); zero slope at both ends."""
    u = np.clip(np.asarray(t, dtype=np.float64) / np.asarray(duration, dtype=np.float64), 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * u))


def stroke_command(t: Array, freq: Array, k: Array, amplitude: Array, ramp_duration: Array) -> Array:
    """Commanded stroke angle (rad): the Berman–Wang profile faded in from rest."""
    return start_ramp(t, ramp_duration) * berman_wang_angle(t, freq, k, amplitude)


def berman_wang_angle(t: Array, freq: Array | float, k: Array | float, amplitude: Array | float) -> Array:
    """The angle of :func:`berman_wang` alone (cheaper; the servo needs no derivatives)."""
    k = np.asarray(k, dtype=np.float64)
    s = np.sin(2.0 * np.pi * np.asarray(freq) * np.asarray(t))
    sine = k < _K_SINE_LIMIT
    k_safe = np.where(sine, 0.5, np.minimum(k, 1.0))
    ratio = np.arcsin(np.clip(k_safe * s, -1.0, 1.0)) / np.arcsin(k_safe)
    return 0.5 * np.asarray(amplitude) * np.where(sine, s, ratio)


def split_cycle_phase(phase: Any, split: Any, lib: Any = np) -> Any:
    """The warped wingbeat phase of a split-cycle stroke (Oppenheimer, Doman & Sigthorsson 2011):
    the half-stroke from the upper reversal (phase ¼ of the Berman–Wang stroke) to the lower one
    takes the fraction (1 + δ)/2 of the wingbeat instead of ½ and the return stroke the rest, so
    one half-stroke is faster than the other while amplitude, period and reversal angles stay.
    ``phase`` in wingbeats (any real), ``split`` δ ∈ (−1, 1); returns the warped phase in [¼, 1¼)
    (δ = 0: ``phase`` modulo 1, up to rounding). ``lib`` is numpy or casadi (symbolic). The
    stroke is then the Berman–Wang angle at the warped phase (docs/physics.md §2.3)."""
    q = phase - 0.25
    q = q - lib.floor(q)
    down = 0.5 * (1.0 + split)
    first = q * 0.5 / down
    second = 0.5 + (q - down) * 0.5 / (1.0 - down)
    if lib is np:
        return np.where(q < down, first, second) + 0.25
    return lib.if_else(q < down, first, second) + 0.25


@dataclass(frozen=True)
class ServoParams:
    """Second-order position servo: ``omega_n`` (rad/s) natural frequency, ``zeta`` damping
    ratio, ``max_accel`` (rad/s²) acceleration limit from the motor torque. Fields may be
    arrays (one value per event)."""

    omega_n: Array | float
    zeta: Array | float
    max_accel: Array | float = np.inf


def servo_acceleration(cmd: Array, phi: Array, phi_d: Array, servo: ServoParams) -> Array:
    """Stroke acceleration (rad/s²) the servo produces for command ``cmd`` at state (φ, φ̇)."""
    wn = servo.omega_n
    acc = wn * wn * (cmd - phi) - 2.0 * servo.zeta * wn * phi_d
    return np.clip(acc, -servo.max_accel, servo.max_accel)


def track(cmd_half: Array, dt: float, servo: ServoParams) -> tuple[Array, Array]:
    """Integrate the servo alone (RK4, step ``dt``) from rest on a command sampled every
    ``dt/2`` along axis 0 (``cmd_half[2n]`` at t = n·dt). Returns φ and φ̇ at the full steps.

    Why: a stand-alone reference for the servo used inside the air-rig integrator.
    """
    n_steps = (cmd_half.shape[0] - 1) // 2
    phi = np.zeros(cmd_half.shape[1:])
    phi_d = np.zeros_like(phi)
    out_phi = np.empty((n_steps + 1,) + phi.shape)
    out_phi_d = np.empty_like(out_phi)
    out_phi[0], out_phi_d[0] = phi, phi_d
    for n in range(n_steps):
        c0, c1, c2 = cmd_half[2 * n], cmd_half[2 * n + 1], cmd_half[2 * n + 2]
        a1 = servo_acceleration(c0, phi, phi_d, servo)
        v2 = phi_d + 0.5 * dt * a1
        a2 = servo_acceleration(c1, phi + 0.5 * dt * phi_d, v2, servo)
        v3 = phi_d + 0.5 * dt * a2
        a3 = servo_acceleration(c1, phi + 0.5 * dt * v2, v3, servo)
        v4 = phi_d + dt * a3
        a4 = servo_acceleration(c2, phi + dt * v3, v4, servo)
        phi = phi + dt / 6.0 * (phi_d + 2.0 * v2 + 2.0 * v3 + v4)
        phi_d = phi_d + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        out_phi[n + 1], out_phi_d[n + 1] = phi, phi_d
    return out_phi, out_phi_d
