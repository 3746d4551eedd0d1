"""``flapinv benchmark``: every model on the same split and test events → table, JSON, figures.

Each model is trained from ``<configs>/<dataset>-<model>.toml`` (with ``--preset``) into
``<out>/<model>``; a run whose trainer state says finished is reused, a partial one resumes.
All models are evaluated in this process (so batch-1 latencies are comparable) and compared
with the reference model (Seq2Seq+ASL) event by event: Wilcoxon signed-rank p-value and the
share of test events where the reference has the lower MAE. With ``closed_loop`` each model is
also scored by the force round trip (simulated bench-air data) and flown as the learned policy
(:mod:`flapinv.studies.closed_loop`).
"""

from __future__ import annotations

import dataclasses
import math
import time
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from flapinv.atomic import write_text_atomic
from flapinv.data.dataset import Dataset
from flapinv.data.sources import open_dataset
from flapinv.errors import FlapinvError
from flapinv.resources import CONFIGS
from flapinv.studies import closed_loop as cl
from flapinv.studies import figures
from flapinv.studies.runs import ensure_trained
from flapinv.studies.stats import paired, share_won, wilcoxon_p
from flapinv.studies.tables import benchmark_table, fmt, markdown_table
from flapinv.train import round_trip as rt
from flapinv.train import run_dir as run_files
from flapinv.train.config import TrainConfig, load_config
from flapinv.train.control import control_config
from flapinv.train.evaluate import evaluate_run

REFERENCE = "seq2seq-asl"
SCALING_MODELS = ("seq2seq-asl", "transformer")
SHARED_KEYS = ("data_seed", "train_percent", "val_percent", "split_scheme", "target_win")

Log = Callable[[str], None]


def config_path(config_dir: Path, dataset: str, model: str) -> Path:
    """``<config_dir>/<dataset>-<model>.toml``."""
    return Path(config_dir) / f"{dataset}-{model}.toml"


def load_model_config(
    config_dir: Path, dataset: str, model: str, preset: str | None, data: str | None = None
) -> TrainConfig:
    """The config of ``model`` on ``dataset``; unknown models are one-line errors."""
    path = config_path(config_dir, dataset, model)
    if not path.exists():
        known = sorted(p.stem[len(dataset) + 1 :] for p in Path(config_dir).glob(f"{dataset}-*.toml"))
        raise FlapinvError(
            f"model {model!r}: no config {path}; models with a config for {dataset}: {', '.join(known) or 'none'}"
        )
    cfg = load_config(path, preset=resolve_preset(path, preset))
    if data is not None:
        cfg.dataset = data
    return cfg


def resolve_preset(path: Path, preset: str | None) -> str | None:
    """``paper`` means the config as written unless it has its own ``[presets.paper]``."""
    if preset != "paper":
        return preset
    try:
        presets = tomllib.loads(Path(path).read_text(encoding="utf-8")).get("presets", {})
    except (OSError, tomllib.TOMLDecodeError):
        return preset
    return preset if "paper" in presets else None


def scaled_config(cfg: TrainConfig, factor: float) -> TrainConfig:
    """``cfg`` with the model's widths multiplied by ``factor`` (scaling figure).

    Seq2Seq: embedding and hidden sizes; Transformer family: ``d_model``/``d_ff`` (kept a
    multiple of ``n_heads``).
    """
    args = dict(cfg.model_args)
    if cfg.model_name == "seq2seq":
        for key in ("enc_embedding_size", "enc_hidden_size", "dec_embedding_size", "dec_hidden_size"):
            if key in args:
                args[key] = max(1, round(args[key] * factor))
    elif "d_model" in args:
        heads = int(args.get("n_heads", 1))
        for key in ("d_model", "d_ff"):
            args[key] = max(heads, heads * round(args[key] * factor / heads))
    else:
        raise FlapinvError(f"scaling: model {cfg.model_name!r} has no width to scale")
    return dataclasses.replace(cfg, model_args=args)


class DatasetCache:
    """Open each (spec, seed) dataset once."""

    def __init__(self) -> None:
        self._open: dict[tuple[str, int], Dataset] = {}

    def get(self, cfg: TrainConfig) -> Dataset:
        key = (str(cfg.dataset), cfg.data_seed)
        if key not in self._open:
            self._open[key] = open_dataset(cfg.dataset, seed=cfg.data_seed)
        return self._open[key]


def epoch_seconds(run: Path) -> float | None:
    """Sum of the epoch times in ``run/metrics.jsonl`` (None without one)."""
    if not (Path(run) / run_files.METRICS).is_file():
        return None
    return float(sum(row.get("seconds", 0.0) for row in run_files.read_metrics(Path(run))))


