"""HIL replay timing: lockstep speed (× real time) and real-time bridge latency over UDP loopback.

Usage::

    python benchmarks/bench_hil.py [--fixture hil_fixtures/hover] [--model MODEL] [--repeats 3]
                                   [--realtime-duration 60]

Lockstep: ``--repeats`` replays of every committed fixture (the fixture's model), median
simulated seconds per wall second, and per CPU second of the replaying thread (what the
replay costs when other jobs share the cores). Real time: the ``--fixture`` session (60 s of 50 Hz setpoints
for hover) sent at its timestamps over UDP on 127.0.0.1 to a bridge in its own process, latency =
setpoint sent → last wing command of that setpoint received (p50/p99/max, ms), plus lost
commands and deadline misses. ``benchmarks/bench_realtime.py`` measures the same latency next to
the machine's wake-up jitter floor. With ``--model`` (e.g. the quick bench-air export) the real-time run
uses that model instead (its outputs then differ from the golden ones; only timing is reported).
One thread for torch and onnxruntime.
"""

from __future__ import annotations

import argparse
import platform
import shlex
import statistics
import sys
from pathlib import Path

import torch

from flapinv.mavlink_bridge.hil.replay import ReplayOptions, replay

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fixture", type=Path, default=ROOT / "hil_fixtures" / "hover")
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--realtime-duration", type=float, default=None, help="seconds (default: whole fixture)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, one thread")
    print(f"# reproduce: python benchmarks/bench_hil.py {' '.join(shlex.quote(a) for a in sys.argv[1:])}")
    print(
        f"\n| fixture | simulated s | lockstep × real time (median of {args.repeats}) "
        "| × real time per CPU second of the replay | golden |"
    )
    print("|---|---|---|---|---|")
    for fx in sorted(p for p in (ROOT / "hil_fixtures").iterdir() if (p / "fixture.json").exists()):
        runs = [replay(fx, ReplayOptions(lockstep=True)) for _ in range(args.repeats)]
        speed = statistics.median(r["x_real_time"] for r in runs)
        per_cpu = statistics.median(r["x_real_time_cpu"] for r in runs)
        ok = all(r["ok"] for r in runs)
        print(
            f"| {fx.name} | {runs[0]['simulated_s']:.2f} | {speed:.1f} | {per_cpu:.1f} | "
            f"{'match' if ok else 'DIFFERS'} |"
        )
    s = replay(
        args.fixture, ReplayOptions(lockstep=False, rate=1.0, model=args.model, duration_s=args.realtime_duration)
    )
    lat = s["latency_ms"]
    print(
        f"\nreal time, {args.fixture.name}, model {s['model']}: {s['simulated_s']:.1f} s, "
        f"{s['bridge']['setpoints']} setpoints, {lat['n']} answered, missing {s['missing_commands']}, "
        f"deadline misses {s['deadline_misses']}, queue drops {s['bridge']['queue_drops']}"
    )
    print(
        f"latency setpoint → last wing command: p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms, "
        f"max {lat['max']:.2f} ms"
    )
    if args.model is None:
        print(f"golden (wing commands by setpoint): {len(s['golden']['differences'])} differences")


if __name__ == "__main__":
    main()
