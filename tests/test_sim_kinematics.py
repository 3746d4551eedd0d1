"""Berman–Wang stroke, start ramp and the servo (closed-form checks)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flapinv.sim.bench_air import BenchAirConfig, draw_parameters, simulate
from flapinv.sim.kinematics import (
    ServoParams,
    berman_wang,
    berman_wang_angle,
    start_ramp,
    stroke_command,
    track,
)


def test_small_k_is_a_sine_of_half_amplitude() -> None:
    t = np.linspace(0, 1, 2001)
    f, amp = 7.0, 0.9
    for k in (0.0, 1e-12, 1e-6):
        phi, phi_d, phi_dd = berman_wang(t, f, k, amp)
        w = 2 * math.pi * f
        assert np.allclose(phi, amp / 2 * np.sin(w * t), atol=1e-10)
        assert np.allclose(phi_d, amp / 2 * w * np.cos(w * t), atol=1e-7)
        assert np.allclose(phi_dd, -amp / 2 * w * w * np.sin(w * t), atol=1e-4)
    assert np.allclose(berman_wang_angle(t, f, 0.0, amp), amp / 2 * np.sin(2 * math.pi * f * t))


@pytest.mark.parametrize("k", [0.01, 0.3, 0.9, 0.999, 1.0])
def test_amplitude_is_half_the_peak_to_peak_angle(k: float) -> None:
    t = np.linspace(0, 0.1, 100001)
    phi, _, _ = berman_wang(t, 10.0, k, 1.0)
    assert phi.max() == pytest.approx(0.5, abs=1e-6)
    assert phi.min() == pytest.approx(-0.5, abs=1e-6)


def test_derivatives_match_finite_differences() -> None:
    t = np.linspace(0.0, 0.2, 4001)
    h = 1e-7
    phi, phi_d, phi_dd = berman_wang(t, 12.0, 0.8, 1.0)
    plus, minus = berman_wang(t + h, 12.0, 0.8, 1.0), berman_wang(t - h, 12.0, 0.8, 1.0)
    assert np.allclose(phi_d, (plus[0] - minus[0]) / (2 * h), atol=1e-4)
    assert np.allclose(phi_dd, (plus[1] - minus[1]) / (2 * h), rtol=1e-5, atol=1e-2)
    # Peak acceleration relative to a sine: 1.84 at K = 0.9 (docs/physics.md §2.3).
    _, _, dd9 = berman_wang(np.linspace(0, 0.1, 200001), 10.0, 0.9, 1.0)
    assert np.abs(dd9).max() / (0.5 * (2 * math.pi * 10.0) ** 2) == pytest.approx(1.84, abs=0.01)


def test_k_one_is_a_triangle_wave() -> None:
    # A triangle of peak-to-peak Φ sweeps Φ every half period: |φ̇| = 2Φf away from reversals.
    f, amp = 5.0, 0.8
    t = np.linspace(0.003, 0.097, 500)  # inside the first half period, away from the reversal
    _, phi_d, phi_dd = berman_wang(t, f, 1.0, amp)
    reversal = np.abs(np.cos(2 * math.pi * f * t)) < 0.05
    assert np.allclose(np.abs(phi_d[~reversal]), 2 * amp * f, rtol=1e-9)
    assert np.allclose(phi_dd[~reversal], 0.0, atol=1e-6)


def test_ramp_starts_from_rest_and_reaches_full_command() -> None:
    t = np.linspace(0, 0.2, 20001)
    r = start_ramp(t, 0.05)
    assert r[0] == 0.0 and np.all(r[t >= 0.05] == 1.0)
    dr = np.gradient(r, t)
    assert abs(dr[0]) < 1e-3 * dr.max() and np.all(np.diff(r) >= 0)
    cmd = stroke_command(t, 10.0, 0.5, 1.0, 0.05)
    assert np.allclose(cmd[t >= 0.05], berman_wang(t[t >= 0.05], 10.0, 0.5, 1.0)[0])
    dcmd = np.gradient(cmd, t)
    assert abs(dcmd[0]) < 1e-3 * np.abs(dcmd).max()


def test_servo_steady_state_matches_second_order_transfer_function() -> None:
    # H(jω) = ω_s² / (ω_s² − ω² + 2jζω_sω) for φ̈ = ω_s²(φ_cmd − φ) − 2ζω_sφ̇.
    ws, zeta, f, amp = 2 * math.pi * 80.0, 0.7, 15.0, 0.4
    dt = 2e-5
    t_half = np.arange(2 * 20000 + 1) * dt / 2
    cmd = amp * np.sin(2 * math.pi * f * t_half)[:, None]
    phi, _ = track(cmd, dt, ServoParams(ws, zeta))
    t = np.arange(phi.shape[0]) * dt
    w = 2 * math.pi * f
    h = ws**2 / (ws**2 - w**2 + 2j * zeta * ws * w)
    late = t > 0.2
    expected = amp * np.abs(h) * np.sin(w * t + np.angle(h))
    assert np.abs(phi[late, 0] - expected[late]).max() < 1e-4 * amp


def test_servo_acceleration_limit_is_respected() -> None:
    dt = 2e-5
    cmd = np.ones((2 * 2000 + 1, 1))  # a step
    phi, phi_d = track(cmd, dt, ServoParams(2 * math.pi * 100.0, 0.7, max_accel=500.0))
    acc = np.diff(phi_d[:, 0]) / dt
    assert np.abs(acc).max() <= 500.0 * (1 + 1e-9)


@pytest.mark.slow
def test_bench_air_stroke_follows_the_servo_prediction() -> None:
    # Noise-free rig, sine command: after the ramp the measured φ is the servo's steady response.
    cfg = BenchAirConfig(
        n_events=1,
        min_length=800,
        max_length=800,
        freq_hz=(10.0, 10.0),
        bw_k=(0.0, 0.0),
        servo_hz=(120.0, 120.0),
        servo_zeta=(0.7, 0.7),
        hit_length_bounds=False,
    ).without_sensor_errors()
    res = simulate(cfg, seed=11)
    p = res.params
    amp, f = float(p["stroke_amplitude"][0]), 10.0
    t = np.arange(800) / cfg.fs
    ws, w = 2 * math.pi * 120.0, 2 * math.pi * f
    h = ws**2 / (ws**2 - w**2 + 2j * 0.7 * ws * w)
    expected = amp / 2 * np.abs(h) * np.sin(w * t + np.angle(h))
    late = t > 0.08
    assert np.abs(res.kinematics[late, 0, 0] - expected[late]).max() < 2e-3 * amp
    assert draw_parameters(cfg, 11)["stroke_amplitude"][0] == amp
