"""Firmware report: parity (target vs host build vs golden model), instructions, cycles and ms at
the target clock, flash/RAM/stack, deadline misses, and the verdict against ``budgets.toml``."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flapinv import schema
from flapinv.errors import FlapinvError
from flapinv.firmware_sim.build import FirmwareImage, build_firmware
from flapinv.firmware_sim.run import FirmwareRun, run_firmware

FP32_TOLERANCE_RAD = 1e-4


@dataclass
class BudgetItem:
    """One budget line: what is needed against what the target allows."""

    name: str
    need: float
    limit: float
    unit: str

    @property
    def ok(self) -> bool:
        return self.need <= self.limit

    def message(self, target: str) -> str:
        excess = self.need - self.limit
        return (
            f"{target} budget '{self.name}': needs {self.need:,.0f} {self.unit}, budget {self.limit:,.0f} "
            f"{self.unit}, excess {excess:,.0f} {self.unit} ({100 * excess / self.limit:.0f} % over)"
        )


class BudgetError(FlapinvError):
    """A firmware image does not fit its target's flash, RAM, stack or latency budget."""


def memory_items(img: FirmwareImage) -> list[BudgetItem]:
    """Flash and RAM of the image against the reference board, worst-case stack against the reserve."""
    if img.target == "host":
        return []
    b = img.budget
    items = [
        BudgetItem("flash", img.sizes["flash"], b["flash_bytes"], "bytes"),
        BudgetItem("ram", img.sizes["ram"], b["ram_bytes"], "bytes"),
    ]
    if img.stack:
        items.append(BudgetItem("stack", img.stack["worst_case_bytes"], img.sizes["stack_reserved"], "bytes"))
    return items


def latency_item(img: FirmwareImage, instructions: float) -> BudgetItem:
    """Cycles of one inference (instructions x CPI) against the model's share of the control period."""
    b = img.budget
    period = b["clock_hz"] / img.control_hz
    return BudgetItem(
        f"inference cycles <= {100 * b['control']['model_share']:.0f} % of the {img.control_hz:g} Hz control period",
        instructions * b["cpi"],
        period * b["control"]["model_share"],
        "cycles",
    )


def check_budget(target: str, items: list[BudgetItem]) -> None:
    """Raise one line naming every exceeded budget, the need and the excess."""
    bad = [it.message(target) for it in items if not it.ok]
    if bad:
        raise BudgetError("; ".join(bad))


# The fields of an export's report.json that firmware runs read (flapinv.schema spec language).
REPORT_SPEC = {
    "source_run": {"path": str},
    "dataset": {"test_windows_sha256?": str},
    "options?": {"calibration?": int, "calibration_method?": str},
}


def recorded_windows(export_dir: Path, events: str | int) -> tuple[np.ndarray, Any, Any, dict[str, Any]]:
    """Recorded test windows of the export's source run (all with ``test``, the first N with a number).

    Returns (windows, source run, dataset, export report); the full set is checked against the
    digest the export recorded so parity is on the same windows.
    """
    from flapinv.export.source import load_source, open_source_dataset
    from flapinv.export.windows import split_windows

    rep_path = Path(export_dir) / "report.json"
    rep = schema.read_json(
        rep_path, "export report", "give an OUT_DIR of flapinv-export (or re-export the run)", REPORT_SPEC
    )
    run_dir = Path(rep["source_run"]["path"])
    src = load_source(run_dir)
    ds = open_source_dataset(src, None)
    ws = split_windows(src.cfg, ds, src.data["split"]["test"], src.cfg.eval_stride)
    if events == "test":
        if ws.digest() != rep["dataset"].get("test_windows_sha256"):
            raise FlapinvError(f"{rep_path}: the test windows differ from the export's (sha256); re-export the run")
        return ws.x, src, ds, rep
    n = int(events)
    if n < 1:
        raise FlapinvError(f"--events {events}: give 'test' or a positive number of windows")
    return ws.x[:n], src, ds, rep


