"""Controller timing: allocation solve time (Python/CasADi and generated C) and closed-loop speed.

Usage::

    python benchmarks/bench_controller.py [--model RUN_DIR|EXPORT_DIR] [--solves 2000] [--repeats 3]

Allocation: ``--solves`` random wrench commands per vehicle preset (thrust 1 ± 0.3 W, torques
± 60 % of each axis' authority, so a good share saturate), each through the checked
:class:`~flapinv.controller.allocation.Allocator` (all priority levels, checks and fallbacks;
p50/p99 of the wall time per solve), and the level-0 QP of the same commands in generated C
(CasADi code generator + DAQP, gcc -O2, 50 repetitions per problem, answers compared with
the Python QP). Simulation: hover and step-roll, ``--repeats`` runs each, for every controller
(learned only with ``--model``), reporting the median of simulated seconds per wall second of
the loop (spin-up included, setup excluded) and of the loop's CPU seconds (its thread's time:
what it costs on a machine shared with other jobs); the model's exact result cache is cleared
before every repeat, so a repeat does not reuse the answers of the one before.
One thread for torch and onnxruntime throughout.
"""

from __future__ import annotations

import argparse
import platform
import shlex
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np
import torch

from flapinv.controller.allocation import Allocator, vehicle_problem
from flapinv.controller.chain import CONTROLLERS
from flapinv.controller.characterization import TrainingRanges
from flapinv.controller.codegen import qp_function, time_c
from flapinv.controller.inverse import open_model
from flapinv.controller.sim.characterize import vehicle_characterization
from flapinv.controller.sim.simulate import SimOptions, run
from flapinv.controller.vehicle import vehicle_by_name


def bench_allocation(vehicle_name: str, solves: int, seed: int = 0) -> None:
    vehicle = vehicle_by_name(vehicle_name)
    problem = vehicle_problem(vehicle, vehicle_characterization(vehicle, TrainingRanges.from_provenance(None)))
    alloc = Allocator(problem)
    alloc.reset(problem.preferred)
    rng = np.random.default_rng(seed)
    scale = np.asarray(problem.axis_scale)
    spread = np.array([0.3, 0.6, 0.6, 0.6]) * problem.actuated
    qps = []
    for _ in range(solves):
        cmd = np.array([vehicle.weight, 0.0, 0.0, 0.0]) + rng.uniform(-1.0, 1.0, 4) * spread * scale
        h, g = alloc._quadratic((0, 1, 2, 3), cmd / scale, alloc.previous)
        qps.append((h, g, alloc._lb.copy(), alloc._ub.copy()))
        alloc.solve(cmd)
    st = alloc.stats()
    t = np.asarray(alloc.solve_times) * 1e6
    sat = sum(
        1
        for h, g, lb, ub in qps
        if np.any(np.abs(np.clip(np.linalg.solve(h, -g), lb, ub) - np.linalg.solve(h, -g)) > 0)
    )
    print(
        f"allocation {vehicle_name:5s} checked solve, all levels ({alloc.backend}): "
        f"p50 {np.percentile(t, 50):7.1f} µs  "
        f"p99 {np.percentile(t, 99):7.1f} µs  ({solves} solves, {sat} saturated, {st['fallbacks']} fallbacks)"
    )
    if shutil.which("gcc") is None:
        print(f"allocation {vehicle_name:5s} generated C: skipped (no gcc)")
        return
    with tempfile.TemporaryDirectory() as work:
        x_c, ns = time_c(qps, Path(work))
    fn = qp_function(problem.n_vars)
    x_py = np.array([np.asarray(fn(*q)).ravel() for q in qps])
    print(
        f"allocation {vehicle_name:5s} generated C DAQP (level-0 QP only):       "
        f"p50 {np.percentile(ns, 50) / 1e3:7.2f} µs  "
        f"p99 {np.percentile(ns, 99) / 1e3:7.2f} µs  (max |C − Python| {np.abs(x_c - x_py).max():.1e})"
    )


def bench_simulation(model_path: Path | None, repeats: int, backend: str) -> None:
    model = None
    if model_path is not None:
        model = open_model(model_path, backend)
        model.load()
        print(f"model {model.info.source} ({model.info.kind}, backend {model.backend_used})")
    for scenario in ("hover", "step-roll"):
        for controller in CONTROLLERS:
            if controller == "learned" and model is None:
                continue
            speeds, walls, cpus = [], [], []
            for _ in range(repeats):
                if model is not None:
                    model.cache.clear()  # every repeat starts cold, as one simulation does
                m = run(
                    SimOptions(scenario=scenario, controller=controller), model if controller == "learned" else None
                )
                speeds.append(m.metrics["speed"]["x_real_time"])
                walls.append(m.metrics["speed"]["loop_wall_s"])
                cpus.append(m.metrics["speed"]["loop_cpu_s"])
            sim_s = m.metrics["speed"]["simulated_s"]
            print(
                f"simulate {scenario:9s} {controller:12s} {statistics.median(speeds):6.1f}× real time "
                f"({sim_s:.2f} s simulated in {statistics.median(walls):.2f} s; runs "
                f"{', '.join(f'{s:.1f}' for s in speeds)}×; loop CPU {statistics.median(cpus):.2f} s = "
                f"{sim_s / statistics.median(cpus):.1f}× real time per CPU second; "
                f"policy p50 {m.metrics['policy']['time_ms_p50']:.2f} ms)"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--backend", default="onnxruntime")
    parser.add_argument("--solves", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cpu = platform.processor() or platform.machine()
    print(f"casadi {ca.__version__} | torch {torch.__version__} | numpy {np.__version__} | {cpu}")
    for name in ("pair", "quad"):
        bench_allocation(name, args.solves)
    bench_simulation(args.model, args.repeats, args.backend)
    print("reproduce: python benchmarks/bench_controller.py " + " ".join(shlex.quote(a) for a in sys.argv[1:]))


if __name__ == "__main__":
    main()
