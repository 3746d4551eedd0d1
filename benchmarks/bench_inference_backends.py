"""Which exact backend runs the inverse model fastest in the loop: onnxruntime or the exported C.

Usage::

    python benchmarks/bench_inference_backends.py EXPORT_DIR [EXPORT_DIR ...] [--fixture hil_fixtures/hover]
                                                  [--windows 320] [--repeats 5]

For each ``flapinv-export`` folder (its ``model_fp32.onnx`` and ``c/``), on force windows the
fixture's bridge builds (both wings at random lifts inside the characterization, the eight phases
of random wingbeats: the windows a cache miss runs), µs per window, median of ``--repeats``:

- onnxruntime, one window per run (the batch-1 contract of older exports; I/O bound);
- onnxruntime, 2 / 8 / 16 / 32 windows per run (what :class:`flapinv.controller.inverse.OnnxInverse`
  does with the export's ``batch`` dimension), and the largest difference from the one-window runs;
- the exported C fp32 kernel through ctypes, built with the kernel's own flags (``-O2
  -ffp-contract=off``) and with ``-O3 -march=native`` added, front end (decimation) included, and
  its largest difference from onnxruntime;
- the loop's C backend (:class:`flapinv.controller.inverse_c.CInverse`: the eight-lane form of
  the same kernel, ``-O3 -march=native``), 8 and 16 windows per call, the cache bypassed, and
  whether it gives the ``-O2`` kernel's bits.

One thread everywhere (onnxruntime: one intra-op thread, no spinning).
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flapinv.controller.inverse import OnnxInverse
from flapinv.controller.inverse_c import CInverse, kernel_dims
from flapinv.export import c_harness
from flapinv.export.onnx_export import INPUT_NAME, make_session
from flapinv.mavlink_bridge.assemble import build_bridge
from flapinv.mavlink_bridge.core import BridgeConfig
from flapinv.mavlink_bridge.hil.fixture import open_fixture

ROOT = Path(__file__).resolve().parents[1]
BATCHES = (2, 8, 16, 32)


def loop_windows(fixture: Path, n: int) -> np.ndarray:
    """``n`` forward-time force windows from the fixture's bridge policy (seeded)."""
    fx = open_fixture(fixture)
    bridge = build_bridge(
        fx.model,
        fx.meta["autopilot"]["vehicle"],
        BridgeConfig.from_dict(dict(fx.meta["bridge"], lockstep=True), "fixture.json: bridge"),
        fx.characterization,
    )
    policy, wings = bridge.chain.policy, bridge.chain.vehicle.n_wings
    lo, hi = policy.windows.characterization.lift_range
    rng = np.random.default_rng(0)
    out = []
    while sum(len(w) for w in out) < n:
        out.append(policy.phase_windows(rng.uniform(lo, hi, wings), float(rng.uniform(1.0, 60.0))))
    return np.concatenate(out)[:n]


def per_window(fn: Callable[[], object], n: int, repeats: int) -> float:
    """Median over ``repeats`` of the µs per window of one ``fn()`` covering ``n`` windows."""
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(ts)


def bench(export: Path, forward: np.ndarray, repeats: int) -> None:
    onnx_file, c_dir = export / "model_fp32.onnx", export / "c"
    model = OnnxInverse(onnx_file)
    x = np.ascontiguousarray(forward[:, ::-1] if model._reverse else forward)
    n = len(x)
    session = make_session(onnx_file, optimized=True)

    def ort_rows(rows: int) -> np.ndarray:
        return np.concatenate(
            [session.run(None, {INPUT_NAME: x[i : i + rows]})[0] for i in range(0, n - rows + 1, rows)]
        )

    print(f"\n## {export} ({n} windows)\n")
    print("| backend | µs per window | max abs diff vs onnxruntime batch 1 (rad) |\n|---|---|---|")
    single = ort_rows(1)
    print(f"| onnxruntime, 1 window per run | {per_window(lambda: ort_rows(1), n, repeats):.1f} | – |")
    if model.batched:
        for rows in BATCHES:
            m = n - n % rows
            diff = float(np.abs(ort_rows(rows) - single[:m]).max())
            us = per_window(lambda r=rows: ort_rows(r), m, repeats)
            print(f"| onnxruntime, {rows} windows per run | {us:.1f} | {diff:.2e} |")
    else:
        print("| onnxruntime, batched | – (export with a fixed batch of 1) | – |")
    if not c_dir.is_dir():
        print("| C fp32 kernel | – (no c/ in this folder) | – |")
        return
    dims = kernel_dims(c_dir)
    shapes = ((dims["H"], dims["F"]), (dims["T"], 3))
    with tempfile.TemporaryDirectory(prefix="flapinv-backends-") as tmp:
        for label, extra in (("-O2", ()), ("-O3 -march=native", c_harness.FAST_FLAGS)):
            lib = c_harness.build_shared(c_dir, Path(tmp) / f"k{len(extra)}.so", extra=extra)
            kernel = c_harness.CKernel(lib, *shapes)
            diff = float(np.abs(kernel.infer_raw("f32", x) - single).max())
            us = per_window(lambda k=kernel: k.infer_raw("f32", x), n, repeats)
            print(f"| C fp32 kernel (ctypes, {label}) | {us:.1f} | {diff:.2e} |")
            if not extra:
                reference = kernel.infer_raw("f32", x)[:, 0].astype(np.float64)
    lanes = CInverse(onnx_file)
    lanes.load()
    for rows in (8, 16):
        m = n - n % rows

        def run(r: int = rows, m: int = m) -> np.ndarray:
            return np.concatenate([lanes._run(list(forward[i : i + r])) for i in range(0, m, r)])

        same = "same bits as -O2" if np.array_equal(run(), reference[:m]) else "DIFFERS from -O2"
        diff = float(np.abs(run()[:, None, :] - single[:m]).max())
        us = per_window(run, m, repeats)
        print(f"| C eight-lane kernel, {rows} windows per call ({same}) | {us:.1f} | {diff:.2e} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("exports", type=Path, nargs="+", help="flapinv-export folders")
    ap.add_argument("--fixture", type=Path, default=ROOT / "hil_fixtures" / "hover")
    ap.add_argument("--windows", type=int, default=320)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(f"# {platform.machine()}, Python {platform.python_version()}, load average {os.getloadavg()[0]:.2f}")
    args_line = " ".join(shlex.quote(a) for a in sys.argv[1:])
    print(f"# reproduce: python benchmarks/bench_inference_backends.py {args_line}")
    forward = loop_windows(args.fixture, args.windows)
    for export in args.exports:
        bench(export, forward, args.repeats)


if __name__ == "__main__":
    main()
