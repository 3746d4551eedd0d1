"""Real-time latency of the bridge against the machine's own wake-up jitter, in one invocation.

Usage::

    python benchmarks/bench_realtime.py [--fixture hil_fixtures/hover] [--model PATH ...]
                                        [--duration 60] [--floor-duration S] [--load N] [--profile]
                                        [--busy-poll]

1. Floor: a C loop (compiled with gcc at run time in a temporary folder) that sleeps to absolute
   deadlines at the control period (the fixture's setpoint period) with
   ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` and records how late each wake-up is:
   the best any process on this machine can do right now. After each wake-up it runs a fixed
   piece of work (a dependent floating-point chain sized to ``WORK_MS`` back to back) and
   records how long it took, once for register-only arithmetic (the core's speed) and once for a
   walk through a 4 MiB working set (what the caches kept through the sleep): where other
   tenants of the host reuse the caches while a virtual CPU idles, the same instructions take
   longer in a 50 Hz loop than in a hot benchmark loop, and this says by how much.
2. The bridge: a real-time replay of the fixture (``flapinv hil replay --rate 1``) with the
   bridge in its own process (:mod:`flapinv.mavlink_bridge.serve`) and the replayer (the
   autopilot's side) in this one, over UDP on 127.0.0.1; latency = setpoint sent → last wing
   command of that setpoint received (kernel receive stamp). Once per ``--model`` (default: the
   fixture's own model; a run directory, an export folder or an ``.onnx``).

Printed per run: p50/p99/p99.9/max (ms), commands that arrived after their wingbeat started
(late), setpoints the bridge never counted (lost), setpoints without a complete answer
(missing), the golden comparison (fixture model only) and the ratio of the bridge's p99 to the
floor's p99; then the bridge's own time per answered setpoint, measured in its process (the
datagram read → the last wing command sent, split into queued and processing), next to the
end-to-end latency, and the loop thread's CPU time in that processing (what the bridge itself
costs, which other jobs on the machine do not stretch as they stretch wall time).
``--load N`` runs N CPU-bound processes during both measurements. ``--profile``
adds per-stage timings, GC pauses and CPU per thread from the bridge process. ``--busy-poll``
makes the bridge poll its socket instead of sleeping (one core at 100 %).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flapinv.controller.commands import EXPORT_BACKENDS
from flapinv.mavlink_bridge.hil.fixture import open_fixture
from flapinv.mavlink_bridge.hil.replay import ReplayOptions, replay

ROOT = Path(__file__).resolve().parents[1]

PROBE_C = r"""
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define CHASE_WORDS ((4L << 20) / 8) /* a 4 MiB working set */

static volatile double sink;
static long *chain;

static double now_ms(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
}

/* Core speed only: a dependent floating-point chain in registers. */
static double compute(long n) {
    double x = 1.0, t0 = now_ms();
    for (long i = 0; i < n; ++i) x = x * 1.0000001 + 1e-9;
    sink = x;
    return now_ms() - t0;
}

/* Memory: a dependent walk through a random cycle over the working set (caches and TLB). */
static double memory(long n) {
    long p = 0;
    double t0 = now_ms();
    for (long i = 0; i < n; ++i) p = chain[p];
    sink = (double)p;
    return now_ms() - t0;
}

static int cmp(const void *a, const void *b) {
    double d = *(const double *)a - *(const double *)b;
    return (d > 0) - (d < 0);
}

static long sized(double (*work)(long), double ms) {
    long n = 100000;
    for (int k = 0; k < 20; ++k) work(n);
    return (long)(n * ms / work(n));
}

static double hot_median(double (*work)(long), long n) {
    double t[101];
    for (int k = 0; k < 101; ++k) t[k] = work(n);
    qsort(t, 101, sizeof(double), cmp);
    return t[50];
}

/* out: n lateness (ms), n work times after each wake-up (ms; even wake-ups compute, odd ones
   memory), then the back-to-back medians of compute and memory. */