def summarize(
    name: str, res: dict[str, Any], val: dict[str, Any] | None, action: str, train_s: float, run: Path
) -> dict[str, Any]:
    """The JSON record of one model (``epoch_seconds``: time in its training epochs, from the run's
    metrics, so a reused run still reports what training it cost)."""
    return {
        "model": name,
        "run_dir": str(run),
        "training": action,
        "train_seconds": train_s,
        "epoch_seconds": epoch_seconds(run),
        "mae_mean": res["mae_mean"],
        "mae_median": res["mae_median"],
        "mae_per_angle_mean": res["mae_per_angle_mean"],
        "mae_per_angle_median": res["mae_per_angle_median"],
        "n_parameters": res["n_parameters"],
        "latency_batch1": res["latency_batch1"],
        "baseline_train_mean": res["baseline_train_mean"],
        "val_mae_mean": None if val is None else val["mae_mean"],
        "per_event": [{"event": e["event"], "mae": e["mae"]} for e in res["per_event"]],
    }


def compare_to_reference(models: list[dict[str, Any]], reference: str) -> None:
    """Add ``vs_reference`` (Wilcoxon p, share of events the reference wins) to each model."""
    ref = next((m for m in models if m["model"] == reference), None)
    if ref is None:
        return
    ref_events = {e["event"]: e["mae"] for e in ref["per_event"]}
    for m in models:
        if m is ref:
            continue
        a, b = paired(ref_events, {e["event"]: e["mae"] for e in m["per_event"]})
        m["vs_reference"] = {"events": int(a.size), "wilcoxon_p": wilcoxon_p(a, b), "share_won": share_won(a, b)}


def _check_same_split(records: dict[str, dict[str, Any]]) -> None:
    splits = {name: rec["split"] for name, rec in records.items()}
    first_name, first = next(iter(splits.items()))
    for name, split in splits.items():
        if split != first:
            raise FlapinvError(
                f"benchmark: {name} was trained on another split than {first_name}; "
                f"give every config the same {', '.join(SHARED_KEYS)}"
            )


def run_benchmark(
    dataset: str,
    preset: str | None,
    models: Sequence[str],
    out: Path,
    results: Path,
    config_dir: Path = CONFIGS,
    data: str | None = None,
    scaling: Sequence[float] = (),
    latency_repeats: int = 100,
    log: Log = print,
    command: str | None = None,
    closed_loop: bool = False,
) -> dict[str, Any]:
    """Train (or reuse) and evaluate ``models`` on ``dataset``; write Markdown, JSON and figures."""
    if not models:
        raise FlapinvError("benchmark: no models given")
    configs = {m: load_model_config(config_dir, dataset, m, preset, data) for m in models}
    shared = {m: tuple(getattr(c, k) for k in SHARED_KEYS) for m, c in configs.items()}
    if len(set(shared.values())) > 1:
        raise FlapinvError(
            f"benchmark: the {dataset} configs differ in {', '.join(SHARED_KEYS)}; every model must use the same split"
        )
    cache = DatasetCache()
    tag = f"{dataset}-{preset or 'default'}"
    records: list[dict[str, Any]] = []
    data_records: dict[str, dict[str, Any]] = {}
    for name, cfg in configs.items():
        ds = cache.get(cfg)
        run = Path(out) / name
        t0 = time.perf_counter()
        action = ensure_trained(cfg, ds, run)
        train_s = time.perf_counter() - t0
        data_records[name] = run_files.read_json(run / run_files.DATA, "data record")
        trip = closed_loop and rt.simulated(ds)
        res = evaluate_run(run, ds, "test", latency_repeats=latency_repeats, round_trip=trip)
        val = evaluate_run(run, ds, "val", latency_repeats=1) if name in SCALING_MODELS else None
        records.append(summarize(name, res, val, action, train_s, run))
        if closed_loop:
            records[-1]["round_trip"] = res.get("round_trip")
            control = Path(out) / f"{name}-control"
            ensure_trained(control_config(cfg), ds, control)
            records[-1]["closed_loop"] = cl.fly(run, control)
            log(f"{name}: closed loop " + ", ".join(f"{h} {c}" for h, c in zip(cl.HEADER, cl.cells(records[-1]))))
        log(
            f"{name}: {action} ({train_s:.0f} s), test MAE mean {res['mae_mean']:.4f} median "
            f"{res['mae_median']:.4f} rad, {res['n_parameters']:,} parameters"
        )
    _check_same_split(data_records)
    compare_to_reference(records, REFERENCE)

    points = []
    for name in SCALING_MODELS:
        if name not in configs:
            continue
        base = next(r for r in records if r["model"] == name)
        points.append(
            {
                "family": name,
                "factor": 1.0,
                "n_parameters": base["n_parameters"],
                "latency_p50_ms": base["latency_batch1"]["p50_ms"],
                "val_mae": base["val_mae_mean"],
            }
        )
        for factor in scaling:
            cfg = scaled_config(configs[name], factor)
            ds = cache.get(cfg)
            run = Path(out) / "scaling" / f"{name}-x{factor:g}"
            action = ensure_trained(cfg, ds, run)
            val = evaluate_run(run, ds, "val", latency_repeats=latency_repeats)
            points.append(
                {
                    "family": name,
                    "factor": factor,
                    "n_parameters": val["n_parameters"],
                    "latency_p50_ms": val["latency_batch1"]["p50_ms"],
                    "val_mae": val["mae_mean"],
                }
            )
            log(
                f"scaling {name} x{factor:g}: {action}, {val['n_parameters']:,} parameters, "
                f"val MAE {val['mae_mean']:.4f} rad"
            )

    results = Path(results)
    box = figures.box_plot(
        records, results / f"{tag}-box.png", f"{dataset} ({preset or 'default'}): per-event test MAE"
    )
    scaling_png = (
        figures.scaling_figure(points, results / f"{tag}-scaling.png", f"{dataset} ({preset or 'default'}): scaling")
        if points
        else None
    )
    first = records[0]
    report = {
        "dataset": dataset,
        "preset": preset,
        "command": command,
        "reference": REFERENCE,
        "test_events": len(first["per_event"]),
        "torch_threads": torch.get_num_threads(),
        "latency_repeats": latency_repeats,
        "models": records,
        "scaling": points,
        "figures": {"box": box.name, "scaling": scaling_png.name if scaling_png else None},
    }
    run_files.write_json(results / f"{tag}.json", _json_safe(report))
    write_text_atomic(results / f"{tag}.md", markdown_report(report))
    return report


