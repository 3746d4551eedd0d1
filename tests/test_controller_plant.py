"""The CasADi plant is the dataset's physics: same loads, same integrator output, same rig cells."""

from __future__ import annotations

import dataclasses
import math
import shutil

import casadi as ca
import numpy as np
import pytest

from flapinv.controller.sim.plant import (
    Plant,
    _obj,
    fluid_loads,
    make_context,
    quaternion_to_euler,
    stroke_input,
)
from flapinv.controller.vehicle import (
    Mount,
    VehicleParams,
    WingUnitParams,
    build_wing_model,
    pair_vehicle,
    unit_axes,
    unit_wrench_to_body,
)
from flapinv.sim import bench_air
from flapinv.sim.aero import theoretical_c_rot


def test_symbolic_loads_equal_the_numpy_quasi_steady_model() -> None:
    wm = build_wing_model(WingUnitParams())
    plant = Plant(pair_vehicle(), compile=False)
    sym_model = plant.wings[0].wing.model
    rng = np.random.default_rng(0)
    x = ca.SX.sym("x", 7)
    omega = tuple(_obj(x[i]) for i in range(3))
    omega_dot = tuple(_obj(x[3 + i]) for i in range(3))
    loads = fluid_loads(sym_model, omega, omega_dot, _obj(x[6]))
    fn = ca.Function("loads", [x], [ca.vertcat(*[v[0] for v in loads])])
    numpy_model = wm.wing.model
    for _ in range(20):
        v = rng.normal(size=7) * np.array([30, 60, 60, 3e3, 3e3, 3e3, 1e-3])
        ref = numpy_model.loads(
            tuple(np.array([a]) for a in v[:3]), tuple(np.array([a]) for a in v[3:6]), np.array([v[6]])
        )
        got = np.asarray(fn(v)).ravel()
        np.testing.assert_allclose(got, np.concatenate(ref), rtol=1e-12, atol=1e-18)


def _one_event_config() -> tuple[bench_air.BenchAirConfig, dict[str, np.ndarray], WingUnitParams]:
    cfg = dataclasses.replace(
        bench_air.BenchAirConfig(n_events=1, min_length=10, max_length=10**6), wagner=False
    ).without_sensor_errors()
    wing = WingUnitParams()
    p = bench_air.draw_parameters(cfg, 0)
    f, k, amp = 20.0, 0.5, math.radians(50.0)
    over = {
        "freq_hz": f,
        "bw_k": k,
        "stroke_amplitude": amp,
        "servo_hz": wing.servo_hz,
        "servo_zeta": wing.servo_zeta,
        "rod_mass": wing.rod_mass,
        "c_rot": theoretical_c_rot(cfg.pitch_axis) * wing.c_rot_scale,
        "c_rd": wing.c_rd,
        "circulation_scale": wing.circulation_scale,
        "wake_amplitude": wing.wake_amplitude,
        "wake_tau_s": wing.wake_tau_cycles / f,
        "k_psi": wing.k_psi,
        "zeta_psi": wing.zeta_psi,
        "psi0": wing.psi0,
        "k_theta": wing.k_theta,
        "zeta_theta": wing.zeta_theta,
        "theta0": wing.theta0,
    }
    for key, value in over.items():
        p[key] = np.array([value])
    p["length"] = np.array([int(2.0 * cfg.fs / f) + 1])
    p["lag"] = np.array([0])
    return cfg, p, wing