def reference_outputs(src: Any, ds: Any, rep: dict[str, Any], windows: np.ndarray, path_kind: str) -> np.ndarray:
    """Golden outputs: the numpy integer model rebuilt as the export built it (int8), or the
    PyTorch deploy form (fp32)."""
    from flapinv.export.deploy_model import capture_taps, deploy, run_deployed
    from flapinv.export.golden import run_int8
    from flapinv.export.int8_model import build_int_model
    from flapinv.export.windows import calibration_windows

    deployed = deploy(src.model, src.features_normalizer, src.targets_normalizer)
    if path_kind == "fp32":
        return run_deployed(deployed, windows)
    opts = rep.get("options", {})
    calib = calibration_windows(src.cfg, ds, src.data["split"]["train"], int(opts.get("calibration", 256)))
    int_model = build_int_model(deployed, capture_taps(deployed, calib.x), opts.get("calibration_method", "minmax"))
    from flapinv.export.frontend import model_windows

    return run_int8(int_model, model_windows(deployed, windows, src.cfg.reverse_input))


def _parity(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    same = np.all(a.reshape(len(a), -1).view(np.uint32) == b.reshape(len(b), -1).view(np.uint32), axis=1)
    return {
        "bit_identical": bool(same.all()),
        "identical_windows": int(same.sum()),
        "windows": len(a),
        "max_abs_err_rad": float(np.max(np.abs(a.astype(np.float64) - b))) if len(a) else 0.0,
    }


def timing(img: FirmwareImage, run: FirmwareRun, raw_rows: int = 0) -> dict[str, Any]:
    """Instructions, cycles and ms per inference (worst window) at the target clock, with the CPI used;
    with ``raw_rows`` (raw samples per recorded window) also the streaming front end's cost per sample."""
    b = img.budget
    if run.instructions is None:
        ns = run.ticks.astype(np.float64)
        return {"host_latency_us_median": float(np.median(ns) / 1e3), "host_latency_us_max": float(ns.max() / 1e3)}
    insn = run.instructions
    worst = int(insn.max())
    cycles = worst * b["cpi"]
    out = {
        "instructions_per_inference_max": worst,
        "instructions_per_inference_min": int(insn.min()),
        "instructions_per_inference_mean": float(insn.mean()),
        "cpi": b["cpi"],
        "cpi_source": b["cpi_source"],
        "cycles_per_inference_est": cycles,
        "clock_hz": b["clock_hz"],
        "ms_per_inference_est": 1e3 * cycles / b["clock_hz"],
        "icount": "QEMU -icount: exact guest instruction count, includes the SysTick wrap interrupts",
    }
    if run.frontend_instructions is not None and len(run.frontend_instructions) and raw_rows:
        # streaming front end: every raw sample of a window pushed once (ring copy, FIR when decimating)
        out["frontend_instructions_per_window_max"] = int(run.frontend_instructions.max())
        out["frontend_instructions_per_raw_sample"] = float(run.frontend_instructions.mean() / raw_rows)
    return out


def firmware_report(
    export_dir: Path,
    target: str,
    path_kind: str = "int8",
    events: str | int = "test",
    control_hz: float | None = None,
    timeout_s: float = 300.0,
    work_dir: Path | None = None,
    golden: bool = True,
    s8_kernel: str = "auto",
) -> dict[str, Any]:
    """Build and run the firmware for ``target`` (and the host build as parity oracle) on test windows.

    ``s8_kernel`` (int8 path): ``auto`` (fast on Cortex-M4F/M7), ``fast`` or ``ref``; the host
    build compiles the same kernel as the target (the fast one through its portable emulation)."""
    with tempfile.TemporaryDirectory(prefix="flapinv-fwbuild-") as tmp:
        root = Path(work_dir) if work_dir else Path(tmp)
        img = build_firmware(export_dir, target, root / target, path_kind, control_hz, s8_kernel)
        check_budget(target, memory_items(img))
        windows, src, ds, rep = recorded_windows(export_dir, events)
        run = run_firmware(img, windows, timeout_s)
        host = (
            run
            if target == "host"
            else run_firmware(
                build_firmware(export_dir, "host", root / "host", path_kind, control_hz, img.s8_kernel),
                windows,
                timeout_s,
            )
        )
    out: dict[str, Any] = {
        "export": str(export_dir),
        "target": target,
        "path": path_kind,
        "device": img.budget["description"],
        "windows": len(windows),
        "control_hz": img.control_hz,
    }
    if path_kind == "int8":
        out["s8_kernel"] = img.s8_kernel
    out["parity_vs_host"] = _parity(run.outputs, host.outputs)
    if golden:
        ref = reference_outputs(src, ds, rep, windows, path_kind)
        row = _parity(run.outputs, ref.astype(np.float32))
        row["expected"] = "bit-identical" if path_kind == "int8" else f"max|err| <= {FP32_TOLERANCE_RAD:g} rad"
        row["ok"] = row["bit_identical"] if path_kind == "int8" else row["max_abs_err_rad"] <= FP32_TOLERANCE_RAD
        out["parity_vs_golden"] = row
    out["timing"] = timing(img, run, raw_rows=windows.shape[1])
    if path_kind == "int8" and "instructions_per_inference_max" in out["timing"]:
        out["timing"].update(_per_mac(img, out["timing"]["instructions_per_inference_max"]))
    out["deadline"] = {
        "misses": run.summary["misses"],
        "skipped_ticks": run.summary["skipped_ticks"],
        "period_cycles": run.summary["period_cycles"],
        "worst_cycles": run.summary["worst_cycles"],
    }
    out["bad_input"] = {"nonfinite": run.summary["bad_nonfinite"], "out_of_range": run.summary["bad_range"]}
    if target != "host":
        out["memory"] = dict(
            img.sizes, **{"flash_budget": img.budget["flash_bytes"], "ram_budget": img.budget["ram_bytes"]}
        )
        out["stack"] = dict(img.stack, measured_high_water_bytes=run.summary["stack_high_water"])
        items = memory_items(img) + [latency_item(img, out["timing"]["instructions_per_inference_max"])]
        for it in items:
            if it.name == "stack":
                it.need = max(it.need, run.summary["stack_high_water"])
        out["budget"] = [
            {"name": it.name, "need": it.need, "limit": it.limit, "unit": it.unit, "ok": it.ok} for it in items
        ]
        out["fits_budget"] = all(it.ok for it in items)
        aim = img.budget["control"].get("inference_ms_aim")
        if aim is not None:
            out["inference_ms_aim"] = aim
    return out


def _per_mac(img: FirmwareImage, instructions: int) -> dict[str, Any]:
    """MACs of the compiled int8 kernel (cost model, from the export's flapinv_model.h), instructions
    per MAC and the cost model's prediction; empty if the header cannot be read."""
    from flapinv.export import cost_model

    try:
        dims = cost_model.ModelDims.from_header(Path(img.export_dir) / "c" / "flapinv_model.h")
    except (OSError, ValueError, KeyError):
        return {}
    path = "fast" if img.s8_kernel == "fast" else "ref"
    macs = cost_model.macs(dims)[f"total_{path}"]
    out: dict[str, Any] = {"macs_per_inference": macs, "instructions_per_mac": instructions / macs if macs else 0.0}
    if img.target in cost_model.TARGETS:
        out["instructions_predicted"] = cost_model.predict_instructions(dims, path, img.target)
    return out


def format_report(rep: dict[str, Any]) -> str:
    """Human-readable summary of :func:`firmware_report`."""
    kernel = f", {rep['s8_kernel']} kernel" if "s8_kernel" in rep else ""
    lines = [
        f"firmware {rep['path']}{kernel} on {rep['target']} ({rep['device']}), {rep['windows']} windows, "
        f"control {rep['control_hz']:g} Hz"
    ]
    p = rep["parity_vs_host"]
    same = (
        "bit-identical"
        if p["bit_identical"]
        else ("DIFFERS" if rep["path"] == "int8" else "not bit-identical (fp32: libm/FPU rounding may differ)")
    )
    lines.append(
        f"  parity vs host build: {same} "
        f"({p['identical_windows']}/{p['windows']} windows, max|err| {p['max_abs_err_rad']:.3g} rad)"
    )
    if "parity_vs_golden" in rep:
        g = rep["parity_vs_golden"]
        lines.append(
            f"  parity vs golden model: {'ok' if g['ok'] else 'FAILED'} ({g['expected']}; "
            f"{g['identical_windows']}/{g['windows']} identical, max|err| {g['max_abs_err_rad']:.3g} rad)"
        )
    t = rep["timing"]
    if "instructions_per_inference_max" in t:
        lines.append(
            f"  instructions/inference: {t['instructions_per_inference_max']:,} (max; min "
            f"{t['instructions_per_inference_min']:,}), exact (QEMU -icount)"
        )
        if "instructions_per_mac" in t:
            pred = f"; cost model predicts {t['instructions_predicted']:,}" if "instructions_predicted" in t else ""
            lines.append(
                f"  {t['instructions_per_mac']:.2f} instructions per MAC ({t['macs_per_inference']:,} MACs{pred})"
            )
        lines.append(
            f"  estimated {t['cycles_per_inference_est']:,.0f} cycles = {t['ms_per_inference_est']:.3f} ms at "
            f"{t['clock_hz'] / 1e6:g} MHz with CPI {t['cpi']} (assumption; source in budgets.toml)"
        )
        if "frontend_instructions_per_raw_sample" in t:
            lines.append(
                f"  streaming front end: {t['frontend_instructions_per_raw_sample']:.1f} instructions per raw "
                "sample (ring, and the FIR when decimating), outside the inference"
            )
    else:
        lines.append(
            f"  host latency: median {t['host_latency_us_median']:.1f} us, max {t['host_latency_us_max']:.1f} us"
        )
    d = rep["deadline"]
    lines.append(
        f"  deadline misses: {d['misses']} ({d['skipped_ticks']} ticks skipped), "
        f"period {d['period_cycles']:,} cycles, worst tick {d['worst_cycles']:,} cycles"
    )
    bad = rep.get("bad_input", {})
    if any(bad.values()):
        lines.append(
            f"  bad input windows (refused, last output held): {bad['nonfinite']} not finite, "
            f"{bad['out_of_range']} outside the calibrated range"
        )
    if "memory" in rep:
        m, s = rep["memory"], rep["stack"]
        lines.append(
            f"  flash {m['flash']:,} B of {m['flash_budget']:,} (code {m['text']:,}, "
            f"constants {m['rodata']:,}); RAM {m['ram']:,} B of {m['ram_budget']:,} "
            f"(.bss {m['bss']:,}, .data {m['data']:,}, stack {m['stack_reserved']:,})"
        )
        lines.append(
            f"  stack: worst case {s['worst_case_bytes']:,} B static (-fstack-usage call graph incl. "
            f"interrupt; {len(s['unaccounted'])} library functions without frame data), "
            f"measured high water {s['measured_high_water_bytes']:,} B (painted stack)"
        )
        verdict = "FITS" if rep["fits_budget"] else "DOES NOT FIT"
        lines.append(f"  budget: {verdict}")
        for it in rep["budget"]:
            lines.append(
                f"    {'ok ' if it['ok'] else 'OVER'} {it['name']}: {it['need']:,.0f} / {it['limit']:,.0f} {it['unit']}"
            )
        if "inference_ms_aim" in rep and "ms_per_inference_est" in t:
            ok = t["ms_per_inference_est"] <= rep["inference_ms_aim"]
            lines.append(
                f"    {'ok ' if ok else 'over'} aim {rep['inference_ms_aim']:g} ms per inference "
                f"(estimate {t['ms_per_inference_est']:.3f} ms)"
            )
    return "\n".join(lines)