def _json_safe(obj: Any) -> Any:
    """NaN → null, recursively (strict JSON)."""
    if isinstance(obj, float) and math.isnan(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_json_safe(v) for v in obj]
    return obj


def markdown_report(report: dict[str, Any]) -> str:
    """The benchmark as Markdown: command, table, notes and figures."""
    lines = [f"# Benchmark: {report['dataset']}, preset {report['preset'] or 'default'}", ""]
    if report.get("command"):
        lines += ["```", report["command"], "```", ""]
    lines += [benchmark_table(report["models"], report["reference"]), ""]
    if any("closed_loop" in m for m in report["models"]):
        lines += [markdown_table(["model", *cl.HEADER], [[m["model"], *cl.cells(m)] for m in report["models"]]), ""]
        lines += [
            f"- Closed loop: each model as the learned policy on its own answer (nothing fitted on the plant), "
            "and its config's under-trained control (1 epoch on 1/256 of the windows) the same way, "
            f"{cl.VEHICLE} vehicle, seed 0, 5 % wing spread; round trip: wingbeat-mean lift error of the "
            "predicted kinematics played back through the physics (`flapinv evaluate --round-trip`)."
        ]
        lines += [
            f"- {m['model']} cannot fly: {m['closed_loop']['error']}"
            for m in report["models"]
            if "error" in (m.get("closed_loop") or {})
        ]
        lines += [""]
    base = report["models"][0]["baseline_train_mean"]
    lines += [
        f"- Training-mean baseline (predicts each angle's training mean): mean MAE {base['mae_mean']:.4f}, "
        f"median {base['mae_median']:.4f} rad.",
        f"- {report['test_events']} test events, the same for every model (one seeded split); "
        "MAE in radians per event, averaged over the three angles; **best** bold, <u>second</u> underlined.",
        f"- Wilcoxon signed-rank (two-sided, `scipy.stats.wilcoxon`) of {report['reference']} against each "
        f'model over the per-event test MAE; "wins" is the share of test events where {report["reference"]} '
        "has the lower MAE.",
        f"- Batch-1 latency: {report['latency_repeats']} forward passes after 10 warm-up runs, in one process, "
        f"{report['torch_threads']} torch thread(s); numbers on a shared machine are noisy.",
        "- Time in training epochs per model (from each run's metrics; this invocation trained, resumed or "
        "reused it): "
        + ", ".join(f"{m['model']} {fmt(m.get('epoch_seconds'), '.0f')} s ({m['training']})" for m in report["models"])
        + ".",
        "",
        f"![per-event test MAE]({report['figures']['box']})",
    ]
    if report["figures"]["scaling"]:
        lines += ["", f"![scaling]({report['figures']['scaling']})"]
    else:
        lines += ["", f"No scaling figure: neither of {', '.join(SCALING_MODELS)} was benchmarked."]
    return "\n".join(lines) + "\n"
