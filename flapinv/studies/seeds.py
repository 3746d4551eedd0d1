"""``flapinv benchmark --seeds N``: every model over N training seeds, mean ± spread and paired tests.

One seed says little when the seed-to-seed spread is as large as the difference between models.
Each (model, seed) job trains ``<configs>/<dataset>-<model>.toml`` with ``seed = config seed + k``
(k = 0…N−1; the seed also draws the event split, so every model sees the same split per seed) into
``<out>/<model>-s<seed>`` and scores its test events. The report gives, per model, the mean, sample
standard deviation and range over seeds of the test median and mean MAE, and against the reference
model a two-sided Wilcoxon signed-rank test over all (seed, event) pairs and the share of pairs and
of seeds it wins.

The grid of jobs can be spread over processes or machines through an Optuna study: with ``storage``
every worker running the same command takes grid points from a ``GridSampler`` study on that RDB
storage (the one ``flapinv sweep`` uses), and a job's per-event results travel in the trial's user
attributes, so whichever worker sees the grid complete writes the report.
"""

from __future__ import annotations

import dataclasses
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flapinv.atomic import write_text_atomic
from flapinv.errors import FlapinvError
from flapinv.resources import CONFIGS
from flapinv.studies.benchmark import DatasetCache, Log, epoch_seconds, load_model_config
from flapinv.studies.figures import seeds_figure
from flapinv.studies.runs import ensure_trained
from flapinv.studies.stats import paired, share_won, wilcoxon_p
from flapinv.studies.tables import fmt, mark, markdown_table, rank_marks
from flapinv.train import run_dir as run_files
from flapinv.train.evaluate import evaluate_run

JOB_SEPARATOR = "@"


def job_name(model: str, seed: int) -> str:
    return f"{model}{JOB_SEPARATOR}{seed}"


def run_job(
    model: str,
    seed: int,
    dataset: str,
    preset: str | None,
    out: Path,
    config_dir: Path,
    data: str | None,
    cache: DatasetCache,
) -> dict[str, Any]:
    """Train (or reuse) one (model, seed) run and score its test events."""
    cfg = dataclasses.replace(load_model_config(config_dir, dataset, model, preset, data), seed=seed)
    ds = cache.get(cfg)
    run = Path(out) / f"{model}-s{seed}"
    action = ensure_trained(cfg, ds, run)
    res = evaluate_run(run, ds, "test", latency_repeats=1)
    return {
        "model": model,
        "seed": seed,
        "run_dir": str(run),
        "training": action,
        "epoch_seconds": epoch_seconds(run),
        "mae_median": res["mae_median"],
        "mae_mean": res["mae_mean"],
        "n_parameters": res["n_parameters"],
        "per_event": [[int(e["event"]), float(e["mae"])] for e in res["per_event"]],
    }


def spread(values: Sequence[float]) -> dict[str, float]:
    """Mean, sample standard deviation (0 for one value), min and max."""
    return {
        "mean": statistics.fmean(values),
        "std": statistics.stdev(values) if len(values) > 1 else 0.0,
        "min": min(values),
        "max": max(values),
    }


def summarize(
    jobs: Sequence[dict[str, Any]], models: Sequence[str], seeds: Sequence[int], reference: str
) -> list[dict[str, Any]]:
    """Per-model statistics over seeds and the paired comparison with ``reference``."""
    by = {(j["model"], j["seed"]): j for j in jobs}
    missing = [job_name(m, s) for m in models for s in seeds if (m, s) not in by]
    if missing:
        raise FlapinvError(
            f"benchmark --seeds: jobs not finished: {', '.join(missing)}; run the command again "
            "(finished runs are reused)"
        )
    pairs = {m: {(s, ev): mae for s in seeds for ev, mae in by[m, s]["per_event"]} for m in models}
    rows = []
    for m in models:
        row: dict[str, Any] = {
            "model": m,
            "n_parameters": by[m, seeds[0]]["n_parameters"],
            "per_seed": {
                str(s): {
                    "mae_median": by[m, s]["mae_median"],
                    "mae_mean": by[m, s]["mae_mean"],
                    "epoch_seconds": by[m, s]["epoch_seconds"],
                }
                for s in seeds
            },
            "mae_median": spread([by[m, s]["mae_median"] for s in seeds]),
            "mae_mean": spread([by[m, s]["mae_mean"] for s in seeds]),
        }
        if m != reference and reference in pairs:
            a, b = paired(pairs[reference], pairs[m])
            row["vs_reference"] = {
                "pairs": int(a.size),
                "wilcoxon_p": wilcoxon_p(a, b),
                "share_won": share_won(a, b),
                "seeds_won": sum(by[reference, s]["mae_median"] < by[m, s]["mae_median"] for s in seeds),
            }
        rows.append(row)
    return rows


