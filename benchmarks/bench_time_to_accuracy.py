"""Accuracy per minute of training: test median MAE against single-core training wall time, per recipe.

Every row trains on bench-air (the paper's Seq2Seq+ASL, ``configs/bench-air-seq2seq-asl.toml``, or an
MCU preset) in one process with one thread, for each seed (the seed also draws the event split):

- the official recipe at the quick budget (``--preset paper-quick``: 512-step GRU, Adam 3e-3), whose
  training time W (the sum of its epochs' times, validation included) sets the budget of the rows
  marked "at W";
- the official recipe as the paper runs it (the config as written: batch 512, Adam 1e-3, every
  window each epoch) stopped at W: its first epoch cut to the windows that the paper-quick run
  trained in W at its measured rate (the first windows of the same shuffled order, then validation);
- flapinv's quick recipe (``--preset quick``), and the same with each window's mean removed in the
  front end (``remove_mean``, as the MCU presets);
- flapinv's standard recipe with the window mean removed, stopped at W: as many of its epochs as
  the quick run's epoch time says fit in W (its early stopping still applies);
- the MCU presets (2 ms and 10 ms on the Cortex-M4F, their quick presets);
- a control that the benchmark must tell apart: the paper config's under-trained control
  (``flapinv train --control``: 1 epoch on 1/256 of the windows).

Each run is evaluated with ``flapinv evaluate`` (test median MAE at the run's own instants; the MCU
presets predict at a later lag, intersect 49/33, and are scored at their own instants). Prints the
table (mean ± sd over seeds, wall time in s), writes ``tta.md``, ``tta.json`` and ``tta.png`` into
``--results`` and exits 1 when flapinv's best paper-size recipe within W is not at least 25 % below
the official recipe, or when the control is not the worst row. Finished runs are reused (their
recorded times are kept). Times depend on the machine and its load; run nothing else beside it.

    python benchmarks/bench_time_to_accuracy.py [--seeds 3407 1 2] [--out out/bench-air-seeds] [--results DIR]
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

from seeded_runs import (
    MCU_PRESETS,
    MEAN_REMOVED,
    PAPER,
    flapinv,
    mean_and_sd,
    paper_mean_removed,
    seeded_run,
    seeds_parser,
    variant_config,
)

MCU = {f"MCU {name} (quick)": config for name, config in MCU_PRESETS.items()}
OFFICIAL = "official recipe (paper-quick)"
BEST = ("flapinv quick", "flapinv quick, mean removed", "flapinv standard, mean removed, at W")
"""The paper-size rows of flapinv's recipes the 25 % criterion takes the best of (those within W)."""
CONTROL = "control (1 epoch on 1/256)"


@dataclass(frozen=True)
class Point:
    """One trained run: its test median MAE, training wall time and epochs."""

    mae: float
    seconds: float
    epochs: int


def point(run: Path) -> Point:
    """Evaluate ``run`` (unless done) and read its test median MAE and summed epoch times."""
    if not (run / "eval" / "test.json").exists():
        flapinv("evaluate", str(run))
    mae = json.loads((run / "eval" / "test.json").read_text())["mae_median"]
    epochs = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    return Point(mae, sum(e["seconds"] for e in epochs), len(epochs))


