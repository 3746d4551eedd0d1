"""The export stage end to end: run directory → ONNX fp32/int8, C, parity report, manifest.

Everything is built in a temporary folder next to OUT_DIR and renamed into place only
when every step succeeded, so a failed export leaves no partial output (and an existing
OUT_DIR untouched unless ``force``); temporary folders of killed exports are removed by the next.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flapinv import __version__
from flapinv.atomic import atomic_dir
from flapinv.data.dataset import Dataset
from flapinv.errors import FlapinvError
from flapinv.export import budget, c_emitter, c_harness, onnx_export, parity, quantize, report
from flapinv.export.deploy_model import capture_taps, deploy, describe, reference_predict, run_deployed
from flapinv.export.frontend import model_windows
from flapinv.export.golden import run_int8
from flapinv.export.int8_model import build_int_model, c_unsupported
from flapinv.export.source import ExportSource, load_source, open_source_dataset, run_dir_digest
from flapinv.export.windows import WindowSet, calibration_windows, split_windows
from flapinv.models.registry import count_parameters

DEFAULT_CALIBRATION = 256
DEFAULT_METHOD = "minmax"
FP32_ONNX = "model_fp32.onnx"
INT8_ONNX = "model_int8.onnx"
C_DIR = "c"
TOLERANCES = {
    "onnx_fp32_max_abs_err": 1e-5,
    "c_fp32_max_abs_err": 1e-4,
    "int8_median_mae_rel": 0.05,
    "deploy_max_abs_err": 1e-5,
}


@dataclass
class ExportOptions:
    """What to export; ``calibration``/``calibration_method`` only apply with ``int8``."""

    int8: bool = False
    calibration: int = DEFAULT_CALIBRATION
    calibration_method: str = DEFAULT_METHOD
    data: str | None = None
    force: bool = False

    def validate(self) -> None:
        if self.calibration < 1:
            raise FlapinvError(f"--calibration {self.calibration}: needs at least 1 training window")
        if self.calibration_method not in quantize.CALIBRATION_METHODS:
            raise FlapinvError(
                f"--calibration-method {self.calibration_method!r}: choose {', '.join(quantize.CALIBRATION_METHODS)}"
            )


def _check_out_dir(out: Path, run: Path, force: bool) -> None:
    out_r, run_r = out.resolve(), run.resolve()
    if out_r == run_r or out_r in run_r.parents:
        raise FlapinvError(
            f"-o {out}: the output folder must not contain the run directory {run}; choose a folder outside it"
        )
    if out.exists() and not force:
        raise FlapinvError(f"-o {out}: already exists; pass --force to replace it")


RANGE_KEYS = ("stroke_amplitude", "freq_hz", "bw_k", "stroke_offset", "split_cycle")


def contract(src: ExportSource) -> dict[str, Any]:
    """What a consumer of the export needs, as JSON values (the prose ``flapinv.*`` keys say the
    same for people): input ``force_channels``/``force_units`` in model order at ``fs_hz``,
    ``feature_win`` raw samples, ``reverse_input`` (row order), ``target_win`` steps from
    ``target_lag`` = intersect − 1 samples after the window start, ``kinematic_channels`` in
    ``angle_units``, normalization folded into the graph, and the training data's kinematic
    ``training_ranges`` (those its simulator config states)."""
    cfg, data = src.cfg, src.data
    sim = ((data.get("provenance") or {}).get("config")) or {}
    return {
        "format": 1,
        "force_channels": list(data["force_channels"]),
        "force_units": list(data["force_units"]),
        "fs_hz": float(data["fs"]),
        "feature_win": int(cfg.feature_win),
        "reverse_input": bool(cfg.reverse_input),
        "target_win": int(cfg.target_win),
        "target_lag": int(cfg.intersect) - 1,
        "kinematic_channels": list(data.get("kinematic_channels") or ["stroke", "elevation", "pitch"]),
        "angle_units": "rad",
        "normalization": "folded",
        "training_ranges": {k: [float(x) for x in sim[k]] for k in RANGE_KEYS if isinstance(sim.get(k), list)},
    }


def _output_steps(src: ExportSource) -> str:
    """One window's output: ``T, 3] float32 radians (channels); step j = K(t + I - 1 + j)``."""
    kin = src.data.get("kinematic_channels") or ["stroke", "elevation", "pitch"]
    return f"{src.cfg.target_win}, 3] float32 radians ({', '.join(kin)}); step j = K(t + {src.cfg.intersect} - 1 + j)"