def markdown_report(report: dict[str, Any]) -> str:
    """The seed benchmark as Markdown: command, table, notes, figure."""
    rows = report["models"]
    ref = report["reference"]
    marks = rank_marks([r["mae_median"]["mean"] for r in rows])
    table = []
    for r, rank in zip(rows, marks, strict=True):
        med, mean = r["mae_median"], r["mae_mean"]
        vs = r.get("vs_reference")
        table.append(
            [
                r["model"],
                f"{r['n_parameters']:,}",
                mark(f"{med['mean']:.4f} ± {med['std']:.4f}", rank),
                f"{med['min']:.4f}–{med['max']:.4f}",
                f"{mean['mean']:.4f} ± {mean['std']:.4f}",
                " ".join(f"{r['per_seed'][str(s)]['mae_median']:.4f}" for s in report["seeds"]),
                "reference" if vs is None else f"{fmt(vs['wilcoxon_p'], '.3g')}",
                "–" if vs is None else f"{vs['share_won']:.0%} / {vs['seeds_won']} of {len(report['seeds'])}",
            ]
        )
    lines = [
        f"# Benchmark over {len(report['seeds'])} seeds: {report['dataset']}, preset {report['preset'] or 'default'}",
        "",
    ]
    if report.get("command"):
        lines += ["```", report["command"], "```", ""]
    lines += [
        markdown_table(
            [
                "model",
                "parameters",
                "test median MAE, mean ± sd [rad]",
                "range",
                "test mean MAE, mean ± sd",
                "per seed (median)",
                f"Wilcoxon p vs {ref}",
                f"{ref} wins (pairs / seeds)",
            ],
            table,
        ),
        "",
    ]
    lines += [
        f"- Seeds {', '.join(map(str, report['seeds']))}: the training seed, which also draws the event split "
        "(the same split for every model at one seed). sd = sample standard deviation over seeds.",
        f"- Wilcoxon signed-rank (two-sided, `scipy.stats.wilcoxon`) of {ref} against each model over every "
        '(seed, test event) pair of per-event MAE; "wins": share of pairs where it has the lower MAE, and '
        "the number of seeds where its test median MAE is lower.",
        "- Seeded runs are deterministic on one machine and thread count, not across CPUs.",
        "",
        f"![test median MAE per seed]({report['figure']})",
    ]
    return "\n".join(lines) + "\n"


def run_seed_benchmark(
    dataset: str,
    preset: str | None,
    models: Sequence[str],
    n_seeds: int,
    out: Path,
    results: Path,
    config_dir: Path = CONFIGS,
    data: str | None = None,
    storage: str | None = None,
    reference: str = "seq2seq-asl",
    log: Log = print,
    command: str | None = None,
) -> dict[str, Any] | None:
    """Run the (model, seed) grid (locally, or as one worker of an Optuna study on ``storage``);
    write ``<results>/<dataset>-<preset>-seeds.md/.json/.png`` once every job is done.

    Returns the report, or None when this worker finished its share while others still run.
    """
    if not models:
        raise FlapinvError("benchmark: no models given")
    base_seed = {m: load_model_config(config_dir, dataset, m, preset, data).seed for m in models}
    if len(set(base_seed.values())) > 1:
        raise FlapinvError(
            f"benchmark --seeds: the {dataset} configs have different seeds "
            f"({', '.join(f'{m} {s}' for m, s in base_seed.items())}); give them the same seed"
        )
    seeds = [next(iter(base_seed.values())) + k for k in range(n_seeds)]
    cache = DatasetCache()
    if storage is None:
        jobs = []
        for m in models:
            for s in seeds:
                jobs.append(run_job(m, s, dataset, preset, out, config_dir, data, cache))
                log(f"{m} seed {s}: {jobs[-1]['training']}, test median MAE {jobs[-1]['mae_median']:.4f} rad")
    else:
        done = _grid_worker(storage, dataset, preset, models, seeds, out, config_dir, data, cache, log)
        if done is None:
            return None
        jobs = done
    rows = summarize(jobs, models, seeds, reference)
    tag = f"{dataset}-{preset or 'default'}-seeds"
    results = Path(results)
    figure = seeds_figure(
        rows,
        seeds,
        results / f"{tag}.png",
        f"{dataset} ({preset or 'default'}): test median MAE over {len(seeds)} seeds",
    )
    report = {
        "dataset": dataset,
        "preset": preset,
        "command": command,
        "reference": reference,
        "seeds": seeds,
        "models": rows,
        "jobs": jobs,
        "figure": figure.name,
    }
    run_files.write_json(results / f"{tag}.json", report)
    write_text_atomic(results / f"{tag}.md", markdown_report(report))
    return report


def _grid_worker(
    storage: str,
    dataset: str,
    preset: str | None,
    models: Sequence[str],
    seeds: Sequence[int],
    out: Path,
    config_dir: Path,
    data: str | None,
    cache: DatasetCache,
    log: Log,
) -> list[dict[str, Any]] | None:
    """Take grid points from the shared study until none is left; the jobs once all are complete."""
    import optuna

    from flapinv.studies.sweep import open_study

    grid = [job_name(m, s) for m in models for s in seeds]
    name = f"benchmark-seeds-{dataset}-{preset or 'default'}"
    signature = {"dataset": dataset, "preset": preset or "", "grid": grid}
    study = open_study(storage, name, signature, optuna.samplers.GridSampler({"job": grid}, seed=0), prune=False)

    def objective(trial: optuna.Trial) -> float:
        model, seed = trial.suggest_categorical("job", grid).split(JOB_SEPARATOR)
        job = run_job(model, int(seed), dataset, preset, out, config_dir, data, cache)
        for key, value in job.items():
            trial.set_user_attr(key, value)
        log(f"{model} seed {seed}: {job['training']}, test median MAE {job['mae_median']:.4f} rad")
        return float(job["mae_median"])

    def complete() -> dict[str, dict[str, Any]]:
        trials = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
        return {t.params["job"]: dict(t.user_attrs) for t in trials if "job" in t.params}

    while len(complete()) < len(grid):
        running = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))
        if len(complete()) + len(running) >= len(grid):
            return None  # the rest is taken by other workers; the last of them writes the report
        study.optimize(objective, n_trials=1)
    return list(complete().values())
