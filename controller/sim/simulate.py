"""Offline closed-loop simulation: attitude → wrench → allocation → stroke policy → plant.

Once per wingbeat (period T = 1/f): average the state over the previous wingbeat, run the
attitude/altitude controller, allocate the wrench command to per-wing targets (checked QP), turn
the targets into the next wingbeat's stroke commands with the chosen policy (learned inverse
model, quasi-steady inversion or lookup table) and integrate the plant over the wingbeat (in
``segments_per_beat`` segments when the scenario has a disturbance, so it is resolved finer than
a wingbeat).

The run starts with ``spinup_beats`` wingbeats with the body held on a stand (wings fading in
from rest to periodic flapping at the hover command); scenario time 0 is the release, with the
body rates and velocity of the periodic motion (:func:`release_state`). Stand trim (as a vehicle is
trimmed before release): from held wingbeat ``TRIM_START`` on, every ``TRIM_EVERY`` held
wingbeats (the passive hinges need about two wingbeats to settle after a change), each wing's
actual lift is solved from the wrench the stand measures and the factor on the lift target
handed to its policy is multiplied by allocated/actual (:func:`stand_trim`, a fixed-point
iteration). It absorbs each policy's static hover error and the plant's wing spread at the hover
point, so the metrics compare how the policies follow changing commands. Deterministic for a
seed: the seed draws the plant's wing spread; nothing else is random.

Metrics (``metrics.json``; wingbeats after the release):

- ``wrench``: per axis RMS of (achieved − commanded) wingbeat-mean wrench, absolute (N, N·m)
  and normalised by the RMS command (null where the RMS command is below 1 % of the axis scale);
  ``tracking_error`` = ‖(achieved − command)/scale‖ / ‖command/scale‖ over all wingbeats.
  "Achieved" is the plant's wingbeat mean, not the allocator's model of it.
- ``attitude``: RMS and max error per axis and of the rotation angle (deg), from the time series
  (includes the wingbeat-frequency ripple), and the RMS of the wingbeat-mean error per axis.
- ``settling_time_s``: for step scenarios, time after the reference stops moving until the
  wingbeat-mean error of the stepped axis stays within 10 % of the step (null if it never does
  within the run).
- ``saturation``: wingbeats (and seconds) with any lift target at its envelope bound.
- ``allocation``: solves, fallbacks by reason, solve time p50/p99 (µs).
- ``policy``: stroke-policy calls, NaN fallbacks, clipped commands, policy time p50/p99 (ms) and,
  for the learned model, the MAE (deg) of its predicted φ, θ, ψ against the plant's at the
  decoded phases.
- ``speed``: simulated seconds (spin-up included) per wall second of the loop, the loop's CPU
  seconds (its thread's: what it costs on a machine shared with other jobs); setup seconds.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from flapinv.atomic import atomic_path, write_text_atomic
from flapinv.controller.allocation import AllocationProblem, Allocator
from flapinv.controller.attitude import AttitudeController, euler_to_quat
from flapinv.controller.chain import ControlChain
from flapinv.controller.characterization import WingCharacterization, envelope_summary
from flapinv.controller.commands import StrokePolicy
from flapinv.controller.inverse import OnnxInverse, TorchInverse
from flapinv.controller.sim.characterize import swept_chain
from flapinv.controller.sim.plant import (
    Plant,
    make_context,
    quaternion_to_euler,
    stroke_input,
)
from flapinv.controller.sim.scenarios import Scenario, scenario_by_name
from flapinv.controller.vehicle import (
    WRENCH_AXES,
    VehicleParams,
    body_wrench_command_axes,
    vehicle_by_name,
)
from flapinv.errors import FlapinvError

Array = np.ndarray
TRIM_START = 4
TRIM_EVERY = 2


@dataclass(frozen=True)
class SimOptions:
    """One closed-loop run: ``scenario``, ``controller`` (learned: the model's own answer; learned-calibrated: the
    answer calibrated on the plant's sweep, :mod:`flapinv.controller.calibration`; qs-inversion, lookup),
    ``vehicle`` preset, ``duration`` (s; None = the scenario's default), ``seed`` (plant wing
    spread), ``wing_spread`` (relative, –), ``spinup_beats``, ``steps_per_beat`` (plant RK4
    steps), ``segments_per_beat`` (plant calls per wingbeat), ``record_every`` (plant steps per
    time-series sample), ``stand_trim`` (trim on the stand before release, see the module
    docstring), ``split_cycle``: the learned policy's split-cycle yaw
    channel where its model was trained for it (:mod:`flapinv.controller.split_cycle`)."""

    scenario: str = "hover"
    controller: str = "learned"
    vehicle: str = "pair"
    duration: float | None = None
    seed: int = 0
    wing_spread: float = 0.05
    spinup_beats: int = 14
    steps_per_beat: int = 240
    segments_per_beat: int = 4
    record_every: int = 3
    stand_trim: bool = True
    split_cycle: bool = True


@dataclass
class SimResult:
    """``metrics`` (JSON-able), ``beats`` per-wingbeat records (name → array [n_beats, ...]) and
    ``series`` the time series (name → array [n_samples, ...]); scenario time in both."""

    metrics: dict[str, Any]
    beats: dict[str, Array]
    series: dict[str, Array]


def wingbeat_mean_state(states: Array, body0: int) -> tuple[Array, Array, Array, Array]:
    """Mean attitude (normalised quaternion mean), rates, velocity and position of ``states``."""
    q = states[:, body0 : body0 + 4]
    q = q * np.sign(q @ q[-1])[:, None]
    qm = q.mean(axis=0)
    qm /= np.linalg.norm(qm)
    return (
        qm,
        states[:, body0 + 4 : body0 + 7].mean(0),
        states[:, body0 + 7 : body0 + 10].mean(0),
        states[:, body0 + 10 : body0 + 13].mean(0),
    )


def release_state(x: Array, wrench: Array, dt: float, vehicle: VehicleParams, b0: int) -> Array:
    """The state at release with the periodic body motion's mean rates: a wingbeat-periodic
    torque τ(t) released at an arbitrary phase would otherwise leave the mean of ∫τ/I as a
    constant rate (and likewise the force ripple a constant velocity), so start from
    ω0 = −⟨∫τ/I dt⟩ and v0 = −⟨∫(F − ⟨F⟩)/m dt⟩ over the last held wingbeat (body level)."""
    x = x.copy()
    moment = wrench[:, 3:] / np.asarray(vehicle.inertia)
    force = (wrench[:, :3] - wrench[:, :3].mean(axis=0)) / vehicle.mass
    x[b0 + 4 : b0 + 7] = -np.mean(np.cumsum(moment, axis=0) * dt, axis=0)
    x[b0 + 7 : b0 + 10] = -np.mean(np.cumsum(force, axis=0) * dt, axis=0)
    return x


def stand_trim(problem: AllocationProblem, wrench: Array, u: Array, n: int) -> Array:
    """One stand-trim update per wing of the ``n`` wings: the held wingbeat's mean wrench
    ``wrench`` [4] is solved (least squares over the actuated axes, offsets and split-cycle δ as
    commanded) for the lifts the wings made; the factor is allocated / made (clipped to
    [0.8, 1.25] per update)."""
    b = np.asarray(problem.effectiveness)
    rows = problem.actuated
    scale = np.asarray(problem.axis_scale)[rows]
    rhs = (wrench - problem.offset - b[:, n:] @ u[n:])[rows] / scale
    made, *_ = np.linalg.lstsq(b[rows, :n] / scale[:, None], rhs, rcond=None)
    return np.clip(u[:n] / np.maximum(made, 1e-9), 0.8, 1.25)


def run(
    opts: SimOptions,
    model: TorchInverse | OnnxInverse | None = None,
    predictor: Callable[[Array], Array] | None = None,
    chain: ControlChain | None = None,
) -> SimResult:
    """Run one closed-loop simulation (see the module docstring). ``model`` must be loaded
    (``load()``) for the learned controller; ``predictor`` replaces its prediction function;
    ``chain`` (built for ``opts.vehicle``) replaces the one swept from ``opts`` (e.g. with another
    stroke policy)."""
    t_setup = time.perf_counter()
    scenario = scenario_by_name(opts.scenario)
    duration = scenario.duration if opts.duration is None else float(opts.duration)
    if not (math.isfinite(duration) and 0.0 < duration <= 600.0):
        raise FlapinvError(f"--duration {opts.duration!r}: must be a number of seconds in (0, 600]")
    nominal = vehicle_by_name(opts.vehicle)
    vehicle = nominal.with_wing_spread(opts.seed, opts.wing_spread)
    if chain is None:
        chain = swept_chain(opts.vehicle, opts.controller, model, predictor, opts.split_cycle)
    elif chain.vehicle.name != nominal.name:
        raise FlapinvError(f"chain of vehicle {chain.vehicle.name!r} given for --vehicle {opts.vehicle}")
    characterization, problem, allocator, pol = chain.characterization, chain.problem, chain.allocator, chain.policy
    plant = Plant(vehicle, opts.steps_per_beat)
    period = 1.0 / vehicle.flap_hz
    attitude = AttitudeController(nominal, period, actuated=problem.actuated)
    allocator.reset(problem.preferred)
    n_seg = opts.segments_per_beat if scenario.disturbed else 1
    seg = 1.0 / n_seg
    plant.prepare(seg)  # CasADi builds the segment's rollout here, not in the first wingbeat
    setup_s = time.perf_counter() - t_setup

    n_spin, n_run = int(opts.spinup_beats), int(math.ceil(duration * vehicle.flap_hz - 1e-9))
    b0 = plant.body_offset
    x = plant.initial_state()
    x[-1] = -n_spin * period
    recs: dict[str, list[Array]] = {
        k: []
        for k in (
            "t",
            "command",
            "model_wrench",
            "achieved",
            "lift",
            "offset",
            "split",
            "saturated",
            "alloc_fallback",
            "levels",
            "strokes",
            "euler",
            "euler_ref",
            "rates",
            "position",
            "policy_fallback",
            "policy_clipped",
            "predicted",
            "plant_at_phases",
            "policy_s",
        )
    }
    series: dict[str, list[Array]] = {k: [] for k in ("t", "euler", "rates", "position", "wing_angles")}
    last_states = x[None, :]
    previous = None
    trim = np.ones(vehicle.n_wings)
    last_saturated = False
    t_loop, cpu_loop = time.perf_counter(), time.thread_time()
    for k in range(n_spin + n_run):
        held = k < n_spin
        t_beat = (k - n_spin) * period
        q, rates, vel, pos = wingbeat_mean_state(last_states, b0)
        sp = scenario.setpoint(max(t_beat, 0.0))
        q_ref = euler_to_quat(*sp.euler)
        cmd = attitude.command(q, rates, vel, pos, q_ref, sp.rates, sp.altitude, hold=held, saturated=last_saturated)
        alloc = allocator.solve(cmd)
        lift_sat, _, split_sat = chain.targets(alloc.saturated)
        last_saturated = bool(lift_sat.any() or (split_sat is not None and split_sat.any()))
        t0 = time.perf_counter()
        n = vehicle.n_wings
        lifts, offsets, splits = chain.targets(alloc.u)
        stroke = pol.command(lifts * trim, offsets, t_beat, splits)
        policy_s = time.perf_counter() - t0
        inputs = stroke_input(stroke.strokes if previous is None else previous, stroke.strokes)
        previous = stroke.strokes
        parts = []
        for s in range(n_seg):
            t_mid = t_beat + (s + 0.5) * seg * period
            force, torque = scenario.disturbance(t_mid, vehicle.weight) if not held else (None, None)
            ctx = make_context(
                t_beat,
                clamp=held,
                ramp_start=-n_spin * period,
                ramp_duration=period,
                disturbance_force=force,
                disturbance_torque=torque,
            )
            roll = plant.rollout(x, inputs, ctx, seg)
            x = roll.states[-1]
            parts.append(roll)
        states = np.concatenate([p.states[:-1] for p in parts] + [parts[-1].states[-1:]])
        if not np.isfinite(states).all():
            raise FlapinvError(f"plant diverged in the wingbeat starting at t={t_beat:.3f} s")
        angles = np.concatenate([p.angles for p in parts])
        wrench_series = np.concatenate([p.body_wrench for p in parts])
        wrench = wrench_series.mean(axis=0)
        last_states = states
        if held and opts.stand_trim and k >= TRIM_START and (k - TRIM_START) % TRIM_EVERY == 0:
            trim = trim * stand_trim(problem, body_wrench_command_axes(wrench[:3], wrench[3:]), alloc.u, n)
        if k == n_spin - 1:
            x = release_state(x, wrench_series, plant.dt, vehicle, b0)
        if held:
            continue
        r = recs
        r["t"].append(np.array(t_beat))
        r["command"].append(cmd)
        r["model_wrench"].append(alloc.achieved)
        r["achieved"].append(body_wrench_command_axes(wrench[:3], wrench[3:]))
        r["lift"].append(lifts)
        r["saturated"].append(alloc.saturated)
        r["offset"].append(offsets)
        if splits is not None:
            r["split"].append(splits)
        r["alloc_fallback"].append(np.array(alloc.fallback))
        r["levels"].append(np.array(alloc.levels))
        r["strokes"].append(stroke.strokes)
        r["euler"].append(quaternion_to_euler(q))
        r["euler_ref"].append(sp.euler)
        r["rates"].append(rates)
        r["position"].append(pos)
        r["policy_fallback"].append(stroke.fallback if stroke.fallback is not None else np.zeros(n, bool))
        r["policy_clipped"].append(stroke.clipped if stroke.clipped is not None else np.zeros(n, bool))
        r["policy_s"].append(np.array(policy_s))
        if stroke.predicted is not None:
            idx = np.clip(np.rint(stroke.phases * opts.steps_per_beat).astype(int), 0, len(angles) - 1)
            r["predicted"].append(stroke.predicted)
            r["plant_at_phases"].append(np.moveaxis(angles[idx], 0, 1))
        every = opts.record_every
        ts = states[:-1:every, -1]
        series["t"].append(ts)
        series["euler"].append(quaternion_to_euler(states[:-1:every, b0 : b0 + 4]))
        series["rates"].append(states[:-1:every, b0 + 4 : b0 + 7])
        series["position"].append(states[:-1:every, b0 + 10 : b0 + 13])
        series["wing_angles"].append(angles[::every])
    loop_s, loop_cpu_s = time.perf_counter() - t_loop, time.thread_time() - cpu_loop

    beats = {k: np.stack(v) for k, v in recs.items() if v}
    ser = {k: np.concatenate(v) for k, v in series.items()}
    metrics = _metrics(
        opts,
        scenario,
        vehicle,
        problem,
        allocator,
        pol,
        beats,
        ser,
        characterization,
        duration,
        (n_spin + n_run) * period,
        loop_s,
        setup_s,
        model,
        loop_cpu_s,
    )
    metrics["stand_trim_factors"] = [float(v) for v in trim]
    return SimResult(metrics, beats, ser)


def _rms(a: Array, axis: int = 0) -> Array:
    return np.sqrt(np.mean(np.square(a), axis=axis))


def _metrics(
    opts: SimOptions,
    scenario: Scenario,
    vehicle: VehicleParams,
    problem: AllocationProblem,
    allocator: Allocator,
    policy: StrokePolicy,
    beats: dict[str, Array],
    series: dict[str, Array],
    characterization: WingCharacterization,
    duration: float,
    sim_s: float,
    loop_s: float,
    setup_s: float,
    model: TorchInverse | OnnxInverse | None,
    loop_cpu_s: float,
) -> dict[str, Any]:
    scale = np.asarray(problem.axis_scale)
    err = beats["achieved"] - beats["command"]
    rms_cmd = _rms(beats["command"])
    rms_err = _rms(err)
    normalised = [float(e / c) if c > 0.01 * s else None for e, c, s in zip(rms_err, rms_cmd, scale)]
    tracking = float(
        np.sqrt(np.mean(np.sum((err / scale) ** 2, axis=1)))
        / np.sqrt(np.mean(np.sum((beats["command"] / scale) ** 2, axis=1)))
    )
    t = series["t"]
    ref = np.stack([scenario.setpoint(max(float(ti), 0.0)).euler for ti in t])
    att_err = series["euler"] - ref
    att_err[:, 2] = np.angle(np.exp(1j * att_err[:, 2]))
    angle_err = np.linalg.norm(att_err, axis=1)
    beat_err = beats["euler"] - beats["euler_ref"]
    beat_err[:, 2] = np.angle(np.exp(1j * beat_err[:, 2]))
    # beats["euler"] of wingbeat k is the mean over wingbeat k − 1; its time is that wingbeat's middle
    t_mean = beats["t"] - 0.5 / vehicle.flap_hz
    settling = None
    if scenario.step_axis is not None:
        band = 0.1 * abs(scenario.step_size)
        e_axis = np.abs(beat_err[:, scenario.step_axis])
        after = t_mean >= scenario.settle_from
        outside = np.flatnonzero(after & (e_axis > band))
        if after.any() and not outside.size:
            settling = 0.0
        elif outside.size and outside[-1] < len(t_mean) - 1:
            settling = float(max(t_mean[outside[-1] + 1] - scenario.settle_from, 0.0))
    sat_beats = int(beats["saturated"].any(axis=1).sum())
    pol_s = beats["policy_s"] * 1e3
    pol: dict[str, Any] = {
        "name": policy.name,
        "calls": len(pol_s),
        "nan_fallbacks": int(beats["policy_fallback"].sum()),
        "clipped_commands": int(beats["policy_clipped"].sum()),
        "time_ms_p50": float(np.percentile(pol_s, 50)),
        "time_ms_p99": float(np.percentile(pol_s, 99)),
    }
    if hasattr(policy, "phases"):
        pol["phases"] = [float(x) for x in policy.phases]
    if model is not None:
        pol["model_trained_on_offsets"] = model.info.ranges.has_offsets
    calibration = getattr(policy, "calibration", None)
    if calibration is not None:
        pol["calibration"] = calibration.summary()
    decoder = getattr(policy, "split_decoder", None)
    if "split" in beats and beats["strokes"].shape[2] > 3:
        flown = beats["strokes"][:, :, 3]
        pol["split_cycle"] = {
            "decoder_template_rms": None if decoder is None else decoder.residual,
            "allocated_rms": float(_rms(beats["split"].ravel())),
            "flown_rms": float(_rms(flown.ravel())),
            "flown_minus_allocated_rms": float(_rms((flown - beats["split"]).ravel())),
        }
    if "predicted" in beats:
        mae = np.degrees(np.nanmean(np.abs(beats["predicted"] - beats["plant_at_phases"]), axis=(0, 1, 2)))
        pol["predicted_vs_plant_mae_deg"] = dict(zip(("stroke", "elevation", "pitch"), map(float, mae)))
    per_axis = {
        ax: {"rms_error": float(e), "rms_command": float(c), "normalised": n}
        for ax, e, c, n in zip(WRENCH_AXES, rms_err, rms_cmd, normalised)
    }
    return {
        "scenario": scenario.name,
        "controller": policy.name,
        "vehicle": vehicle.name,
        "seed": opts.seed,
        "model": None if model is None else {"kind": model.info.kind, "source": model.info.source},
        "options": asdict(opts),
        "duration_s": duration,
        "wingbeats": len(beats["t"]),
        "flap_hz": vehicle.flap_hz,
        "envelope": envelope_summary(characterization),
        "wrench": {"tracking_error": tracking, "axes": per_axis},
        "attitude": {
            "rms_deg": dict(zip(("roll", "pitch", "yaw"), map(float, np.degrees(_rms(att_err))))),
            "max_deg": dict(zip(("roll", "pitch", "yaw"), map(float, np.degrees(np.abs(att_err).max(0))))),
            "angle_rms_deg": float(np.degrees(_rms(angle_err))),
            "angle_max_deg": float(np.degrees(angle_err.max())),
            "wingbeat_mean_rms_deg": dict(zip(("roll", "pitch", "yaw"), map(float, np.degrees(_rms(beat_err[1:]))))),
        },
        "settling_time_s": settling,
        "saturation": {
            "wingbeats": sat_beats,
            "seconds": sat_beats / vehicle.flap_hz,
            "fraction": sat_beats / max(1, len(beats["t"])),
        },
        "allocation": allocator.stats(),
        "policy": pol,
        "speed": {
            "simulated_s": sim_s,
            "loop_wall_s": loop_s,
            "x_real_time": sim_s / loop_s,
            "loop_cpu_s": loop_cpu_s,
            "setup_s": setup_s,
        },
    }


def write_outputs(result: SimResult, out: Path, plots: bool = True) -> list[Path]:
    """``metrics.json``, ``wingbeats.csv``, ``timeseries.npz`` and (``plots``) the figures."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "metrics.json", out / "wingbeats.csv", out / "timeseries.npz"]
    write_text_atomic(paths[0], json.dumps(result.metrics, indent=2, sort_keys=True) + "\n")
    write_text_atomic(paths[1], wingbeat_csv(result.beats))
    with atomic_path(paths[2]) as tmp, open(tmp, "wb") as fh:  # numpy's stub types every keyword as allow_pickle
        np.savez_compressed(fh, **cast(dict[str, Any], result.series))
    if plots:
        from flapinv.controller.sim.plots import write_plots

        paths += write_plots(result, out)
    return paths


def wingbeat_csv(beats: dict[str, Array]) -> str:
    """Per-wingbeat records as CSV (one column per component; angles rad, wrench N and N·m)."""
    cols: list[tuple[str, Array]] = [("t_s", beats["t"])]
    for key in ("command", "model_wrench", "achieved"):
        cols += [(f"{key}_{ax}", beats[key][:, i]) for i, ax in enumerate(WRENCH_AXES)]
    for key, names in (("euler", ("roll", "pitch", "yaw")), ("euler_ref", ("roll_ref", "pitch_ref", "yaw_ref"))):
        cols += [(n, beats[key][:, i]) for i, n in enumerate(names)]
    n = beats["lift"].shape[1]
    for w in range(n):
        cols += [
            (f"lift_{w}_N", beats["lift"][:, w]),
            (f"amplitude_{w}_rad", beats["strokes"][:, w, 0]),
            (f"offset_{w}_rad", beats["strokes"][:, w, 2]),
            *([(f"split_cycle_{w}", beats["strokes"][:, w, 3])] if beats["strokes"].shape[2] > 3 else []),
            (f"saturated_{w}", beats["saturated"][:, w]),
            (f"policy_fallback_{w}", beats["policy_fallback"][:, w]),
        ]
    cols += [("alloc_fallback", beats["alloc_fallback"]), ("alloc_levels", beats["levels"])]
    lines = [",".join(name for name, _ in cols)]
    for i in range(len(beats["t"])):
        lines.append(",".join(f"{float(c[i]):.9g}" for _, c in cols))
    return "\n".join(lines) + "\n"