def _metadata(src: ExportSource, digest: str) -> dict[str, str]:
    cfg, data = src.cfg, src.data
    units = ", ".join(f"{c} [{u}]" for c, u in zip(data["force_channels"], data["force_units"]))
    order = (
        "row 0 = newest sample F(t+H-1), row H-1 = oldest F(t) (reverse_input=true)"
        if cfg.reverse_input
        else "row 0 = oldest sample F(t), row H-1 = newest F(t+H-1) (reverse_input=false)"
    )
    return {
        onnx_export.CONTRACT_KEY: json.dumps(contract(src), sort_keys=True),
        "flapinv.input": f"{onnx_export.INPUT_NAME} [{onnx_export.BATCH_DIM}, {cfg.feature_win}, "
        f"{len(data['force_channels'])}] float32, raw forces in sensor units (normalization folded in)",
        "flapinv.input_channels": units,
        "flapinv.window_order": order,
        "flapinv.output": f"{onnx_export.OUTPUT_NAME} [{onnx_export.BATCH_DIM}, {_output_steps(src)}",
        "flapinv.output_units": "rad",
        "flapinv.fs_hz": repr(float(data["fs"])),
        "flapinv.dataset": str(data["name"]),
        "flapinv.dataset_fingerprint": str(data["fingerprint"]),
        "flapinv.model_name": cfg.model_name,
        "flapinv.model_args": json.dumps(cfg.model_args, sort_keys=True),
        "flapinv.source_run_sha256": digest,
        "flapinv.version": __version__,
    }


def _c_info(src: ExportSource, meta: dict[str, str]) -> dict[str, Any]:
    return {
        "input": meta["flapinv.input_channels"],
        "window order": meta["flapinv.window_order"],
        "output": f"kinematics [{_output_steps(src)} per window",
        "sampling rate [Hz]": meta["flapinv.fs_hz"],
        "source run sha256": meta["flapinv.source_run_sha256"],
        "reverse_input": src.cfg.reverse_input,
    }


