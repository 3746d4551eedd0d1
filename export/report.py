"""``report.json``, ``report.md`` and ``SHA256SUMS`` of an export folder.

The report holds no timings or timestamps, and floats are rounded to 9 significant
digits, so exporting the same run twice gives byte-identical reports.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from flapinv import __version__
from flapinv.data.dataset import Dataset
from flapinv.digest import sha256_file
from flapinv.export.int8_model import IntModel
from flapinv.export.source import ExportSource
from flapinv.export.windows import WindowSet

REPORT_JSON = "report.json"
REPORT_MD = "report.md"
SUMS = "SHA256SUMS"
ROW_LABELS = {
    "pytorch_fp32": "PyTorch fp32 (training model)",
    "pytorch_deploy_form": "PyTorch deployment form",
    "onnx_fp32": "ONNX fp32 (onnxruntime)",
    "onnx_int8": "ONNX int8 QDQ (onnxruntime)",
    "c_fp32": "C fp32",
    "golden_int8": "numpy golden int8",
    "c_int8": "C int8 (reference kernel)",
    "c_int8_fast": "C int8 (fast kernel, host emulation of the DSP ops)",
}
C_INT8_FLOAT = [
    "input quantization (float32 multiply-add, round, clamp: 1 per input sample)",
    "output dequantization (float32 multiply-add: 1 per output value)",
]


def _clean(obj: Any) -> Any:
    if isinstance(obj, float):
        return float(f"{obj:.9g}")
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item"):
        return _clean(obj.item())
    return obj


def _checks(rows: dict[str, Any], tol: dict[str, float]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    out["deploy_form_within_1e-5_rad"] = rows["pytorch_deploy_form"]["max_abs_err"] <= tol["deploy_max_abs_err"]
    out["onnx_fp32_within_1e-5_rad"] = rows["onnx_fp32"]["max_abs_err"] <= tol["onnx_fp32_max_abs_err"]
    if "c_fp32" in rows:
        out["c_fp32_within_1e-4_rad"] = rows["c_fp32"]["max_abs_err"] <= tol["c_fp32_max_abs_err"]
    base = rows["pytorch_fp32"]["test_median_mae"]
    for key in ("onnx_int8", "c_int8"):
        if key in rows:
            rel = (rows[key]["test_median_mae"] - base) / base if base > 0 else 0.0
            rows[key]["median_mae_rel_to_fp32"] = rel
            out[f"{key}_median_mae_within_5pct"] = rel <= tol["int8_median_mae_rel"]
    if "c_int8" in rows:
        out["c_int8_bit_identical_to_golden"] = rows["c_int8"]["vs_golden"]["all_identical"]
    if "c_int8_fast" in rows:
        out["c_int8_fast_bit_identical_to_golden"] = rows["c_int8_fast"]["vs_golden"]["all_identical"]
    return out


def build_report(
    *,
    src: ExportSource,
    ds: Dataset,
    opts: Any,
    run_digest: dict[str, Any],
    rows: dict[str, Any],
    test: WindowSet,
    calib: WindowSet | None,
    n_params: int,
    shapes: dict[str, Any],
    macs: dict[str, Any],
    ram: dict[str, int],
    int_model: IntModel | None,
    fp32_c_bytes: int,
    extra: dict[str, Any],
    tolerances: dict[str, float],
    onnx_ops: dict[str, int],
) -> dict[str, Any]:
    """The report as a JSON-ready dict (manifest added by :func:`write_reports`)."""
    cfg = src.cfg
    weights: dict[str, Any] = {
        "fp32_c_arrays": fp32_c_bytes,
        "fp32_parameters": 4 * n_params,
        "onnx_files": extra.get("file_bytes", {}),
    }
    if int_model is not None:
        weights["int8"] = int_model.byte_counts()
    rep: dict[str, Any] = {
        "format_version": 1,
        "tool": f"flapinv-export {__version__}",
        "source_run": {"path": str(src.run_dir.resolve()), **run_digest},
        "model": {"name": cfg.model_name, "parameters": n_params, "shapes": shapes, "model_args": cfg.model_args},
        "contract": {
            "input": "forces [batch, H, F] float32 raw sensor units, window in model order",
            "reverse_input": cfg.reverse_input,
            "intersect": cfg.intersect,
            "force_channels": src.data["force_channels"],
            "force_units": src.data["force_units"],
            "output": "kinematics [batch, T, 3] float32 radians",
        },
        "dataset": {
            "name": ds.name,
            "fingerprint": src.data["fingerprint"],
            "test_events": len(set(test.events.tolist())),
            "test_windows": len(test.x),
            "test_stride": cfg.eval_stride,
            "test_windows_sha256": test.digest(),
        },
        "options": {
            "int8": opts.int8,
            "calibration": opts.calibration if opts.int8 else None,
            "calibration_method": opts.calibration_method if opts.int8 else None,
        },
        "parity": rows,
        "tolerances": tolerances,
        "macs": macs,
        "weights_bytes": weights,
        "ram_bytes": ram,
        "onnx_fp32_ops": onnx_ops,
        "c": extra.get("c", {}),
    }
    if calib is not None:
        rep["calibration"] = {
            "split": "train",
            "windows": len(calib.x),
            "requested": opts.calibration,
            "method": opts.calibration_method,
            "sampling": "evenly spaced over all stride-1 training windows",
            "events": len(set(calib.events.tolist())),
            "sha256": calib.digest(),
        }
        rep["ops_left_in_float"] = {
            "onnx_int8": extra["onnx_int8_ops"]["float"],
            "onnx_int8_nodes": extra["onnx_int8_ops"]["float_nodes"],
            "onnx_int8_quantized": extra["onnx_int8_ops"]["quantized"],
            "c_int8": C_INT8_FLOAT,
        }
    rep["checks"] = _checks(rows, tolerances)
    return _clean(rep)


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) < 1e-3 and v != 0 else f"{v:.6f}"


def markdown(rep: dict[str, Any]) -> str:
    """The report for people."""
    m, p = rep["model"], rep["parity"]
    lines = [
        f"# Export report: {m['name']} ({m['parameters']:,} parameters)",
        "",
        f"- source run: `{rep['source_run']['path']}` (sha256 `{rep['source_run']['sha256']}`)",
        f"- dataset: {rep['dataset']['name']} (fingerprint `{rep['dataset']['fingerprint'][:16]}…`), "
        f"{rep['dataset']['test_windows']} test windows from {rep['dataset']['test_events']} events "
        f"(stride {rep['dataset']['test_stride']})",
        f"- contract: {rep['contract']['input']}; reverse_input = {rep['contract']['reverse_input']} "
        f"(row 0 is the {'newest' if rep['contract']['reverse_input'] else 'oldest'} sample); "
        f"{rep['contract']['output']}",
        "",
        "## Parity against PyTorch (test windows, radians)",
        "",
        "| variant | max abs err | mean abs err | test median MAE | vs fp32 MAE |",
        "|---|---|---|---|---|",
    ]
    for key, label in ROW_LABELS.items():
        if key in p:
            r = p[key]
            rel = f"{100 * r['median_mae_rel_to_fp32']:+.2f} %" if "median_mae_rel_to_fp32" in r else "–"
            lines.append(
                f"| {label} | {_fmt(r['max_abs_err'])} | {_fmt(r['mean_abs_err'])} | "
                f"{r['test_median_mae']:.6f} | {rel} |"
            )
    for key, what in (("c_int8", "C int8"), ("c_int8_fast", "C int8, fast kernel,")):
        if key in p:
            g = p[key]["vs_golden"]
            lines += [
                "",
                f"{what} vs numpy golden model: {g['identical_windows']}/{g['windows']} windows bit-identical.",
            ]
    lines += ["", "## Checks", ""] + [f"- {k}: {'PASS' if v else 'FAIL'}" for k, v in rep["checks"].items()]
    mac = rep["macs"]
    lines += ["", "## Cost per inference", "", "| stage | MACs |", "|---|---|"]
    lines += [f"| {k} | {v:,} |" for k, v in mac["stages"].items()]
    lines += [
        f"| **total** | **{mac['total']:,}** |",
        "",
        f"C kernels: the reference kernels {mac['c_total']:,} MACs (attention keys projected again in each "
        f"decoder step); the fast int8 kernel {mac['total']:,} (keys once per window).",
        "",
        "| memory | bytes |",
        "|---|---|",
    ]
    wb = rep["weights_bytes"]
    lines.append(f"| fp32 weights (C arrays) | {wb['fp32_c_arrays']:,} |")
    for k, v in wb["onnx_files"].items():
        lines.append(f"| ONNX file {k} | {v:,} |")
    if "int8" in wb:
        for k, v in wb["int8"].items():
            lines.append(f"| int8 path: {k.replace('_', ' ')} | {v:,} |")
    for k, v in rep["ram_bytes"].items():
        lines.append(f"| static RAM {k.replace('_', ' ')} | {v:,} |")
    arm = rep["c"].get("cortex_m4f_sections")
    if arm:
        lines += [
            "",
            "Cortex-M4F objects (arm-none-eabi-gcc -O2, sum over objects): "
            + ", ".join(f".{k} {v:,} B" for k, v in arm.items()),
        ]
    if "calibration" in rep:
        c = rep["calibration"]
        lines += [
            "",
            "## Calibration",
            "",
            f"{c['windows']} training windows ({c['sampling']}; {c['events']} events), method "
            f"{c['method']}, sha256 `{c['sha256'][:16]}…`.",
            "",
            "## Ops left in float",
            "",
            "ONNX int8 (onnxruntime QDQ): "
            + ", ".join(f"{k} ×{v}" for k, v in rep["ops_left_in_float"]["onnx_int8"].items()),
            "",
            "C int8: " + "; ".join(rep["ops_left_in_float"]["c_int8"]) + ".",
        ]
    if "manifest" in rep:
        lines += ["", "## Manifest (sha256)", "", "| file | sha256 |", "|---|---|"]
        lines += [f"| `{k}` | `{v}` |" for k, v in rep["manifest"].items()]
    return "\n".join(lines) + "\n"


def manifest(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` (relative POSIX paths, sorted)."""
    return {p.relative_to(folder).as_posix(): sha256_file(p) for p in sorted(folder.rglob("*")) if p.is_file()}


def write_reports(folder: Path, rep: dict[str, Any]) -> None:
    """Add the manifest of the artifacts, write report.json/report.md, then SHA256SUMS of everything."""
    rep["manifest"] = manifest(folder)
    (folder / REPORT_JSON).write_text(json.dumps(rep, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    (folder / REPORT_MD).write_text(markdown(rep), encoding="utf-8")
    sums = manifest(folder)
    (folder / SUMS).write_text("".join(f"{d}  {n}\n" for n, d in sums.items()), encoding="utf-8")
