"""Batch-1 latency of the exported model: PyTorch, ONNX fp32, ONNX int8, C fp32 and C int8 in one process.

Usage::

    python benchmarks/bench_export.py EXPORT_DIR [--repeats 50] [--cflags "-O2"]

EXPORT_DIR is a folder written by ``flapinv-export`` (its report names the source run,
which must still exist for the PyTorch row). Everything runs single-threaded. Besides
p50/p99 latency it prints MACs per second of each path against the machine's measured
matrix-vector throughput at the encoder GRU's recurrent shape [3·hid × hid], one thread:
the BLAS sgemv behind PyTorch for fp32 paths, and a plain C int8 dot-product loop built
with the same flags for int8 paths (no int8 BLAS is at hand) — i.e. how close each path
gets to what one core does on the kernel that dominates the model.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from flapinv.export import budget, c_harness, onnx_export
from flapinv.export.deploy_model import deploy
from flapinv.export.source import load_source

MATVEC_C = r"""
#include <stdint.h>
float mv_f32(const float *w, const float *x, float *y, int rows, int cols, int reps) {
    float s = 0.0f;
    for (int r = 0; r < reps; ++r) {
        for (int o = 0; o < rows; ++o) {
            float acc = 0.0f;
            for (int i = 0; i < cols; ++i) acc += w[o * cols + i] * x[i];
            y[o] = acc;
        }
        s += y[r % rows];
    }
    return s;
}
int32_t mv_s8(const int8_t *w, const int8_t *x, int32_t *y, int rows, int cols, int reps) {
    int32_t s = 0;
    for (int r = 0; r < reps; ++r) {
        for (int o = 0; o < rows; ++o) {
            int32_t acc = 0;
            for (int i = 0; i < cols; ++i) acc += (int32_t)w[o * cols + i] * x[i];
            y[o] = acc;
        }
        s += y[r % rows];
    }
    return s;
}
"""


def timed(fn, repeats: int, warmup: int = 3) -> dict[str, float]:
    """p50/p99 wall time of ``fn()`` in ms."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        times.append((time.perf_counter_ns() - t0) / 1e6)
    arr = np.array(times)
    return {"p50_ms": float(np.percentile(arr, 50)), "p99_ms": float(np.percentile(arr, 99))}


def matvec_throughput(build: Path, cflags: list[str], rows: int, cols: int) -> dict[str, float]:
    """Measured MACs/s of a plain fp32 and int8 matrix-vector loop at [rows × cols]."""
    src = build / "matvec.c"
    src.write_text(MATVEC_C)
    lib_path = build / "libmatvec.so"
    subprocess.run(["gcc", "-std=c99", *cflags, "-fPIC", "-shared", str(src), "-o", str(lib_path)], check=True)
    lib = ctypes.CDLL(str(lib_path))
    rng = np.random.default_rng(0)
    out = {}
    for kind, dtype, acc in (("f32", np.float32, np.float32), ("s8", np.int8, np.int32)):
        w = (rng.normal(size=(rows, cols)) * 20).astype(dtype)
        x = (rng.normal(size=cols) * 20).astype(dtype)
        y = np.zeros(rows, dtype=acc)
        fn = getattr(lib, f"mv_{kind}")
        fn.restype = ctypes.c_float if kind == "f32" else ctypes.c_int32
        reps = max(1, int(2e8 // (rows * cols)))
        args = (
            w.ctypes.data_as(ctypes.c_void_p),
            x.ctypes.data_as(ctypes.c_void_p),
            y.ctypes.data_as(ctypes.c_void_p),
            rows,
            cols,
        )
        fn(*args, 10)
        t0 = time.perf_counter()
        fn(*args, reps)
        out[kind] = rows * cols * reps / (time.perf_counter() - t0)
    w = torch.randn(rows, cols)
    v = torch.randn(cols)
    reps = max(1, int(2e8 // (rows * cols)))
    torch.mv(w, v)
    t0 = time.perf_counter()
    for _ in range(reps):
        torch.mv(w, v)
    out["blas_f32"] = rows * cols * reps / (time.perf_counter() - t0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("export_dir", type=Path)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--cflags", default="-O2", help="optimization flags for the C builds (e.g. '-O3 -march=native')")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    rep = json.loads((args.export_dir / "report.json").read_text())
    src = load_source(Path(rep["source_run"]["path"]))
    deployed = deploy(src.model, src.features_normalizer, src.targets_normalizer)
    macs = budget.macs(deployed)
    shape = (src.cfg.feature_win, src.n_features)
    rng = np.random.default_rng(0)
    x = (src.features_normalizer.shift + src.features_normalizer.scale * rng.normal(size=shape)).astype(np.float32)
    xn = torch.from_numpy(src.features_normalizer.transform(x)[None].astype(np.float32))
    cflags = shlex.split(args.cflags)
    rows: dict[str, dict[str, float]] = {}
    with torch.inference_mode():
        rows["PyTorch fp32 (training model)"] = timed(lambda: src.model(xn), args.repeats)

    for name, label in (("model_fp32.onnx", "ONNX fp32"), ("model_int8.onnx", "ONNX int8")):
        path = args.export_dir / name
        if path.exists():
            sess = onnx_export.make_session(path, optimized=True)
            feed = {onnx_export.INPUT_NAME: x[None]}
            rows[label] = timed(lambda s=sess, f=feed: s.run(None, f), args.repeats)
    with tempfile.TemporaryDirectory(prefix="flapinv-bench-") as tmp:
        extra = tuple(cflags)
        lib = c_harness.build_shared(args.export_dir / "c", Path(tmp) / "lib.so", extra=extra)
        kernel = c_harness.CKernel(lib, shape, (src.cfg.target_win, 3))
        for mode in ("f32", "s8"):
            if kernel.has(mode):
                rows[f"C {mode.replace('s8', 'int8').replace('f32', 'fp32')}"] = timed(
                    lambda m=mode: kernel.infer_one(m, x), args.repeats
                )
        he = deployed.config.enc_hidden_size
        peak = matvec_throughput(Path(tmp), list(extra), 3 * he, he)
    print(
        f"# flapinv export latency, batch 1, 1 thread, {args.repeats} runs; model {src.cfg.model_name} "
        f"H={shape[0]} F={shape[1]} hid={he}; {macs['total']:,} MACs (C kernels {macs['c_total']:,})"
    )
    print(
        f"# measured matrix-vector throughput [{3 * he}x{he}], C {' '.join(cflags)}: "
        f"BLAS sgemv fp32 {peak['blas_f32'] / 1e9:.2f} GMAC/s (plain C fp32 loop {peak['f32'] / 1e9:.2f}), "
        f"C int8 loop {peak['s8'] / 1e9:.2f} GMAC/s"
    )
    print(f"{'path':32s} {'p50 ms':>9s} {'p99 ms':>9s} {'GMAC/s':>8s} {'of matvec':>9s}")
    for label, r in rows.items():
        n = macs["c_total"] if label.startswith("C ") else macs["total"]
        rate = n / (r["p50_ms"] / 1e3)
        ref = peak["s8"] if "int8" in label else peak["blas_f32"]
        print(f"{label:32s} {r['p50_ms']:9.3f} {r['p99_ms']:9.3f} {rate / 1e9:8.2f} {100 * rate / ref:8.1f}%")
    cmd = " ".join(
        shlex.quote(a)
        for a in [
            sys.executable,
            "benchmarks/bench_export.py",
            str(args.export_dir),
            "--repeats",
            str(args.repeats),
            "--cflags",
            args.cflags,
        ]
    )
    print(f"# reproduce: {cmd}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
