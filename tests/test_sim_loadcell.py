"""Load cells: rigid-plate statics, plate modes, sensor errors, and the noise-free air-rig chain."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flapinv.sim.bench_air import BenchAirConfig, draw_parameters, simulate
from flapinv.sim.loadcell import (
    CellLayout,
    SensorErrors,
    apply_sensor_errors,
    cell_forces,
    modal_filter,
    plate_load,
)


def test_square_statics_closed_form_and_balance() -> None:
    s = 0.03
    layout = CellLayout.square(s)
    rng = np.random.default_rng(1)
    f_z, m_x, m_y = rng.normal(size=(3, 50)) * np.array([[0.02], [1e-3], [1e-3]])
    r = cell_forces(f_z, m_x, m_y, layout)
    x, y = layout.xy.T
    # Equilibrium of the plate: ΣR = −F_z, Σy R = −M_x, Σx R = M_y (compression positive).
    assert np.allclose(r.sum(-1), -f_z, atol=1e-15)
    assert np.allclose(r @ y, -m_x, atol=1e-15)
    assert np.allclose(r @ x, m_y, atol=1e-15)
    # Square of equal cells: R_i = −F_z/4 − M_x·y_i/(4s²) + M_y·x_i/(4s²) (docs/physics.md §3.2).
    closed = -f_z[:, None] / 4 - m_x[:, None] * y / (4 * s * s) + m_y[:, None] * x / (4 * s * s)
    assert np.allclose(r, closed, atol=1e-15)
    # The rig's torque formula τ_x = (r/2)[(F1+F2) − (F3+F4)] reads the moment Σ y_i R_i.
    tau_x = s * ((r[:, 0] + r[:, 1]) - (r[:, 2] + r[:, 3]))
    tau_y = s * ((r[:, 1] + r[:, 2]) - (r[:, 0] + r[:, 3]))
    assert np.allclose(tau_x, -m_x) and np.allclose(tau_y, m_y)


def test_cross_and_determinate_layouts() -> None:
    a = 0.04
    r = cell_forces(np.array(-0.1), np.array(2e-3), np.array(-1e-3), CellLayout.cross(a))
    # Cross (a,0),(0,a),(−a,0),(0,−a): F_{1,3} = W/4 ± M_y/(2a), F_{2,4} = W/4 ∓ M_x/(2a), W = −F_z.
    q, mx, my = 0.025, 2e-3 / (2 * a), 1e-3 / (2 * a)
    assert np.allclose(r, [q - my, q - mx, q + my, q + mx])
    tri = CellLayout(((0.05, 0.0), (-0.02, 0.03), (-0.02, -0.04)))
    assert not tri.is_symmetric() and CellLayout.square().is_symmetric()
    r = cell_forces(np.array(0.3), np.array(0.01), np.array(-0.02), tri)
    x, y = tri.xy.T
    assert np.allclose([r.sum(), r @ y, r @ x], [-0.3, -0.01, -0.02])


def test_plate_load_adds_the_lever_arm_of_horizontal_forces() -> None:
    force = np.array([0.01, -0.02, 0.005])
    moment = np.array([1e-4, 2e-4, 3e-4])
    f_z, m_x, m_y = plate_load(force, moment, 0.08)
    # M_P = M_H + h × F with h = (0, 0, 0.08).
    expected = moment + np.cross([0.0, 0.0, 0.08], force)
    assert (f_z, m_x, m_y) == pytest.approx((0.005, expected[0], expected[1]))


def test_modal_filter_passes_statics_and_resonates() -> None:
    from scipy import signal

    w, zeta, fs = 2 * math.pi * 300.0, 0.04, 25000.0
    b, a = modal_filter(w, zeta, fs)
    assert b.sum() / a.sum() == pytest.approx(1.0)
    _, h = signal.freqz(b, a, worN=[300.0], fs=fs)
    assert abs(h[0]) == pytest.approx(math.sqrt(1 + (2 * zeta) ** 2) / (2 * zeta), rel=1e-6)


def test_sensor_errors() -> None:
    t = np.arange(100) / 5000.0
    cells = np.random.default_rng(0).normal(size=(100, 4))
    zeros = np.zeros((1, 4))
    none = SensorErrors(zeros, zeros, zeros, np.zeros(1), zeros, np.zeros(1))
    assert np.array_equal(apply_sensor_errors(cells, t, none, 0, np.random.default_rng(1)), cells)
    gain = SensorErrors(np.full((1, 4), 0.01), zeros, np.full((1, 4), 2e-3), np.zeros(1), zeros, np.zeros(1))
    out = apply_sensor_errors(cells, t, gain, 0, np.random.default_rng(1))
    assert np.allclose(out, 1.01 * cells + 2e-3 * t[:, None] / t[-1])


@pytest.fixture(scope="module")
def ideal_run():
    cfg = BenchAirConfig(n_events=3, min_length=700, max_length=800).without_sensor_errors()
    p = draw_parameters(cfg, 21)
    # Event 2 is event 0 mirrored (φ → −φ) with the pitch rest angle at zero.
    for key, value in p.items():
        value = value.copy()
        value[2] = value[0]
        p[key] = value
    p["psi0"][[0, 2]] = 0.0
    p["stroke_amplitude"][2] *= -1.0
    return cfg, simulate(cfg, 21, params=p, record_truth=True)


@pytest.mark.slow
def test_tared_cell_sum_equals_the_vertical_load(ideal_run) -> None:
    # ΣR = m z̈_cg − F_fluid,z (docs/physics.md §3.2), with m z_cg = mx sinθ − my cosθ cosψ.
    cfg, res = ideal_run
    kin = res.truth["true_kinematics"]
    dt = 1.0 / cfg.fs
    for i in range(3):
        th, ps = kin[:, i, 1], kin[:, i, 2]
        mz = np.asarray(res.mass.mx)[i] * np.sin(th) - np.asarray(res.mass.my)[i] * np.cos(th) * np.cos(ps)
        inertial = np.gradient(np.gradient(mz, dt), dt)
        load = inertial - res.truth["fluid_force"][:, i, 2]
        length = int(res.params["length"][i])
        total = res.cells[:length, i].sum(-1)
        sl = slice(3, length - 3)
        assert np.abs(total[sl] - load[sl]).max() < 0.01 * np.abs(load[sl]).max()
        assert np.allclose(total, -res.truth["plate_wrench"][:length, i, 0], atol=1e-15)
        assert np.allclose(res.cells[:length, i], res.truth["cells_clean"][:length, i])


@pytest.mark.slow
def test_mirrored_stroke_mirrors_moments_and_keeps_vertical_force(ideal_run) -> None:
    _, res = ideal_run
    length = int(res.params["length"][0])
    k, w, c = (a[:length] for a in (res.truth["true_kinematics"], res.truth["plate_wrench"], res.cells))
    assert np.allclose(k[:, 2, 0], -k[:, 0, 0], atol=1e-12)
    assert np.allclose(k[:, 2, 1], k[:, 0, 1], atol=1e-12)
    assert np.allclose(k[:, 2, 2], -k[:, 0, 2], atol=1e-12)
    scale = np.abs(w[:, 0]).max(axis=0)
    assert np.all(scale > 0)
    assert np.allclose(w[:, 2, 0], w[:, 0, 0], atol=1e-9 * scale[0])  # F_z
    assert np.allclose(w[:, 2, 1], -w[:, 0, 1], atol=1e-9 * scale[1])  # M_x flips (y → −y)
    assert np.allclose(w[:, 2, 2], w[:, 0, 2], atol=1e-9 * scale[2])  # M_y unchanged
    # Cells (−s,+s),(+s,+s),(+s,−s),(−s,−s) swap 1↔4 and 2↔3 under y → −y.
    assert np.allclose(c[:, 2], c[:, 0][:, [3, 2, 1, 0]], atol=1e-9 * np.abs(c[:, 0]).max())


@pytest.mark.slow
def test_no_stroke_gives_no_reading() -> None:
    cfg = BenchAirConfig(n_events=1, min_length=550, max_length=550, stroke_amplitude=(0.0, 0.0))
    cfg = cfg.without_sensor_errors()
    res = simulate(cfg, 3, record_truth=True)
    assert np.abs(res.truth["fluid_force"]).max() < 1e-15
    assert np.abs(res.cells).max() < 1e-12
