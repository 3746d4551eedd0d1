"""The training-recipe ablation: each change to the official recipe at the quick budget, over 3 seeds.

Every variant is the paper configuration (``configs/bench-air-seq2seq-asl.toml``) at the quick
budget — 10 epochs × a fresh 1/32 of the training windows, batch 64 — starting from the official
recipe (``[presets.paper-quick]``) with the variant's overrides; each is trained with seeds
3407–3409 (the seed also draws the split, the same for every variant at one seed) and scored by
its test median MAE (eval_stride 16, the same test instants for every variant). Runs go to
``<out>/<variant>-s<seed>`` and are reused when finished with the same config. Prints the table,
writes ``<results>/recipe.md/.json/.png``.

    python benchmarks/bench_recipe.py [--variants NAME ...] [--out out/recipe] [--results benchmarks/results/recipe]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from seeded_runs import flapinv  # noqa: E402

from flapinv.atomic import write_text_atomic  # noqa: E402
from flapinv.studies.runs import run_state  # noqa: E402
from flapinv.studies.sweep import toml_dumps  # noqa: E402
from flapinv.train import run_dir as run_files  # noqa: E402
from flapinv.train.config import config_from_dict, load_config  # noqa: E402
from flapinv.train.trainer import same_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "bench-air-seq2seq-asl.toml"
SEEDS = (3407, 3408, 3409)
DEC = {"model_args.decimation": {"factor": 10}}
COS = {"lr_schedule": "cosine", "warmup_epochs": 0.5}
VARIANTS: dict[str, dict[str, Any]] = {
    "paper-quick (official recipe)": {},
    "decimate x10": DEC,
    "decimate x10 + cosine": {**DEC, **COS},
    "decimate x10 + EMA 0.99": {**DEC, "ema_decay": 0.99},
    "decimate x10 + cosine + EMA 0.99": {**DEC, **COS, "ema_decay": 0.99},
    "decimate x10 + cosine + lr 0.006 (previous quick)": {**DEC, **COS, "learning_rate": 0.006},
    "decimate x10 + cosine + lr 0.006 + EMA 0.99": {**DEC, **COS, "learning_rate": 0.006, "ema_decay": 0.99},
    "decimate x10 + grad clip 1.0": {**DEC, "grad_clip_norm": 1.0},
    "decimate x10 + load-cell augmentation": {
        **DEC,
        "augment_noise": 0.002,
        "augment_gain": 0.05,
        "augment_offset": 0.002,
        "augment_ramp": 0.002,
    },
    "decimate x10 + lr 0.006 + EMA 0.99 (quick)": {**DEC, "learning_rate": 0.006, "ema_decay": 0.99},
    "decimate x10 + cosine + lr 0.006 + AdamW 0.01": {
        **DEC,
        **COS,
        "learning_rate": 0.006,
        "optimizer_name": "AdamW",
        "weight_decay": 0.01,
    },
    "decimate x10 + cosine (warm-up 1) + lr 0.008": {
        **DEC,
        "lr_schedule": "cosine",
        "warmup_epochs": 1.0,
        "learning_rate": 0.008,
    },
}
SLUG = {name: i for i, name in enumerate(VARIANTS)}


def variant_config(overrides: dict[str, Any], seed: int) -> dict[str, Any]:
    """The resolved config dict of one variant and seed."""
    cfg = load_config(CONFIG, preset="paper-quick").to_dict()
    for key, value in overrides.items():
        if key.startswith("model_args."):
            cfg["model_args"] = {**cfg["model_args"], key.split(".", 1)[1]: value}
        else:
            cfg[key] = value
    cfg["seed"] = seed
    return config_from_dict(cfg).to_dict()


def run_variant(name: str, seed: int, out: Path) -> float:
    """Train (unless finished with this config) and evaluate one run; its test median MAE."""
    cfg = variant_config(VARIANTS[name], seed)
    run = out / f"v{SLUG[name]}-s{seed}"
    status = run_state(run)
    if not (
        status == "finished"
        and same_config(run_files.read_json(run / run_files.CONFIG, "config"), config_from_dict(cfg))
    ):
        path = out / f"v{SLUG[name]}-s{seed}.toml"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(toml_dumps(cfg), encoding="utf-8")
        flapinv("train", str(path), "--out", str(run), "--no-progress", *(["--resume"] if status != "new" else []))
    if not (run / "eval" / "test.json").exists():
        flapinv("evaluate", str(run))
    return float(json.loads((run / "eval" / "test.json").read_text())["mae_median"])


def merged_rows(previous: Path, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rows`` plus the rows of other variants in an earlier ``recipe.json`` (same variant, same
    overrides), in table order: a ``--variants`` run adds rows instead of dropping the others."""
    if not previous.is_file():
        return rows
    done = {r["variant"] for r in rows}
    kept = [
        r
        for r in json.loads(previous.read_text())["rows"]
        if r["variant"] in VARIANTS and r["variant"] not in done and r["overrides"] == VARIANTS[r["variant"]]
    ]
    for r in kept:
        r["index"] = SLUG[r["variant"]]
    return sorted(rows + kept, key=lambda r: r["index"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--variants",
        nargs="+",
        type=int,
        default=None,
        metavar="INDEX",
        help="row numbers of the table to run (default all)",
    )
    ap.add_argument("--out", type=Path, default=Path("out/recipe"))
    ap.add_argument("--results", type=Path, default=Path("benchmarks/results/recipe"))
    args = ap.parse_args()
    names = [n for i, n in enumerate(VARIANTS) if args.variants is None or i in args.variants]
    rows = []
    for name in names:
        maes = [run_variant(name, s, args.out) for s in SEEDS]
        rows.append(
            {
                "variant": name,
                "index": SLUG[name],
                "overrides": VARIANTS[name],
                "per_seed": dict(zip(map(str, SEEDS), maes, strict=True)),
                "mean": statistics.fmean(maes),
                "std": statistics.stdev(maes),
            }
        )
        print(
            f"{SLUG[name]:>2} {name:<46} "
            + " ".join(f"{m:.4f}" for m in maes)
            + f"  mean {rows[-1]['mean']:.4f} ± {rows[-1]['std']:.4f}",
            flush=True,
        )
    rows = merged_rows(args.results / "recipe.json", rows)
    base = next((r["mean"] for r in rows if r["index"] == 0), None)
    command = "python benchmarks/bench_recipe.py"
    lines = [
        "# Training-recipe ablation: bench-air, paper configuration, quick budget, 3 seeds",
        "",
        "```",
        command,
        "```",
        "",
        "| # | variant | " + " | ".join(f"seed {s}" for s in SEEDS) + " | mean ± sd | vs official |",
        "|---|---|" + "---|" * len(SEEDS) + "---|---|",
    ]
    for r in rows:
        delta = "–" if base is None or r["index"] == 0 else f"{100 * (r['mean'] / base - 1):+.1f} %"
        lines.append(
            f"| {r['index']} | {r['variant']} | "
            + " | ".join(f"{r['per_seed'][str(s)]:.4f}" for s in SEEDS)
            + f" | {r['mean']:.4f} ± {r['std']:.4f} | {delta} |"
        )
    lines += [
        "",
        "Test median MAE [rad] over the 24 test events of each seed's split (eval_stride 16); sd = "
        "sample standard deviation over the 3 seeds. Seeded runs are deterministic on one machine, not "
        "across CPUs.",
        "",
        "![recipe ablation](recipe.png)",
        "",
    ]
    args.results.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.results / "recipe.md", "\n".join(lines))
    run_files.write_json(args.results / "recipe.json", {"command": command, "seeds": list(SEEDS), "rows": rows})
    fig, ax = plt.subplots(figsize=(7.5, 0.45 * len(rows) + 1.5))
    for i, r in enumerate(rows):
        ax.plot(list(r["per_seed"].values()), [i] * len(SEEDS), "o", color="tab:blue", alpha=0.6)
        ax.errorbar(r["mean"], i, xerr=r["std"], fmt="s", color="k", capsize=3)
    ax.set_yticks(range(len(rows)), [r["variant"] for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("test median MAE [rad]")
    ax.set_title("recipe ablation (dots: seeds; square: mean ± sd)")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.results / "recipe.png", dpi=130)
    print(f"wrote {args.results}/recipe.md/.json/.png\nreproduce: {command}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