def _progress(step: str, t0: float) -> None:
    """One progress line on stderr per export step (the parity runs take minutes on big models)."""
    print(f"flapinv-export: {step} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)


def _build(tmp: Path, src: ExportSource, ds: Dataset, opts: ExportOptions) -> dict[str, Any]:
    """Write every artifact into ``tmp`` and return the report."""
    t0 = time.perf_counter()
    cfg = src.cfg
    run_digest = run_dir_digest(src.run_dir)
    deployed = deploy(src.model, src.features_normalizer, src.targets_normalizer)
    unsupported = c_unsupported(deployed)
    if unsupported:
        raise FlapinvError(f"C export: {', '.join(unsupported)} is not supported by the C kernel; retrain without it")
    meta = _metadata(src, run_digest["sha256"])
    test = split_windows(cfg, ds, src.data["split"]["test"], cfg.eval_stride)
    _progress(f"PyTorch reference on {len(test.x)} test windows", t0)
    ref = reference_predict(src.model, src.features_normalizer, src.targets_normalizer, test.x)
    _progress("deployment form and ONNX fp32 parity", t0)
    rows: dict[str, Any] = {
        "pytorch_fp32": parity.parity_row(ref, ref, test),
        "pytorch_deploy_form": parity.parity_row(run_deployed(deployed, test.x), ref, test),
    }

    fp32 = onnx_export.export_fp32(deployed, meta)
    onnx_export.save(fp32, tmp / FP32_ONNX)
    rows["onnx_fp32"] = parity.parity_row(
        onnx_export.run_session(onnx_export.make_session(tmp / FP32_ONNX), test.x), ref, test
    )

    calib: WindowSet | None = None
    int_model = None
    golden: np.ndarray | None = None
    extra: dict[str, Any] = {"file_bytes": {FP32_ONNX: (tmp / FP32_ONNX).stat().st_size}}
    if opts.int8:
        _progress("int8: calibration, QDQ quantization and ONNX int8 parity", t0)
        calib = calibration_windows(cfg, ds, src.data["split"]["train"], opts.calibration)
        int8 = quantize.quantize_int8(fp32, calib.x, opts.calibration_method, meta)
        onnx_export.save(int8, tmp / INT8_ONNX)
        extra["file_bytes"][INT8_ONNX] = (tmp / INT8_ONNX).stat().st_size
        rows["onnx_int8"] = parity.parity_row(
            onnx_export.run_session(onnx_export.make_session(tmp / INT8_ONNX), test.x), ref, test
        )
        extra["onnx_int8_ops"] = quantize.float_ops(int8)
        _progress("int8: integer model and its golden outputs", t0)
        int_model = build_int_model(deployed, capture_taps(deployed, calib.x), opts.calibration_method)
        golden = run_int8(int_model, model_windows(deployed, test.x, cfg.reverse_input))
        rows["golden_int8"] = parity.parity_row(golden, ref, test)

    _progress("C: emit, compile (gcc, arm-none-eabi-gcc) and run on the test windows", t0)
    c_dir = tmp / C_DIR
    train_forces = np.concatenate([ds.events[i].forces for i in src.data["split"]["train"]])
    in_range = c_emitter.input_range(train_forces, deployed.n_features, deployed.remove_mean)
    c_emitter.emit_c(c_dir, deployed, _c_info(src, meta), int_model, in_range)
    extra["c"] = _check_c(c_dir, deployed, test, ref, rows, golden, cfg.reverse_input)
    extra["c"]["input_range"] = {"lo": in_range[0].tolist(), "hi": in_range[1].tolist()}
    return report.build_report(
        src=src,
        ds=ds,
        opts=opts,
        run_digest=run_digest,
        rows=rows,
        test=test,
        calib=calib,
        n_params=count_parameters(src.model),
        shapes=describe(deployed),
        macs=budget.macs(deployed),
        ram=budget.ram_bytes(deployed),
        int_model=int_model,
        fp32_c_bytes=c_emitter.array_bytes(c_emitter.f32_arrays(deployed)),
        extra=extra,
        tolerances=TOLERANCES,
        onnx_ops=onnx_export.op_histogram(fp32),
    )


def _check_c(
    c_dir: Path,
    deployed: Any,
    test: WindowSet,
    ref: np.ndarray,
    rows: dict[str, Any],
    golden: np.ndarray | None,
    reverse_input: bool,
) -> dict[str, Any]:
    """Compile the C for the host (and Cortex-M4F), run it on the test windows, fill the parity rows."""
    info: dict[str, Any] = {
        "host_compiler": c_harness.have_compiler("gcc"),
        "arm_compiler": c_harness.have_compiler(c_harness.ARM_CC),
    }
    if info["host_compiler"]:
        with tempfile.TemporaryDirectory(prefix="flapinv-c-") as build:

            def load(name: str, *flags: str) -> c_harness.CKernel:
                lib = c_harness.build_shared(c_dir, Path(build) / name, extra=(*c_harness.FAST_FLAGS, *flags))
                return c_harness.CKernel(
                    lib,
                    (deployed.model_win, deployed.n_features),
                    (deployed.target_win, deployed.config.dec_output_size),
                )

            kernel = load("libflapinv.so")
            x = model_windows(deployed, test.x, reverse_input)
            rows["c_fp32"] = parity.parity_row(kernel.infer("f32", x), ref, test)
            if golden is not None:
                c_s8 = kernel.infer("s8", x)
                rows["c_int8"] = parity.parity_row(c_s8, ref, test)
                rows["c_int8"]["vs_golden"] = parity.bit_identical(c_s8, golden)
                # the fast kernel Cortex-M firmware runs, through its portable emulation of the DSP ops
                c_fast = load("libflapinv_fast.so", "-DFLAPINV_S8_FAST=1").infer("s8", x)
                rows["c_int8_fast"] = parity.parity_row(c_fast, ref, test)
                rows["c_int8_fast"]["vs_golden"] = parity.bit_identical(c_fast, golden)
    if info["arm_compiler"]:
        with tempfile.TemporaryDirectory(prefix="flapinv-arm-") as build:
            info["cortex_m4f_sections"] = c_harness.compile_arm(c_dir, Path(build))
    return info


def export_run(run_dir: Path, out_dir: Path, opts: ExportOptions, ds: Dataset | None = None) -> dict[str, Any]:
    """Export ``run_dir`` into ``out_dir`` atomically; returns the report (also written there)."""
    opts.validate()
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    _check_out_dir(out_dir, run_dir, opts.force)
    src = load_source(run_dir)
    if ds is None:
        ds = open_source_dataset(src, opts.data)
    with atomic_dir(out_dir) as tmp:
        rep = _build(tmp, src, ds, opts)
        report.write_reports(tmp, rep)
    return rep
