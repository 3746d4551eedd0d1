"""Budget-aware sweeps: cost a trial before training it, and the accuracy–latency Pareto front.

``flapinv sweep CONFIG --target cortex-m4 --latency-ms L`` asks the analytic cost model
(:mod:`flapinv.export.cost_model`, checked against QEMU's exact instruction counts) for the
predicted int8 inference time of every sampled config on ``target`` and rejects it before
training when it exceeds ``L``. Trained trials are scored on the test split (optionally at
the instants they share with a reference run, ``--common-with``); the non-dominated trials
(test median MAE vs predicted ms) form the front, which is exported to int8 C and run as
firmware on QEMU for their exact instruction counts, then written as Markdown, JSON and a
figure, each point with the commands that reproduce it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flapinv.atomic import write_text_atomic
from flapinv.errors import FlapinvError
from flapinv.studies.figures import pareto_figure
from flapinv.train.config import TrainConfig

FAST_PATH = "fast"


def predicted_ms(cfg: TrainConfig, n_features: int, fs: float, target: str) -> dict[str, float]:
    """Cost-model estimate of one int8 inference of ``cfg`` on ``target`` (fast kernel)."""
    from flapinv.export.cost_model import ModelDims, estimate

    if target not in ("cortex-m4", "cortex-m7"):
        raise FlapinvError(f"--target {target}: the cost model knows cortex-m4 and cortex-m7")
    try:
        dims = ModelDims.from_config(cfg.to_dict(), n_features, fs)
    except FlapinvError:
        raise
    except Exception as exc:  # a model the deployment form cannot express: it cannot fly either
        raise FlapinvError(f"cost model: cannot cost this config ({type(exc).__name__}: {exc})") from None
    est = estimate(dims)
    row = est["targets"][target][FAST_PATH]
    return {
        "ms": float(row["ms"]),
        "instructions": float(row["instructions"]),
        "macs": float(est["macs"][f"total_{FAST_PATH}"]),
    }


def dominated(a: dict[str, float], b: dict[str, float]) -> bool:
    """True if point ``b`` is at least as good as ``a`` in both axes and better in one."""
    return (b["ms"] <= a["ms"] and b["mae"] <= a["mae"]) and (b["ms"] < a["ms"] or b["mae"] < a["mae"])


def pareto(points: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The non-dominated points (lower ``ms`` and lower ``mae`` are better), by latency."""
    front = [p for p in points if not any(dominated(p, q) for q in points if q is not p)]
    return sorted(front, key=lambda p: (p["ms"], p["mae"]))


def measure_point(run_dir: Path, export_dir: Path, target: str) -> dict[str, Any]:
    """Export a trial to int8 C and run it as firmware: exact instructions and the int8 test MAE."""
    from flapinv.export.pipeline import ExportOptions, export_run
    from flapinv.firmware_sim.report import firmware_report

    if not (export_dir / "report.json").exists():
        export_run(run_dir, export_dir, ExportOptions(int8=True, force=True))
    rep = json.loads((export_dir / "report.json").read_text())
    fw = firmware_report(export_dir, target, "int8", events=4, golden=False)
    return {
        "measured_instructions": fw["timing"]["instructions_per_inference_max"],
        "measured_ms": fw["timing"]["ms_per_inference_est"],
        "int8_test_mae_median": rep["parity"]["golden_int8"]["test_median_mae"],
        "fp32_export_test_mae_median": rep["parity"]["pytorch_fp32"]["test_median_mae"],
    }


def front_report(
    points: list[dict[str, Any]],
    front: list[dict[str, Any]],
    target: str,
    latency_ms: float,
    rejected: int,
    command: str,
    out_stem: Path,
) -> dict[str, Any]:
    """Write ``<stem>.json``, ``<stem>.md`` and ``<stem>.png``; returns the JSON object."""
    report = {
        "target": target,
        "latency_ms": latency_ms,
        "command": command,
        "rejected_before_training": rejected,
        "trials": points,
        "front": [p["trial"] for p in front],
    }
    write_text_atomic(out_stem.with_suffix(".json"), json.dumps(report, indent=2, sort_keys=True) + "\n")
    varying = (
        sorted(k for k in points[0]["params"] if len({json.dumps(p["params"][k]) for p in points}) > 1)
        if points
        else []
    )
    fixed = {k: v for k, v in (points[0]["params"].items() if points else ()) if k not in varying}
    lines = [
        f"# Accuracy vs {target} latency (limit {latency_ms:g} ms per int8 inference)",
        "",
        f"Command: `{command}`",
        "",
        f"{len(points)} trained trials, {rejected} configs rejected before training by the cost model. "
        "fp32 MAE: test median over events [rad] at the instants in the JSON's `instants` (shared with "
        "the --common-with runs); int8 MAE: the exported int8 C path's test median at the trial's own "
        "instants (export report). ms: the cost model's prediction for the fast int8 kernel, and for "
        "front points the exact QEMU instruction count × the documented CPI (firmware_sim/budgets.toml).",
        "",
        f"Fixed parameters: `{json.dumps(fixed, sort_keys=True)}`.",
        "",
        "| trial | front | " + " | ".join(varying) + " | MACs | predicted ms | QEMU ms | fp32 median MAE "
        "| int8 median MAE (own instants) |",
        "|---|---|" + "---|" * len(varying) + "---|---|---|---|---|",
    ]
    on_front = {p["trial"] for p in front}
    for p in sorted(points, key=lambda q: q["ms"]):
        meas = p.get("measured", {})
        lines.append(
            f"| {p['trial']} | {'●' if p['trial'] in on_front else ''} | "
            + " | ".join(str(p["params"][k]) for k in varying)
            + f" | {p['macs']:,.0f} | {p['ms']:.2f} | {_fmt(meas.get('measured_ms'), '.2f')} | {p['mae']:.4f} "
            f"| {_fmt(meas.get('int8_test_mae_median'), '.4f')} |"
        )
    lines += ["", "Reproduce a point:", ""]
    for p in front:
        lines.append(f"- trial {p['trial']}: `{p['train_command']}`")
    write_text_atomic(out_stem.with_suffix(".md"), "\n".join(lines) + "\n")
    pareto_figure(points, front, target, latency_ms, out_stem.with_suffix(".png"))
    return report


def _fmt(v: Any, spec: str) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)