int main(int argc, char **argv) {
    long period_ns = atol(argv[1]), n = atol(argv[2]);
    double work_ms = atof(argv[3]);
    double *out = malloc(sizeof(double) * (2 * n + 2));
    long *perm = malloc(sizeof(long) * CHASE_WORDS);
    chain = malloc(sizeof(long) * CHASE_WORDS);
    srand(1);
    for (long i = 0; i < CHASE_WORDS; ++i) perm[i] = i;
    for (long i = CHASE_WORDS - 1; i > 0; --i) {
        long j = rand() % (i + 1), t = perm[i];
        perm[i] = perm[j];
        perm[j] = t;
    }
    for (long i = 0; i < CHASE_WORDS; ++i) chain[perm[i]] = perm[(i + 1) % CHASE_WORDS];
    long n_compute = sized(compute, work_ms), n_memory = sized(memory, work_ms);
    out[2 * n] = hot_median(compute, n_compute);
    out[2 * n + 1] = hot_median(memory, n_memory);
    struct timespec next, now;
    clock_gettime(CLOCK_MONOTONIC, &next);
    for (long k = 0; k < n; ++k) {
        next.tv_nsec += period_ns;
        while (next.tv_nsec >= 1000000000L) { next.tv_nsec -= 1000000000L; next.tv_sec += 1; }
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
        clock_gettime(CLOCK_MONOTONIC, &now);
        out[k] = (now.tv_sec - next.tv_sec) * 1e3 + (now.tv_nsec - next.tv_nsec) * 1e-6;
        out[n + k] = k % 2 ? memory(n_memory) : compute(n_compute);
    }
    fwrite(out, sizeof(double), 2 * n + 2, stdout);
    return 0;
}
"""
WORK_MS = 1.0


@dataclass
class Floor:
    """The machine's floor at the control period: how late each absolute wake-up is (ms), and how
    long two fixed pieces of work (each ``WORK_MS`` back to back) take right after a wake-up (ms):
    ``compute`` (registers only: the core's speed) and ``memory`` (a walk through a 4 MiB working
    set: what the caches kept through the sleep), with their back-to-back medians."""

    lateness: np.ndarray
    compute: np.ndarray
    memory: np.ndarray
    compute_hot: float
    memory_hot: float


def floor_probe(period_s: float, duration_s: float) -> Floor:
    """The C probe: ``duration_s / period_s`` absolute sleeps, each followed by one of the works."""
    with tempfile.TemporaryDirectory(prefix="flapinv-floor-") as tmp:
        src, exe = Path(tmp) / "probe.c", Path(tmp) / "probe"
        src.write_text(PROBE_C)
        subprocess.run(["gcc", "-O2", str(src), "-o", str(exe)], check=True)
        n = max(int(round(duration_s / period_s)), 10)
        out = subprocess.run(
            [str(exe), str(int(round(period_s * 1e9))), str(n), str(WORK_MS)], check=True, capture_output=True
        ).stdout
    v = np.frombuffer(out, dtype=np.float64)
    work = v[n : 2 * n]
    return Floor(v[:n], work[0::2], work[1::2], float(v[2 * n]), float(v[2 * n + 1]))


def stats(values: np.ndarray) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64)
    return {
        "n": int(v.size),
        "p50": float(np.percentile(v, 50)),
        "p99": float(np.percentile(v, 99)),
        "p99.9": float(np.percentile(v, 99.9)),
        "max": float(v.max()),
    }


def start_load(n: int) -> list[subprocess.Popen]:
    """``n`` CPU-bound processes (busy loops) until stopped."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fixture", type=Path, default=ROOT / "hil_fixtures" / "hover")
    ap.add_argument(
        "--model",
        type=Path,
        action="append",
        default=None,
        help="run directory, export folder or .onnx (repeatable; default: the fixture's model)",
    )
    ap.add_argument("--duration", type=float, default=60.0, help="seconds of fixture replayed per model")
    ap.add_argument(
        "--floor-duration", type=float, default=None, help="seconds of the floor probe (default --duration)"
    )
    ap.add_argument("--load", type=int, default=0, help="CPU-bound processes running during the measurements")
    ap.add_argument("--profile", action="store_true", help="per-stage timings from the bridge process")
    ap.add_argument(
        "--inference",
        action="append",
        default=None,
        choices=list(EXPORT_BACKENDS),
        help="what runs the model (repeatable: each model once per choice; default: the fixture's bridge config)",
    )
    ap.add_argument(
        "--busy-poll", action="store_true", help="the bridge polls its socket instead of sleeping (one core at 100 %%)"
    )
    ap.add_argument("--json", type=Path, default=None, help="also write the results as JSON")
    ap.add_argument("--plot", type=Path, default=None, help="also draw the latency distributions (PNG)")
    args = ap.parse_args()
    fixture = open_fixture(args.fixture)
    period = 1.0 / float(fixture.meta["bridge"]["setpoint_hz"])
    print(
        f"# {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"load average at start {os.getloadavg()[0]:.2f} (other jobs on this machine count)"
    )
    print(f"# reproduce: python benchmarks/bench_realtime.py {' '.join(shlex.quote(a) for a in sys.argv[1:])}")
    load = start_load(args.load)
    results: dict[str, object] = {"load_processes": args.load}
    try:
        probe = floor_probe(period, args.floor_duration or args.duration)
        floor = stats(probe.lateness)
        results["floor_ms"] = floor
        print(
            f"\nfloor: C clock_nanosleep(TIMER_ABSTIME) every {period * 1e3:g} ms, {floor['n']} wake-ups, "
            f"lateness p50 {floor['p50']:.3f} ms, p99 {floor['p99']:.3f} ms, p99.9 {floor['p99.9']:.3f} ms, "
            f"max {floor['max']:.3f} ms"
        )
        for kind, after, hot in (
            ("compute", probe.compute, probe.compute_hot),
            ("memory", probe.memory, probe.memory_hot),
        ):
            w = stats(after)
            results[f"floor_{kind}_ms"] = {**w, "back_to_back": hot, "slowdown_p50": w["p50"] / hot}
            print(
                f"floor, {kind}: C work of {hot:.3f} ms back to back takes after a wake-up p50 {w['p50']:.3f} / "
                f"p99 {w['p99']:.3f} / max {w['max']:.3f} ms (p50 ×{w['p50'] / hot:.2f})"
            )
        print(
            "\n| model | setpoints | p50 ms | p99 ms | p99.9 ms | max ms | late | lost | missing | golden "
            "| p99 / floor p99 |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        runs = []
        for model, inference in [(m, i) for m in args.model or [None] for i in args.inference or [None]]:
            s = replay(
                args.fixture,
                ReplayOptions(
                    lockstep=False,
                    rate=1.0,
                    model=model,
                    duration_s=args.duration,
                    profile=args.profile,
                    busy_poll=args.busy_poll,
                    inference=inference,
                ),
            )
            lat = stats(np.asarray(s["latencies_ms"])) if s.get("latencies_ms") else s["latency_ms"]
            golden = s.get("golden")
            own = model is None or Path(model).resolve() == fixture.model.resolve()
            verdict = (
                "–"
                if golden is None or not own
                else ("match" if not golden["differences"] else f"{len(golden['differences'])} differences")
            )
            name = Path(s["model"]).name if model is not None else f"{fixture.root.name}/{fixture.meta['model']}"
            name += f" [{s.get('bridge_process', {}).get('inference', '?')}]"
            print(
                f"| {name} | {s['bridge']['setpoints']} | {lat['p50']:.2f} | {lat['p99']:.2f} | "
                f"{lat.get('p99.9', float('nan')):.2f} | {lat['max']:.2f} | {s['deadline_misses']} | "
                f"{s.get('lost_setpoints', '–')} | {s['missing_commands']} | {verdict} | "
                f"{lat['p99'] / floor['p99']:.1f} |"
            )
            proc = s.get("bridge_process", {})
            runs.append(
                {
                    "model": str(model or fixture.model),
                    "label": name,
                    "latencies_ms": list(s.get("latencies_ms") or []),
                    "latency_ms": lat,
                    "late": s["deadline_misses"],
                    "lost": s.get("lost_setpoints"),
                    "missing": s["missing_commands"],
                    "golden": verdict,
                    "bridge_process": proc,
                }
            )
        results["runs"] = runs
    finally:
        for p in load:
            p.kill()
            p.wait()
    print(
        "\nthe bridge's own time per answered setpoint (in its process: datagram read → last wing command "
        "sent = queued + processing), ms, next to the end-to-end latency:\n"
    )
    print(
        "| model | end-to-end p50 | p99 | max | bridge read→sent p50 | p99 | p99.9 | max "
        "| processing p99 | queued p99 | processing CPU p50 | p99 | max |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        own = r["bridge_process"].get("setpoint_us", {})
        rs, pr, qu, cpu = (own.get(k, {}) for k in ("read_to_sent", "processing", "queued", "processing_cpu"))
        lat = r["latency_ms"]
        if rs.get("n"):
            print(
                f"| {r['label']} | {lat['p50']:.2f} | {lat['p99']:.2f} | {lat['max']:.2f} | "
                f"{rs['p50'] / 1e3:.3f} | {rs['p99'] / 1e3:.3f} | {rs['p99.9'] / 1e3:.3f} | {rs['max'] / 1e3:.3f} | "
                f"{pr['p99'] / 1e3:.3f} | {qu['p99'] / 1e3:.3f} | {cpu['p50'] / 1e3:.3f} | {cpu['p99'] / 1e3:.3f} | "
                f"{cpu['max'] / 1e3:.3f} |"
            )
    for r in runs:
        proc = r["bridge_process"]
        if proc:
            print(
                f"\n{r['label']}: allocator {proc['allocator']}, inference {proc['inference']}, "
                f"GC {proc['gc']['collections']} collections (longest {proc['gc']['max_ms']:.2f} ms), "
                f"result cache {proc.get('inference_cache', {}).get('hits', 0)} hits / "
                f"{proc.get('inference_cache', {}).get('misses', 0)} misses, "
                f"bridge CPU {proc['process_cpu_s']:.2f} s in {proc['wall_s']:.1f} s wall, threads "
                + ", ".join(f"{k} {v:.2f} s" for k, v in proc["thread_cpu_s"].items())
            )
            for stage, st in proc.get("stages_us", {}).items():
                if st.get("n"):
                    print(f"  {stage:10s} p50 {st['p50']:8.1f} µs  p99 {st['p99']:8.1f} µs  max {st['max']:8.1f} µs")
    print(f"\n# load average at end {os.getloadavg()[0]:.2f}")
    if args.json:
        slim = {**results, "runs": [{k: v for k, v in r.items() if k != "latencies_ms"} for r in runs]}
        args.json.write_text(json.dumps(slim, indent=2) + "\n")
    if args.plot:
        shown = [a for a in sys.argv[1:] if a not in (str(args.plot), str(args.json), "--plot", "--json")]
        plot(args.plot, runs, probe, " ".join(shown))


def plot(path: Path, runs: list[dict], probe: Floor, command: str) -> None:
    """Exceedance curves (share of setpoints slower than x) of each run's end-to-end latency and
    of the floor probe's wake-up lateness and work-after-wake-up times."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))

    def curve(values: np.ndarray, label: str, **kw: object) -> None:
        v = np.sort(np.asarray(values, dtype=np.float64))
        ax.step(v, 1.0 - np.arange(v.size) / v.size, where="post", label=label, **kw)

    for r in runs:
        if r["latencies_ms"]:
            curve(np.asarray(r["latencies_ms"]), f"{r['label']}: setpoint → last wing command")
    curve(probe.lateness, "floor: wake-up lateness (C)", color="0.3", linestyle=":")
    curve(probe.memory, "floor: 4 MiB walk after wake-up (C; 1 ms back to back)", color="0.5", linestyle="--")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_ylim(1e-4, 1.0)
    ax.axhline(0.01, color="0.8", linewidth=0.8)
    ax.set_xlabel("ms")
    ax.set_ylabel("share of samples slower than x")
    ax.set_title(textwrap.fill(f"bench_realtime.py {command}", 100), fontsize=7)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)


if __name__ == "__main__":
    main()