def seed_rows(seed: int, out: Path) -> dict[str, Point]:
    """Every row's run for ``seed``."""
    from flapinv.train.config import load_config

    rows: dict[str, Point] = {}
    official = seeded_run(PAPER, seed, out, "paper-quick")
    rows[OFFICIAL] = point(official)
    budget = rows[OFFICIAL].seconds
    history = [json.loads(line) for line in (official / "metrics.jsonl").read_text().splitlines() if line.strip()]
    rate = statistics.median(e["train_windows_per_s"] for e in history)
    n_train = json.loads((official / "data.json").read_text())["n_windows"]["train"]
    stride = max(1, math.ceil(n_train / (rate * budget)))
    paper_cut = variant_config(PAPER, None, out, f"paper-at-W-s{seed}", n_epochs=1, stride=stride)
    rows["official recipe (paper), at W"] = point(seeded_run(paper_cut, seed, out, None))
    rows["flapinv quick"] = point(seeded_run(PAPER, seed, out, "quick"))
    quick_rm = paper_mean_removed(out)
    rows["flapinv quick, mean removed"] = q = point(seeded_run(quick_rm, seed, out, None))
    std = variant_config(PAPER, "standard", out, "standard-mean-removed", **MEAN_REMOVED)
    quick_cfg, std_cfg = load_config(quick_rm), load_config(std)
    epoch_s = q.seconds / q.epochs * quick_cfg.stride / std_cfg.stride
    n_epochs = max(1, min(std_cfg.n_epochs, int(budget // epoch_s)))
    std_cut = variant_config(std, None, out, f"standard-mean-removed-at-W-s{seed}", n_epochs=n_epochs)
    rows["flapinv standard, mean removed, at W"] = point(seeded_run(std_cut, seed, out, None))
    for name, config in MCU.items():
        rows[name] = point(seeded_run(config, seed, out, "quick"))
    rows[CONTROL] = point(seeded_run(PAPER, seed, out, "quick", control=True))
    return rows


def summary(per_seed: dict[int, dict[str, Point]]) -> dict[str, dict[str, float]]:
    """Row → mean and sd over seeds of MAE and seconds."""
    names = next(iter(per_seed.values())).keys()
    out = {}
    for name in names:
        mae, mae_sd = mean_and_sd([rows[name].mae for rows in per_seed.values()])
        sec, sec_sd = mean_and_sd([rows[name].seconds for rows in per_seed.values()])
        out[name] = {"mae": mae, "mae_sd": mae_sd, "seconds": sec, "seconds_sd": sec_sd}
    return out


def best_within_budget(per_seed: dict[int, dict[str, Point]]) -> tuple[str, float]:
    """flapinv's best paper-size row whose every seed trained within that seed's W, and its mean MAE."""
    fits = [n for n in BEST if all(rows[n].seconds <= rows[OFFICIAL].seconds * 1.05 for rows in per_seed.values())]
    maes = {n: statistics.mean(rows[n].mae for rows in per_seed.values()) for n in fits}
    name = min(maes, key=maes.__getitem__)
    return name, maes[name]


def figure(stats: dict[str, dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for name, s in stats.items():
        ax.errorbar(s["seconds"], s["mae"], xerr=s["seconds_sd"], yerr=s["mae_sd"], fmt="o", capsize=3, label=name)
    ax.axvline(stats[OFFICIAL]["seconds"], color="grey", ls="--", lw=1, label="W: paper-quick's training time")
    ax.set_xscale("log")
    ax.set_xlabel("training wall time, one core [s] (mean over seeds)")
    ax.set_ylabel("test median MAE [rad]")
    ax.set_title("bench-air: accuracy per training time")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    ap = seeds_parser(__doc__.splitlines()[0], "out/bench-air-seeds")
    args = ap.parse_args()
    per_seed: dict[int, dict[str, Point]] = {}
    for seed in args.seeds:
        per_seed[seed] = seed_rows(seed, args.out)
        done = "; ".join(f"{n} {p.mae:.4f} in {p.seconds:.0f} s" for n, p in per_seed[seed].items())
        print(f"seed {seed}: {done}", flush=True)
    stats = summary(per_seed)
    lines = [
        "| recipe | test median MAE (mean ± sd) [rad] | training time, one core [s] | vs official |",
        "|---|---|---|---|",
    ]
    for name, s in stats.items():
        lines.append(
            f"| {name} | {s['mae']:.4f} ± {s['mae_sd']:.4f} | {s['seconds']:.0f} ± {s['seconds_sd']:.0f} | "
            f"{100 * (s['mae'] / stats[OFFICIAL]['mae'] - 1):+.1f} % |"
        )
    best, best_mae = best_within_budget(per_seed)
    gain = 1 - best_mae / stats[OFFICIAL]["mae"]
    control_worst = all(stats[CONTROL]["mae"] > s["mae"] for n, s in stats.items() if n != CONTROL)
    verdict = (
        f"flapinv's best paper-size recipe within W ({best}): {100 * gain:.1f} % below the official recipe "
        f"({'meets' if gain >= 0.25 else 'misses'} the 25 % aim); the control is "
        f"{'the worst row' if control_worst else 'NOT the worst row'}"
    )
    command = "python benchmarks/bench_time_to_accuracy.py --seeds " + " ".join(map(str, args.seeds))
    print("\n".join(lines) + "\n" + verdict)
    if args.results is not None:
        args.results.mkdir(parents=True, exist_ok=True)
        data = {
            "command": command,
            "seeds": {str(s): {n: vars(p) for n, p in rows.items()} for s, rows in per_seed.items()},
            "summary": stats,
            "best_within_W": {"row": best, "mae": best_mae, "gain_vs_official": gain},
            "control_worst": control_worst,
        }
        (args.results / "tta.json").write_text(json.dumps(data, indent=2) + "\n")
        import torch

        machine = (
            f"Measured on {platform.machine()} ({os.cpu_count()} cores, torch CPU capability "
            f"{torch.backends.cpu.get_cpu_capability()}), one thread per training run."
        )
        body = "\n".join(lines) + f"\n\n{verdict}.\n\n{machine}\n\n`{command} --results {args.results}`\n"
        (args.results / "tta.md").write_text("# Accuracy per training time (bench-air)\n\n" + body)
        figure(stats, args.results / "tta.png")
    print("command: " + command + (f" --results {args.results}" if args.results else ""))
    return 0 if gain >= 0.25 and control_worst else 1


if __name__ == "__main__":
    sys.exit(main())
