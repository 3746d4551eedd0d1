"""Embedded presets vs the paper configuration over seeds, at the same test instants.

For each seed the paper configuration (configs/bench-air-seq2seq-asl.toml, with the official
recipe at the quick budget: ``--preset paper-quick``) and each embedded preset (its quick preset)
are trained (the seed also draws the event split, so every
comparison is paired within a seed), then every preset is scored at the test instants it
shares with the paper model of the same seed (``flapinv evaluate --common-with``) and the
paper model at the instants it shares with that preset. Prints per-seed and mean ± spread
of the test median MAE and writes a JSON next to the Markdown table of
``benchmarks/results/embedded/``. Finished runs are reused.

    python benchmarks/bench_embedded_seeds.py [--seeds 3407 1 2] [--out out/embedded-seeds]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from seeded_runs import flapinv, seeded_run

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "bench-air-seq2seq-asl.toml"
PRESETS = {
    "embedded (2 ms)": ROOT / "configs" / "bench-air-seq2seq-asl-embedded.toml",
    "embedded-10ms": ROOT / "configs" / "bench-air-seq2seq-asl-embedded-10ms.toml",
}


def trained(config: Path, seed: int, out: Path, preset: str = "quick") -> Path:
    """The ``preset`` run of ``config`` with ``seed`` (trained and evaluated unless already there)."""
    run = seeded_run(config, seed, out, preset)
    if not (run / "eval" / "test.json").exists():
        flapinv("evaluate", str(run))
    return run


def common(run: Path, other: Path) -> dict:
    """``run`` scored at the instants it shares with ``other``."""
    flapinv("evaluate", str(run), "--common-with", str(other))
    res = json.loads((run / "eval" / "test-common.json").read_text())
    return {"median": res["mae_median"], "mean": res["mae_mean"], "stroke": res["mae_per_angle_mean"]["stroke"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[3407, 1, 2])
    ap.add_argument("--out", type=Path, default=Path("out/embedded-seeds"))
    args = ap.parse_args()
    rows = {}
    for name, config in PRESETS.items():
        per_seed = []
        for seed in args.seeds:
            paper, mcu = trained(PAPER, seed, args.out, "paper-quick"), trained(config, seed, args.out)
            per_seed.append({"seed": seed, "preset": common(mcu, paper), "paper": common(paper, mcu)})
        rows[name] = per_seed
        med = [r["preset"]["median"] for r in per_seed]
        ref = [r["paper"]["median"] for r in per_seed]
        print(
            f"{name}: test median MAE per seed {', '.join(f'{m:.4f}' for m in med)} -> mean "
            f"{statistics.mean(med):.4f} ± {statistics.stdev(med):.4f}; paper configuration at the same instants "
            f"{', '.join(f'{m:.4f}' for m in ref)} -> {statistics.mean(ref):.4f} ± {statistics.stdev(ref):.4f}; "
            f"ratio {statistics.mean(med) / statistics.mean(ref):.3f}"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "seeds.json").write_text(json.dumps(rows, indent=2) + "\n")
    print("command: python benchmarks/bench_embedded_seeds.py --seeds " + " ".join(map(str, args.seeds)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
