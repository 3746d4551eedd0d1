"""Quasi-steady aerodynamics: published coefficients, scaling laws, added mass, signs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flapinv.sim.aero import AeroParams, QuasiSteadyModel, force_coefficients
from flapinv.sim.frames import body_accelerations, body_rates, to_world, wing_axes
from flapinv.sim.geometry import Planform, wing_mass
from flapinv.sim.hinge import wing_reaction

DEG = math.pi / 180

# The robofly-scale wing of Bayiz & Cheng: rectangle 0.18 m × 0.06 m, 0.055 m from the axis.
SPAN, CHORD, X_R, X0 = 0.18, 0.06, 0.055, 0.15


def model(rho: float = 800.0, **kw) -> QuasiSteadyModel:
    pf = Planform("rectangle", SPAN, CHORD, X_R, X0)
    return QuasiSteadyModel(AeroParams(rho=rho, c_rot=kw.pop("c_rot", 1.88), **kw), pf.integrals())


def revolving(m: QuasiSteadyModel, omega: float, psi: float):
    """Loads (world force, body loads) of a wing revolving at constant rate, θ = 0, fixed ψ."""
    z = np.zeros(1)
    ps = np.full(1, psi)
    w = body_rates(np.full(1, omega), z, z, ps, z)
    wd = body_accelerations(np.full(1, omega), z, z, z, z, ps, z, z)
    loads = m.loads(w, wd)
    axes = wing_axes(z, z, ps)
    return to_world(*axes, np.zeros(1), loads.f_c, loads.f_n)[0], loads


def test_dickinson_fit_values_quoted_in_physics_md() -> None:
    # Dickinson, Lehmann & Sane 1999 (Science 284:1954) fits, docs/physics.md §1.2:
    # C_L(45°) = 0.225 + 1.58 sin(2.13·45 − 7.2)° = 1.80, C_D(0) = 0.39, C_D(90°) = 3.46.
    c_l, c_d = force_coefficients(np.array([0.0, 45 * DEG, 90 * DEG]))
    assert c_l[1] == pytest.approx(1.80, abs=0.01)
    assert c_d[0] == pytest.approx(0.39, abs=0.01)
    assert c_d[2] == pytest.approx(3.46, abs=0.01)
    c_l, c_d = force_coefficients(np.array([45 * DEG, 90 * DEG]), "harmonic")
    assert c_l[0] == pytest.approx(1.8) and c_d[1] == pytest.approx(3.4)


def test_revolving_wing_reproduces_the_robofly_lift_coefficient() -> None:
    # Constant-α revolving wing (planar, no deviation): F_L = ½ρΦ̇²C_L R³c̄F̂2, docs/physics.md §1.2;
    # normalising the simulated vertical force back must return the published fit.
    rho, omega = 800.0, 0.9
    m = model(rho)
    xh = X_R / SPAN
    f2 = 1 / 3 + 2 * xh * 0.5 + xh**2
    q = 0.5 * rho * omega**2 * SPAN**3 * CHORD * f2
    for alpha_deg in (10, 30, 45, 60, 80):
        a = alpha_deg * DEG
        force, _ = revolving(m, omega, psi=math.pi / 2 - a)
        c_l = force[2] / q
        c_d = force[1] * -1 / q  # drag opposes the motion along e_t = +y at φ = 0
        fit_l = 0.225 + 1.58 * math.sin((2.13 * alpha_deg - 7.20) * DEG)
        fit_d = 1.92 - 1.55 * math.cos((2.04 * alpha_deg - 9.82) * DEG)
        assert c_l == pytest.approx(fit_l, rel=1e-4), alpha_deg
        assert c_d == pytest.approx(fit_d, rel=1e-4), alpha_deg
    force, _ = revolving(m, omega, psi=45 * DEG)
    assert force[2] / q == pytest.approx(1.80, abs=0.01)  # Dickinson et al. 1999 at α = 45°
    # Mirrored stroke direction: same lift, opposite drag.
    force_m, _ = revolving(m, -omega, psi=-45 * DEG)
    assert force_m[2] == pytest.approx(force[2]) and force_m[1] == pytest.approx(-force[1])


def test_force_scales_with_speed_squared_at_fixed_angle_of_attack() -> None:
    m = model()
    _, slow = revolving(m, 0.7, 30 * DEG)
    _, fast = revolving(m, 2.1, 30 * DEG)
    for a, b in zip(slow, fast):
        assert float(b[0]) == pytest.approx(9.0 * float(a[0]), rel=1e-12)
    assert abs(float(slow.f_n[0])) > 0


def test_no_motion_gives_no_aerodynamic_force() -> None:
    m = model()
    rng = np.random.default_rng(0)
    th, ps = rng.uniform(-1, 1, 10), rng.uniform(-2, 2, 10)
    z = np.zeros(10)
    loads = m.loads(body_rates(z, th, z, ps, z), body_accelerations(z, z, th, z, z, ps, z, z), wake=0.0)
    assert all(np.all(c == 0.0) for c in loads)


def oscillating(t: np.ndarray):
    phi = 0.8 * np.sin(2 * t)
    th = 0.2 * np.sin(4 * t + 0.3)
    ps = 0.9 * np.cos(2 * t)
    d = (1.6 * np.cos(2 * t), 0.8 * np.cos(4 * t + 0.3), -1.8 * np.sin(2 * t))
    dd = (-3.2 * np.sin(2 * t), -3.2 * np.sin(4 * t + 0.3), -3.6 * np.cos(2 * t))
    return phi, th, ps, d, dd


def test_density_scales_fluid_but_not_inertial_force() -> None:
    t = np.linspace(0, 3, 200)
    phi, th, ps, d, dd = oscillating(t)
    w = body_rates(d[0], th, d[1], ps, d[2])
    wd = body_accelerations(d[0], dd[0], th, d[1], dd[1], ps, d[2], dd[2])
    axes = wing_axes(phi, th, ps)
    mass = wing_mass(Planform("rectangle", SPAN, CHORD, X_R, X0), 2.0)
    one, two = model(400.0).loads(w, wd), model(800.0).loads(w, wd)
    for a, b in zip(one, two):
        assert np.allclose(b, 2.0 * a, rtol=1e-12, atol=0)
    zero = tuple(np.zeros_like(t) for _ in range(5))
    inertial = wing_reaction(axes, w, wd, zero, mass)
    total_1 = wing_reaction(axes, w, wd, one, mass)
    total_2 = wing_reaction(axes, w, wd, two, mass)
    assert np.abs(inertial[0]).max() > 0.1 * np.abs(total_1[0] - inertial[0]).max()
    for k in range(2):  # force, moment
        assert np.allclose(total_2[k] - inertial[k], 2.0 * (total_1[k] - inertial[k]), rtol=1e-9, atol=1e-15)
    assert np.allclose(model(0.0).loads(w, wd).f_n, 0.0)


def test_added_mass_of_a_broadside_accelerating_plate() -> None:
    # From rest, chord vertical (α = 90°), stroke acceleration A: per unit span a flat plate
    # carries −πρ(c/2)²·a_n, a_n = xA, so F = −πρc²/4·A·((x_r+R)² − x_r²)/2 along e_t.
    rho, acc = 800.0, 0.3
    m = model(rho)
    z = np.zeros(1)
    w = body_rates(z, z, z, z, z)
    wd = body_accelerations(z, np.full(1, acc), z, z, z, z, z, z)
    loads = m.loads(w, wd)
    axes = wing_axes(z, z, z)
    f = to_world(*axes, np.zeros(1), loads.f_c, loads.f_n)[0]
    expected = -math.pi * rho * CHORD**2 / 4 * acc * ((X_R + SPAN) ** 2 - X_R**2) / 2
    assert f[1] == pytest.approx(expected, rel=1e-6)
    assert abs(f[0]) < 1e-15 and abs(f[2]) < 1e-15
    # Added pitch inertia: λ = πρ(c/2)²y_h² + πρ(c/2)⁴/8 per span, y_h = c(1/2 − x̂0).
    wd = body_accelerations(z, z, z, z, z, z, z, np.full(1, 2.0))  # ψ̈ = 2 rad/s²
    loads = m.loads(w, wd)
    lam = math.pi * rho * ((CHORD / 2) ** 2 * (CHORD * (0.5 - X0)) ** 2 + (CHORD / 2) ** 4 / 8) * SPAN
    # ψ turns about −e_s, so the reaction about +e_s is +λψ̈ (it opposes the pitch acceleration).
    assert float(loads.m_x[0]) == pytest.approx(lam * 2.0, rel=1e-6)


def test_rotational_terms_have_the_documented_signs() -> None:
    m = model(c_rd=3.0)
    z = np.zeros(1)
    # Pure pitch rate in still fluid: damping moment opposes ω_x.
    w = (np.full(1, 0.5), z, z)
    loads = m.loads(w, (z, z, z))
    assert float(loads.m_x[0]) < 0
    # Revolving at α = 45°: pitching that increases α adds normal force on the same side.
    omega = 1.0
    base = revolving(m, omega, 45 * DEG)[1]
    ps = np.full(1, 45 * DEG)
    for psi_d, sign in ((-0.3, +1), (0.3, -1)):  # ψ decreasing → α = 90° − ψ increasing
        w = body_rates(np.full(1, omega), z, z, ps, np.full(1, psi_d))
        rot = m.loads(w, (z, z, z))
        lin = m.loads(body_rates(np.full(1, omega), z, z, ps, z), (z, z, z))
        damp = m.damping_loads(w[0])[0]
        added = m.added_mass_loads(w[0], w[2], z, z)[0]  # its ω_x ω_z term
        extra = float(rot.f_n[0] - lin.f_n[0] - damp[0] - added[0])
        assert abs(extra) > 1e-3 * abs(float(base.f_n[0]))
        assert sign * extra * float(base.f_n[0]) > 0
