"""Per-call cost of each piece of the bridge's per-setpoint path, on a fixture's bridge.

Usage::

    python benchmarks/bench_hotpath.py [--fixture hil_fixtures/hover] [--model PATH] [--calls 400]
                                       [--inference auto|onnxruntime|c]

Builds the fixture's bridge (its model and characterization, lockstep config) and times, ``--calls``
times each, min and median µs: the 16 force windows of one wingbeat (with their cache keys), the
model on 16 windows it has already seen (the exact result cache), the whole stroke policy on cached
windows and on new
ones (8 or 16 new windows per call, run together: a miss-heavy setpoint), one checked
allocation, packing one setpoint's three frames, and decoding one ATTITUDE_QUATERNION datagram.
The model runs as the bridge runs it (``--inference``, default auto: the exported C kernel for the
fixture's MCU-sized model, onnxruntime for a bigger one).
Run it on two checkouts in the same minutes to compare them (issue 15's before/after table in
``benchmarks/results/realtime/``). ``--model`` swaps the fixture's model (e.g. the quick export).
One thread.
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flapinv.controller.commands import EXPORT_BACKENDS
from flapinv.mavlink_bridge.assemble import build_bridge
from flapinv.mavlink_bridge.core import BridgeConfig
from flapinv.mavlink_bridge.hil.fixture import open_fixture
from flapinv.mavlink_bridge.hil.replay import autopilot_packets

ROOT = Path(__file__).resolve().parents[1]
ATTITUDE_QUATERNION = 31


def timed(name: str, fn: Callable[[], object], calls: int) -> None:
    """Print min and median µs of ``calls`` calls of ``fn``."""
    ts = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    print(f"| {name} | {min(ts) * 1e6:.1f} | {float(np.median(ts)) * 1e6:.1f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fixture", type=Path, default=ROOT / "hil_fixtures" / "hover")
    ap.add_argument("--model", type=Path, default=None, help="run directory, export folder or .onnx")
    ap.add_argument("--calls", type=int, default=400)
    ap.add_argument("--inference", default="auto", choices=list(EXPORT_BACKENDS))
    args = ap.parse_args()
    print(f"# {platform.machine()}, Python {platform.python_version()}, load average {os.getloadavg()[0]:.2f}")
    print(f"# reproduce: python benchmarks/bench_hotpath.py {' '.join(shlex.quote(a) for a in sys.argv[1:])}")
    fx = open_fixture(args.fixture)
    bridge = build_bridge(
        args.model or fx.model,
        fx.meta["autopilot"]["vehicle"],
        BridgeConfig.from_dict(
            dict(fx.meta["bridge"], lockstep=True, inference=args.inference), "fixture.json: bridge"
        ),
        fx.characterization,
    )
    chain, n = bridge.chain, bridge.chain.vehicle.n_wings
    policy = chain.policy
    lifts, offsets, t_beat = np.full(n, chain.vehicle.weight / n), np.zeros(n), 12.5
    windows, keys = policy.keyed_phase_windows(lifts, t_beat)
    policy.model.predict(windows, keys)
    stroke = policy.command(lifts, offsets, t_beat)
    flags = [0] * n
    hover = np.array([chain.vehicle.weight, 0.0, 0.0, 0.0])
    datagrams = [p for _, p in autopilot_packets(fx) if p[7] == ATTITUDE_QUATERNION][:200]

    def emit() -> None:
        bridge._emit_command(stroke, lifts, flags, 150, 12480, 12_480_000)
        bridge.take()

    def decode() -> None:
        for d in datagrams:
            bridge.receive(d, 0)

    print(f"# inference: {policy.model.backend_used}")
    print(f"\n| piece ({args.calls} calls) | min µs | median µs |\n|---|---|---|")
    timed(f"force windows and keys ({len(windows)})", lambda: policy.keyed_phase_windows(lifts, t_beat), args.calls)
    timed(f"model on {len(windows)} cached windows", lambda: policy.model.predict(windows, keys), args.calls)
    timed("stroke policy, all windows cached", lambda: policy.command(lifts, offsets, t_beat), args.calls)
    fresh = iter(range(1, 10**9))

    def new_windows() -> None:
        policy.command(lifts * (1.0 + 1e-4 * next(fresh)), offsets, t_beat)

    timed("stroke policy, 8 new windows (both wings at one new lift)", new_windows, max(args.calls // 4, 10))

    def new_windows_each_wing() -> None:
        k = next(fresh)
        policy.command(lifts * (1.0 + 1e-4 * k + 1e-5 * np.arange(n)), offsets, t_beat)

    timed(
        "stroke policy, 16 new windows (each wing at its own new lift)", new_windows_each_wing, max(args.calls // 4, 10)
    )
    timed("checked allocation", lambda: chain.allocator.solve(hover), args.calls)
    timed("pack one setpoint's 3 frames", emit, args.calls)
    ts = []
    for _ in range(max(args.calls // 8, 5)):
        t0 = time.perf_counter()
        decode()
        ts.append((time.perf_counter() - t0) / len(datagrams))
    print(f"| receive one ATTITUDE_QUATERNION datagram | {min(ts) * 1e6:.1f} | {float(np.median(ts)) * 1e6:.1f} |")


if __name__ == "__main__":
    main()
