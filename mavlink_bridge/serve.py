"""The bridge as its own process for real-time replay: ``python -m flapinv.mavlink_bridge.serve``.

On a vehicle the bridge (companion computer) and the autopilot are separate machines; in a
real-time replay they are separate processes, so the replayer's threads never hold the bridge's
GIL. The numeric libraries are pinned before numpy is imported: one OpenMP/OpenBLAS/MKL thread
(no pool that spin-waits after each call against the control loop) and onnxruntime sessions
with one intra/inter-op thread and spinning off (:func:`flapinv.export.onnx_export.make_session`).

Protocol with the parent: arguments in ``argv[1]`` as JSON (``model``, ``vehicle``,
``characterization`` (file), ``config``
(:class:`~flapinv.mavlink_bridge.core.BridgeConfig` fields), ``port``, ``rate``, ``profile``,
``busy_poll``);
one line ``ready`` on stdout once the bridge listens; the bridge serves until stdin closes, then
prints one JSON line: the bridge's counters and final state, garbage collections (count,
longest, total ms), CPU seconds per thread, the bridge's own time per answered setpoint
(``setpoint_us``: datagram read → processing start (queued), processing until its last wing
command was sent, the loop thread's CPU time in it, and read → sent; µs percentiles) and with
``profile`` per-stage timings (µs).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import gc  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

STAGES = ("allocation", "windows", "inference", "packing", "control")


class GcTimer:
    """Times every garbage collection (``gc.callbacks``)."""

    def __init__(self) -> None:
        self.durations: list[float] = []
        self._t0 = 0.0

    def __call__(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
        else:
            self.durations.append(time.perf_counter() - self._t0)

    def summary(self) -> dict[str, float]:
        d = self.durations
        return {"collections": len(d), "max_ms": max(d, default=0.0) * 1e3, "total_ms": sum(d) * 1e3}


def _timed(fn: Callable[..., Any], out: list[float]) -> Callable[..., Any]:
    def run(*args: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kw)
        finally:
            out.append((time.perf_counter() - t0) * 1e6)

    return run


def instrument(core: Any) -> dict[str, list[float]]:
    """Wrap the hot-path calls of ``core`` with timers; µs per call by stage."""
    t: dict[str, list[float]] = {k: [] for k in STAGES}
    chain = core.chain
    chain.allocator.solve = _timed(chain.allocator.solve, t["allocation"])
    policy = chain.policy
    if hasattr(policy, "predictor"):
        policy.predictor = _timed(policy.predictor, t["inference"])
        windows = policy.windows
        policy.windows = type(
            "TimedWindows",
            (),
            {
                "characterization": windows.characterization,
                "fs": windows.fs,
                "windows": staticmethod(_timed(windows.windows, t["windows"])),
                "keyed_windows": staticmethod(_timed(windows.keyed_windows, t["windows"])),
            },
        )()
    core._emit_command = _timed(core._emit_command, t["packing"])
    core._control = _timed(core._control, t["control"])
    return t


def thread_cpu(names: dict[int, str]) -> dict[str, float]:
    """CPU seconds (user + system) of each thread of this process (Linux /proc), keyed by the
    Python thread name of its id (``names``) or the kernel's name for threads Python did not start."""
    out: dict[str, float] = {}
    tick = os.sysconf("SC_CLK_TCK")
    for task in sorted(Path("/proc/self/task").iterdir()):
        try:
            comm = (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        key = f"{names.get(int(task.name), comm)}#{task.name}"
        out[key] = (int(fields[11]) + int(fields[12])) / tick
    return out


def _percentiles(values: list[float]) -> dict[str, float | int]:
    import numpy as np

    if not values:
        return {"n": 0}
    a = np.asarray(values)
    return {
        "n": int(a.size),
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "p99.9": float(np.percentile(a, 99.9)),
        "max": float(a.max()),
    }


def _cache_counts(core: Any) -> dict[str, int]:
    """Hits and misses of the model's exact result cache (zeros without a learned model)."""
    cache = getattr(getattr(core.chain.policy, "model", None), "cache", None)
    return {"hits": getattr(cache, "hits", 0), "misses": getattr(cache, "misses", 0)}


def serve(spec: dict[str, Any]) -> dict[str, Any]:
    """Build the bridge of ``spec``, serve it until stdin closes; the summary."""
    from flapinv.mavlink_bridge.assemble import build_bridge
    from flapinv.mavlink_bridge.core import FAILSAFE, BridgeConfig
    from flapinv.mavlink_bridge.link import BridgeLink

    model = Path(spec["model"]) if spec.get("model") else None
    wing = Path(spec["characterization"]) if spec.get("characterization") else None
    core = build_bridge(model, spec["vehicle"], BridgeConfig(**spec["config"]), wing)
    stages = instrument(core) if spec.get("profile") else None
    link = BridgeLink(
        core, f"udpin:127.0.0.1:{int(spec['port'])}", rate=float(spec["rate"]), busy_poll=bool(spec.get("busy_poll"))
    )
    link.start()
    gct = GcTimer()
    gc.callbacks.append(gct)
    names = {t.native_id: t.name for t in threading.enumerate() if t.native_id is not None}
    cpu_start = thread_cpu(names)
    wall0, cpu0 = time.monotonic(), time.process_time()
    print("ready", flush=True)
    sys.stdin.read()
    wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
    cpu_end = thread_cpu(names)
    gc.callbacks.remove(gct)
    link.close()
    s = core.stats
    out: dict[str, Any] = {
        "bridge": s.as_dict(),
        "state": "failsafe" if core.state == FAILSAFE else ("active" if core.state else "waiting"),
        "n_wings": core.chain.vehicle.n_wings,
        "allocator": core.chain.allocator.backend,
        "inference": getattr(getattr(core.chain.policy, "model", None), "backend_used", "none"),
        "gc": gct.summary(),
        "inference_cache": _cache_counts(core),
        "wall_s": wall,
        "process_cpu_s": cpu,
        "thread_cpu_s": {k: round(v - cpu_start.get(k, 0.0), 3) for k, v in cpu_end.items()},
        "threads_env": {v: os.environ.get(v) for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")},
    }
    steps = link.step_times
    out["setpoint_us"] = {
        "queued": _percentiles([a * 1e6 for a, _, _ in steps]),
        "processing": _percentiles([b * 1e6 for _, b, _ in steps]),
        "processing_cpu": _percentiles([c * 1e6 for _, _, c in steps]),
        "read_to_sent": _percentiles([(a + b) * 1e6 for a, b, _ in steps]),
    }
    if stages is not None:
        out["stages_us"] = {k: _percentiles(v) for k, v in stages.items()}
    return out


def main() -> None:
    try:
        summary = serve(json.loads(sys.argv[1]))
    except Exception as exc:  # reported to the parent as one line; it raises it there
        print(json.dumps({"error": f"{type(exc).__name__}: {exc}"}), flush=True)
        raise SystemExit(1) from None
    print(json.dumps(summary), flush=True)


if __name__ == "__main__":
    main()
