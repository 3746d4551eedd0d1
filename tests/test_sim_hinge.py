"""Passive hinge dynamics: Jacobi integral, pitch natural frequency, equilibrium, symmetry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import beta

from flapinv.sim.aero import AeroParams, QuasiSteadyModel
from flapinv.sim.frames import body_rates
from flapinv.sim.geometry import Planform, wing_mass
from flapinv.sim.hinge import GRAVITY, HingeParams, PassiveWing

SIGMA = 12.7e-6 * 1390.0


def integrate(wing: PassiveWing, q: np.ndarray, qd: np.ndarray, phi_d: float, dt: float, steps: int):
    """RK4 with a constant stroke rate; returns the trajectory of (θ, ψ, θ̇, ψ̇)."""
    n = q.shape[1]
    pd, pdd, wake = np.full(n, phi_d), np.zeros(n), np.zeros(n)

    def f(y):
        th_dd, ps_dd, _, _ = wing.accelerations(pd, pdd, y[:2], y[2:], wake)
        return np.concatenate([y[2:], np.stack([th_dd, ps_dd])])

    y = np.concatenate([q, qd])
    out = [y]
    for _ in range(steps):
        k1 = f(y)
        k2 = f(y + dt / 2 * k1)
        k3 = f(y + dt / 2 * k2)
        k4 = f(y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(y)
    return np.array(out)


@pytest.mark.slow
def test_jacobi_integral_is_conserved_without_fluid_and_damping() -> None:
    # With φ̇ = Ω constant and nothing dissipative, L = T − V has no explicit time dependence
    # (the rig is axisymmetric about the stroke axis), so h = T2 − T0 + V is conserved.
    pf = Planform("half-ellipse", 0.070, 0.030, 0.005, 0.0)
    mass = wing_mass(pf, SIGMA, np.full(3, 60e-6))
    model = QuasiSteadyModel(AeroParams(rho=0.0, c_rot=0.0, c_rd=0.0), pf.integrals())
    hinge = HingeParams(k_theta=0.01, c_theta=0.0, k_psi=1e-4, c_psi=0.0, theta0=0.05, psi0=0.1)
    wing = PassiveWing(mass, model, hinge)
    omega = 25.0
    q0 = np.array([[0.2, -0.1, 0.4], [0.6, -0.8, 1.2]])
    qd0 = np.array([[1.0, -2.0, 0.5], [-3.0, 4.0, 2.0]])
    traj = integrate(wing, q0, qd0, omega, 5e-5, 3000)
    th, ps, thd, psd = traj[:, 0], traj[:, 1], traj[:, 2], traj[:, 3]
    a, b, p = mass.j_span, mass.j_chord, mass.p_xy

    def kinetic(w):
        wx, wy, wz = w
        return 0.5 * (a * wx**2 + b * wy**2 + (a + b) * wz**2 - 2 * p * wx * wy)

    zero = np.zeros_like(th)
    t2 = kinetic(body_rates(zero, th, thd, ps, psd))
    t0 = kinetic(body_rates(zero + omega, th, zero, ps, zero))
    v = (
        0.5 * 0.01 * (th - 0.05) ** 2
        + 0.5 * 1e-4 * (ps - 0.1) ** 2
        + GRAVITY * (mass.mx * np.sin(th) - mass.my * np.cos(th) * np.cos(ps))
    )
    h = t2 - t0 + v
    scale = np.abs(t2).max(axis=0)
    assert np.all(np.abs(h - h[0]).max(axis=0) < 1e-6 * scale)
    assert np.all(np.ptp(t2, axis=0) > 0.1 * scale)  # the motion is far from trivial


@pytest.mark.slow
def test_pitch_natural_frequency_includes_added_inertia_and_gravity() -> None:
    # Small pitch oscillation about the leading edge in still air: ω² = (k_ψ + g·S_y)/(I_yy + I_add),
    # half-ellipse c = 2c_max√(r̂(1−r̂)): I_yy = σ/3·∫c³, S_y = σ/2·∫c², I_add = 9πρ/128·∫c⁴.
    span, cmax, rho, k_psi = 0.070, 0.030, 1.2, 1e-4
    pf = Planform("half-ellipse", span, cmax, 0.005, 0.0)
    mass = wing_mass(pf, SIGMA, 60e-6)
    model = QuasiSteadyModel(AeroParams(rho=rho, c_rot=2.36, c_rd=0.0), pf.integrals())
    wing = PassiveWing(mass, model, HingeParams(k_theta=0.02, c_theta=0.0, k_psi=k_psi, c_psi=0.0))
    int_c2 = cmax**2 * span * 4 * (1 / 6)
    int_c3 = cmax**3 * span * 8 * beta(2.5, 2.5)
    int_c4 = cmax**4 * span * 16 / 30
    stiffness = k_psi + GRAVITY * SIGMA / 2 * int_c2
    inertia = SIGMA / 3 * int_c3 + 9 * math.pi * rho / 128 * int_c4
    w_expected = math.sqrt(stiffness / inertia)
    th_eq, _ = wing.static_equilibrium()
    dt = 1e-4
    traj = integrate(wing, np.array([[float(th_eq[0])], [0.01]]), np.zeros((2, 1)), 0.0, dt, 6000)
    ps = traj[:, 1, 0]
    idx = np.nonzero((ps[:-1] > 0) & (ps[1:] <= 0))[0]
    crossings = (idx + ps[idx] / (ps[idx] - ps[idx + 1])) * dt
    period = float(np.mean(np.diff(crossings)))
    assert 2 * math.pi / period == pytest.approx(w_expected, rel=2e-3)


def test_static_equilibrium_has_zero_acceleration() -> None:
    pf = Planform("half-ellipse", 0.070, 0.030, 0.005, 0.0)
    mass = wing_mass(pf, SIGMA, np.array([40e-6, 90e-6]))
    model = QuasiSteadyModel(AeroParams(rho=1.2, c_rot=2.36), pf.integrals())
    hinge = HingeParams(np.array([3e-3, 5e-2]), 1e-6, np.array([2e-5, 5e-4]), 1e-8, 0.02, np.array([-0.08, 0.08]))
    wing = PassiveWing(mass, model, hinge)
    th, ps = wing.static_equilibrium()
    z = np.zeros(2)
    th_dd, ps_dd, _, _ = wing.accelerations(z, z, np.stack([th, ps]), np.zeros((2, 2)), z)
    assert np.abs(th_dd).max() < 1e-9 and np.abs(ps_dd).max() < 1e-9
    assert np.all(th < 0.02)  # gravity pulls the span down from its rest angle


def test_pitch_follows_the_stroke_with_the_trailing_edge_behind() -> None:
    # A hanging wing driven along +φ pitches to ψ > 0 (trailing edge back), mirrored for −φ.
    pf = Planform("half-ellipse", 0.070, 0.030, 0.005, 0.0)
    mass = wing_mass(pf, SIGMA, np.full(2, 60e-6))
    model = QuasiSteadyModel(AeroParams(rho=1.2, c_rot=2.36, c_rd=3.0), pf.integrals())
    wing = PassiveWing(mass, model, HingeParams(0.01, 2e-6, 5e-5, 2e-8))
    traj = integrate(wing, np.zeros((2, 2)), np.zeros((2, 2)), 0.0, 1e-4, 0)
    y = traj[0]
    n = 2
    pd = np.array([30.0, -30.0])
    for _ in range(2000):
        th_dd, ps_dd, _, _ = wing.accelerations(pd, np.zeros(n), y[:2], y[2:], np.zeros(n))
        y = y + 1e-5 * np.concatenate([y[2:], np.stack([th_dd, ps_dd])])
    assert y[1, 0] > 0.05 and y[1, 1] == pytest.approx(-y[1, 0], rel=1e-9)
    assert y[0, 0] == pytest.approx(y[0, 1], rel=1e-9)