@pytest.mark.slow
def test_plant_rollout_reproduces_the_bench_air_integrator() -> None:
    cfg, p, wing = _one_event_config()
    res = bench_air.simulate(cfg, 0, params=p, record_truth=True)
    f = float(p["freq_hz"][0])
    vehicle = VehicleParams(
        name="one",
        mass=1.0,
        inertia=(1.0, 1.0, 1.0),
        rate_damping=(0.0, 0.0, 0.0),
        flap_hz=f,
        bw_k=float(p["bw_k"][0]),
        wings=(wing,),
        mounts=(Mount("m", (0.0, 0.0, 0.0), unit_axes(0.0)),),
        rig=cfg,
    )
    steps = int(round(1.0 / (f * cfg.dt)))
    plant = Plant(vehicle, steps_per_beat=steps, compile=False)
    command = np.array([[float(p["stroke_amplitude"][0]), float(p["bw_k"][0]), 0.0]])
    ctx = make_context(0.0, clamp=True, ramp_start=0.0, ramp_duration=cfg.ramp_cycles / f)
    roll = plant.rollout(plant.initial_state(), stroke_input(command, command), ctx, 2)
    every = cfg.substeps
    n = int(p["length"][0]) - 1
    angles = roll.angles[::every][:n, 0]
    cells = roll.cells[::every][:n, 0]
    np.testing.assert_allclose(angles, res.truth["true_kinematics"][:n, 0], atol=1e-9)
    np.testing.assert_allclose(cells, res.truth["cells_clean"][:n, 0], atol=1e-9 * np.abs(cells).max())


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_compiled_plant_matches_the_casadi_virtual_machine() -> None:
    v = pair_vehicle().with_wing_spread(3, 0.05)
    fast, slow = Plant(v), Plant(v, compile=False)
    assert fast.compiled and not slow.compiled
    cmd = np.array([[math.radians(40.0), 0.5, 0.02], [math.radians(42.0), 0.5, -0.01]])
    ctx = make_context(0.0, ramp_start=0.0, ramp_duration=1.0 / v.flap_hz, disturbance_torque=np.array([1e-6, 0, 0]))
    a = fast.rollout(fast.initial_state(), stroke_input(cmd, cmd), ctx, 2)
    b = slow.rollout(slow.initial_state(), stroke_input(cmd, cmd), ctx, 2)
    np.testing.assert_allclose(a.states, b.states, rtol=1e-12, atol=1e-14)


def test_mirrored_pair_flaps_without_net_roll_or_yaw_and_lifts_the_sum() -> None:
    v = pair_vehicle()
    plant = Plant(v, compile=False)
    cmd = np.array([[math.radians(40.0), 0.5, 0.0]] * 2)
    ctx = make_context(0.0, clamp=True, ramp_start=0.0, ramp_duration=1.0 / v.flap_hz)
    roll = plant.rollout(plant.initial_state(), stroke_input(cmd, cmd), ctx, 4)
    last = roll.body_wrench[-plant.steps_per_beat :]
    unit = roll.unit_wrench[-plant.steps_per_beat :]
    np.testing.assert_allclose(last[:, 3], 0.0, atol=1e-12)  # roll torque cancels at every instant
    np.testing.assert_allclose(last[:, 5], 0.0, atol=1e-12)  # yaw torque too
    assert last[:, 2].mean() == pytest.approx(unit[:, 0, 2].mean() + unit[:, 1, 2].mean(), rel=1e-12)
    f_b, m_b = unit_wrench_to_body(v.mounts[0], unit[:, 0, :3], unit[:, 0, 3:])
    f_b2, m_b2 = unit_wrench_to_body(v.mounts[1], unit[:, 1, :3], unit[:, 1, 3:])
    np.testing.assert_allclose(f_b + f_b2, last[:, :3], atol=1e-15)
    np.testing.assert_allclose(m_b + m_b2, last[:, 3:], atol=1e-15)


def test_free_body_rolls_toward_the_stronger_wing_and_euler_angles_follow() -> None:
    v = pair_vehicle()
    plant = Plant(v, compile=False)
    cmd = np.array([[math.radians(45.0), 0.5, 0.0], [math.radians(35.0), 0.5, 0.0]])
    x = plant.initial_state()
    roll = plant.rollout(
        x, stroke_input(cmd, cmd), make_context(0.0, clamp=True, ramp_start=0.0, ramp_duration=1.0 / v.flap_hz), 3
    )
    roll = plant.rollout(roll.states[-1], stroke_input(cmd, cmd), make_context(3.0 / v.flap_hz), 2)
    b0 = plant.body_offset
    euler = quaternion_to_euler(roll.states[:, b0 : b0 + 4])
    assert euler[-1, 0] > math.radians(5.0)  # the left (stronger) wing lifts the left side: roll > 0
