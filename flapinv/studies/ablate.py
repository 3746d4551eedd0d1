"""``flapinv ablate``: the paper's ASL ablations as ``model_args`` overrides of the Seq2Seq+ASL config.

Cutoffs are given in Hz at the bench-air rate (5000 Hz) and scaled by ``fs / 5000`` on other
datasets, i.e. the same share of the Nyquist band (the official code hard-coded fs = 5000,
so this is the cutoff it applied to the oil data as well); the table states the Hz used and
the retained bin count. Variants whose resolved config equals an earlier one reuse its run.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flapinv.atomic import write_text_atomic
from flapinv.errors import FlapinvError
from flapinv.models.asl import retained_bins
from flapinv.models.registry import MODEL_REGISTRY, model_config_from_dict
from flapinv.resources import CONFIGS
from flapinv.studies.benchmark import REFERENCE, DatasetCache, Log, load_model_config
from flapinv.studies.catalog import variants
from flapinv.studies.runs import ensure_trained
from flapinv.studies.stats import paired, share_won, wilcoxon_p
from flapinv.studies.tables import fmt, markdown_table, percent, ranked_column
from flapinv.train import run_dir as run_files
from flapinv.train.config import TrainConfig
from flapinv.train.evaluate import evaluate_run

REFERENCE_FS = 5000.0


def apply_variant(cfg: TrainConfig, overrides: dict[str, Any], fs: float) -> TrainConfig:
    """``cfg`` with ``overrides`` merged into its ``model_args`` (cutoffs scaled to ``fs``)."""
    args = copy.deepcopy(cfg.model_args)
    for key, value in overrides.items():
        if key == "asl":
            asl = dict(args.get("asl", {}))
            for akey, avalue in value.items():
                if akey == "freq_threshold_hz5000":
                    asl["freq_threshold"] = float(avalue) * fs / REFERENCE_FS
                else:
                    asl[akey] = avalue
            args["asl"] = asl
        else:
            args[key] = value
    if not args.get("use_asl", True):
        args.pop("asl", None)
        args.pop("concat_asl", None)
    return dataclasses.replace(cfg, model_args=args)


def resolved_model_args(cfg: TrainConfig) -> dict[str, Any]:
    """``model_args`` with every default filled in (so equal models compare equal)."""
    config_cls = MODEL_REGISTRY[cfg.model_name][0]
    return json.loads(json.dumps(dataclasses.asdict(model_config_from_dict(config_cls, cfg.model_args))))


def run_ablations(
    dataset: str,
    preset: str | None,
    out: Path,
    results: Path,
    config_dir: Path = CONFIGS,
    data: str | None = None,
    only: Sequence[str] | None = None,
    log: Log = print,
    command: str | None = None,
) -> dict[str, Any]:
    """Train (or reuse) every ablation variant; write ``<dataset>-<preset>-ablations.md/.json``."""
    base = load_model_config(config_dir, dataset, REFERENCE, preset, data)
    if base.model_name != "seq2seq":
        raise FlapinvError(f"ablate: {dataset}-{REFERENCE} config has model_name {base.model_name!r}, not seq2seq")
    ds = DatasetCache().get(base)
    all_variants = variants()
    names = [v[0] for v in all_variants]
    if only:
        unknown = [n for n in only if n not in names]
        if unknown:
            raise FlapinvError(f"ablate: unknown variant {unknown[0]!r}; choose from {', '.join(names)}")
    rows: list[dict[str, Any]] = []
    seen: dict[str, dict[str, Any]] = {}
    for name, desc, overrides in all_variants:
        if only and name not in only and name != "config":
            continue
        cfg = apply_variant(base, overrides, ds.fs)
        resolved = resolved_model_args(cfg)
        key = json.dumps(dict(cfg.to_dict(), model_args=resolved), sort_keys=True)
        asl = resolved["asl"] if resolved["use_asl"] else None
        cutoff = None if asl is None else asl["freq_threshold"]
        if key in seen:
            row = dict(seen[key], name=name, description=desc, same_as=seen[key]["name"])
        else:
            run = Path(out) / name
            action = ensure_trained(cfg, ds, run)
            res = evaluate_run(run, ds, "test", latency_repeats=20)
            row = {
                "name": name,
                "description": desc,
                "run_dir": str(run),
                "training": action,
                "model_args": cfg.model_args,
                "mae_mean": res["mae_mean"],
                "mae_median": res["mae_median"],
                "n_parameters": res["n_parameters"],
                "cutoff_hz": cutoff,
                "bins": None if asl is None else retained_bins(cfg.feature_win, ds.fs, cutoff),
                "per_event": [{"event": e["event"], "mae": e["mae"]} for e in res["per_event"]],
            }
            seen[key] = row
            log(f"{name}: {action}, test MAE mean {res['mae_mean']:.4f} median {res['mae_median']:.4f} rad")
        rows.append(row)
    ref = {e["event"]: e["mae"] for e in rows[0]["per_event"]}
    for row in rows[1:]:
        a, b = paired(ref, {e["event"]: e["mae"] for e in row["per_event"]})
        row["vs_config"] = {"wilcoxon_p": wilcoxon_p(a, b), "share_won": share_won(a, b)}
    report = {
        "dataset": dataset,
        "preset": preset,
        "fs": ds.fs,
        "feature_win": base.feature_win,
        "command": command,
        "variants": rows,
    }
    tag = f"{dataset}-{preset or 'default'}-ablations"
    run_files.write_json(Path(results) / f"{tag}.json", report)
    write_text_atomic(Path(results) / f"{tag}.md", markdown_report(report))
    return report


def markdown_report(report: dict[str, Any]) -> str:
    """One table: variant, cutoff, bins, parameters, mean/median test MAE, Wilcoxon vs config."""
    rows = report["variants"]
    mean = ranked_column([r["mae_mean"] for r in rows], ".4f")
    median = ranked_column([r["mae_median"] for r in rows], ".4f")
    body = []
    for i, r in enumerate(rows):
        vs = r.get("vs_config") or {}
        label = f"{r['name']} ({r['description']})" + (f" = {r['same_as']}" if r.get("same_as") else "")
        body.append(
            [
                label,
                fmt(r["cutoff_hz"], ".3g"),
                fmt(r["bins"], "d"),
                f"{r['n_parameters']:,}",
                mean[i],
                median[i],
                fmt(vs.get("wilcoxon_p"), ".2g"),
                percent(vs.get("share_won")),
            ]
        )
    header = [
        "variant",
        "cutoff [Hz]",
        "bins",
        "parameters",
        "mean MAE [rad]",
        "median MAE [rad]",
        "Wilcoxon p (config vs)",
        "config wins",
    ]
    lines = [f"# ASL ablations: {report['dataset']}, preset {report['preset'] or 'default'}", ""]
    if report.get("command"):
        lines += ["```", report["command"], "```", ""]
    lines += [
        markdown_table(header, body),
        "",
        f"- Each variant overrides `model_args` of `{report['dataset']}-{REFERENCE}` (first row); "
        "rows marked `= name` have the same resolved config and reuse that run.",
        f"- Cutoffs are the paper's Hz at fs 5000, scaled by fs/5000 = {report['fs'] / REFERENCE_FS:g} "
        f"here (same share of the Nyquist band); bins = retained rFFT bins of the "
        f"{report['feature_win']}-sample window.",
        "- Per-event test MAE in radians; **best** bold, <u>second</u> underlined.",
    ]
    return "\n".join(lines) + "\n"
