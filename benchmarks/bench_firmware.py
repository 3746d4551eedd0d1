"""Firmware cost of an export: instructions per inference and per MAC (fp32 and int8, each
Cortex-M target, exact QEMU -icount counts), and host batch-1 latency of the firmware's C build
against onnxruntime in the same process.

Usage::

    python benchmarks/bench_firmware.py EXPORT_DIR [--events 4] [--repeats 200]

EXPORT_DIR is a folder written by ``flapinv-export --int8``; its source run must still exist
(the recorded test windows come from it). Single-threaded throughout.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from flapinv.export import c_harness, onnx_export
from flapinv.firmware_sim.build import PATHS, build_firmware, have_arm_toolchain, have_qemu
from flapinv.firmware_sim.report import recorded_windows
from flapinv.firmware_sim.run import run_firmware

ONNX_FILES = {"fp32": "model_fp32.onnx", "int8": "model_int8.onnx"}


def _latency_us(fn, windows: np.ndarray, repeats: int) -> tuple[float, float]:
    times = []
    for i in range(repeats):
        w = windows[i % len(windows)]
        t0 = time.perf_counter()
        fn(w)
        times.append(time.perf_counter() - t0)
    t = np.asarray(times) * 1e6
    return float(np.percentile(t, 50)), float(np.percentile(t, 99))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("export_dir", type=Path)
    p.add_argument("--events", type=int, default=4, help="test windows per QEMU run (default 4)")
    p.add_argument("--repeats", type=int, default=200, help="host latency repeats (default 200)")
    p.add_argument("--timeout", type=float, default=600.0)
    args = p.parse_args()
    rep = json.loads((args.export_dir / "report.json").read_text())
    macs = rep["macs"]["c_total"]
    windows = recorded_windows(args.export_dir, args.events)[0]
    print(f"{args.export_dir}: {macs:,} MACs per inference, window {windows.shape[1:]}")
    print(f"{'target':10s} {'path':5s} {'instructions':>14s} {'instr/MAC':>10s} {'flash B':>10s} {'RAM B':>9s}")
    with tempfile.TemporaryDirectory(prefix="bench-fw-") as tmp:
        if have_arm_toolchain() and have_qemu():
            for target in ("cortex-m4", "cortex-m7"):
                for path in PATHS:
                    img = build_firmware(args.export_dir, target, Path(tmp) / f"{target}-{path}", path)
                    if not img.fits_machine:
                        print(
                            f"{target:10s} {path:5s} {'(does not fit the QEMU machine)':>25s} "
                            f"{img.sizes['flash']:>10,} {img.sizes['ram']:>9,}"
                        )
                        continue
                    insn = int(run_firmware(img, windows, args.timeout).instructions.max())
                    print(
                        f"{target:10s} {path:5s} {insn:>14,} {insn / macs:>10.2f} {img.sizes['flash']:>10,} "
                        f"{img.sizes['ram']:>9,}"
                    )
        else:
            print("(arm-none-eabi-gcc or qemu-system-arm missing: no Cortex-M rows)")
        lib = c_harness.build_shared(args.export_dir / "c", Path(tmp) / "libflapinv.so")
        h, f = windows.shape[1:]
        kernel = c_harness.CKernel(lib, (h, f), (rep["model"]["shapes"]["target_win"], 3))
        print(f"\nhost batch-1 latency, one thread, same process ({args.repeats} repeats)")
        print(f"{'path':22s} {'p50 us':>9s} {'p99 us':>9s}")
        w32 = np.ascontiguousarray(windows, dtype=np.float32)
        for path in PATHS:
            mode = "s8" if path == "int8" else "f32"
            if kernel.has(mode):
                p50, p99 = _latency_us(lambda w, m=mode: kernel.infer_one(m, w), w32, args.repeats)
                print(f"{'firmware C ' + path:22s} {p50:>9.1f} {p99:>9.1f}")
            onnx = args.export_dir / ONNX_FILES[path]
            if onnx.is_file():
                sess = onnx_export.make_session(onnx)
                name_in = onnx_export.INPUT_NAME
                p50, p99 = _latency_us(lambda w, s=sess, n=name_in: s.run(None, {n: w[None]}), w32, args.repeats)
                print(f"{'onnxruntime ' + path:22s} {p50:>9.1f} {p99:>9.1f}")


if __name__ == "__main__":
    main()
