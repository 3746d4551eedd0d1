"""Embedded presets vs the paper-size model over seeds, at the same test instants, fp32 and int8 C.

For each seed the paper-size model (configs/bench-air-seq2seq-asl.toml with flapinv's quick recipe:
``--preset quick``), the same with each window's mean removed in its front end (the presets' input;
a variant config written beside the runs), and each embedded preset (its quick preset) are trained
(the seed also draws the event split, so every comparison is paired within a seed). Each preset is
scored at the test instants it shares with the paper-size model of the same seed (``flapinv
evaluate --common-with``), and both paper-size models at those instants. Each preset run is exported
(``flapinv-export --int8``: int8 C test MAE against fp32, bit-identity with the golden model) and
seed 3407's export runs as firmware on the emulated Cortex-M4F (``flapinv firmware run --target
cortex-m4 --check-budget``: time per inference). A control it has to tell apart: each preset's
under-trained control (``flapinv train --control``: 1 epoch on 1/256 of the windows), scored at the
same instants. Prints per-seed and mean ± spread, the verdicts of issue 29's criteria (2 ms preset
≤ the paper-size model, 10 ms preset ≥ 5 % below it, on the mean over seeds; int8 C within 2 % of
fp32 and bit-identical to the golden model on every seed; every preset below its control on every
seed) and exits 1 when one fails; writes ``seeds.json`` and ``seeds.md`` into ``--results``.
Finished runs are reused.

    python benchmarks/bench_embedded_seeds.py [--seeds 3407 1 2] [--out out/bench-air-seeds] [--results DIR]
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

from seeded_runs import (
    MCU_PRESETS,
    PAPER,
    flapinv,
    mean_and_sd,
    paper_mean_removed,
    seeded_export,
    seeded_run,
    seeds_parser,
)

PRESETS = {f"embedded ({name})": config for name, config in MCU_PRESETS.items()}
FIRMWARE_SEED = 3407
MAX_RATIO = {"embedded (2 ms)": 1.0, "embedded (10 ms)": 0.95}
"""Issue 29: the preset's mean test median MAE over that of the paper-size model, at most."""
INT8_TOLERANCE = 0.02


def trained(config: Path, seed: int, out: Path, preset: str | None = "quick", control: bool = False) -> Path:
    """The ``preset`` run of ``config`` with ``seed``, or its control (trained and evaluated unless
    already there)."""
    run = seeded_run(config, seed, out, preset, control=control)
    if not (run / "eval" / "test.json").exists():
        flapinv("evaluate", str(run))
    return run


def common(run: Path, other: Path) -> dict[str, float]:
    """``run`` scored at the instants it shares with ``other``."""
    flapinv("evaluate", str(run), "--common-with", str(other))
    res = json.loads((run / "eval" / "test-common.json").read_text())
    return {"median": res["mae_median"], "mean": res["mae_mean"], "stroke": res["mae_per_angle_mean"]["stroke"]}


def int8(run: Path, config: Path, seed: int, out: Path) -> dict[str, Any]:
    """The int8 C path of ``run``'s export: test median MAE, against fp32, bit-identity with golden."""
    export = seeded_export(run, config, seed, out).parent
    parity = json.loads((export / "report.json").read_text())["parity"]
    c = parity["c_int8"]
    return {
        "export": str(export),
        "fp32": parity["pytorch_fp32"]["test_median_mae"],
        "c_int8": c["test_median_mae"],
        "rel_to_fp32": c["median_mae_rel_to_fp32"],
        "bit_identical_to_golden": c["vs_golden"]["all_identical"],
    }


def m4f_firmware_report(export: Path) -> dict[str, Any]:
    """The ``flapinv firmware run --target cortex-m4 --check-budget`` report of ``export`` (time per
    int8 inference: QEMU instruction count × CPI, budgets, parity)."""
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "fw.json"
        flapinv("firmware", "run", str(export), "--target", "cortex-m4", "--check-budget", "--json", str(report))
        return json.loads(report.read_text())


def ratio(per_seed: list[dict[str, Any]], model: str, other: str = "paper") -> float:
    """Mean over seeds of ``model``'s test median MAE over that of ``other`` (same instants)."""
    return statistics.mean(r[model]["median"] for r in per_seed) / statistics.mean(r[other]["median"] for r in per_seed)


def mean_sd(values: list[float]) -> str:
    """``mean ± sd`` over seeds (the value alone for one seed)."""
    mean, sd = mean_and_sd(values)
    return f"{mean:.4f} ± {sd:.4f}" if len(values) > 1 else f"{mean:.4f}"


def table(rows: dict[str, list[dict[str, Any]]], seeds: list[int]) -> str:
    """The Markdown table of ``seeds.md``."""
    head = " | ".join(f"seed {s}" for s in seeds)
    lines = [
        "# Embedded presets vs the paper-size model, same test instants",
        "",
        "Test median MAE over the test events [rad], fp32, at the instants each preset shares with the "
        "paper-size model of the same seed. Paper-size: `configs/bench-air-seq2seq-asl.toml --preset quick` "
        '(flapinv\'s recipe); "mean removed": the same with `remove_mean = true` in its front end.',
        "",
        f"| model | {head} | mean ± sd | paper-size | ratio | paper-size, mean removed | ratio "
        "| control (1 epoch on 1/256) |",
        f"|---|{'---|' * len(seeds)}---|---|---|---|---|---|",
    ]
    for name, per_seed in rows.items():
        med = [r["preset"]["median"] for r in per_seed]
        ref = [r["paper"]["median"] for r in per_seed]
        rm = [r["paper_mean_removed"]["median"] for r in per_seed]
        ctl = [r["control"]["median"] for r in per_seed]
        lines.append(
            f"| {name} | {' | '.join(f'{m:.4f}' for m in med)} | {mean_sd(med)} | {mean_sd(ref)} | "
            f"{ratio(per_seed, 'preset'):.3f} | {mean_sd(rm)} | "
            f"{ratio(per_seed, 'preset', 'paper_mean_removed'):.3f} | {mean_sd(ctl)} |"
        )
    lines += ["", "int8 C (bit-identical to the golden model on every test window), each run's own instants:", ""]
    lines += ["| preset | seed | fp32 | int8 C | int8 vs fp32 | bit-identical |", "|---|---|---|---|---|---|"]
    for name, per_seed in rows.items():
        for r in per_seed:
            q = r["int8"]
            lines.append(
                f"| {name} | {r['seed']} | {q['fp32']:.4f} | {q['c_int8']:.4f} | {100 * q['rel_to_fp32']:+.1f} % | "
                f"{'yes' if q['bit_identical_to_golden'] else 'NO'} |"
            )
    lines += ["", "Verdicts:", ""] + [f"- {v}" for v in verdicts(rows)]
    return "\n".join(lines) + "\n"


def verdicts(rows: dict[str, list[dict[str, Any]]]) -> list[str]:
    """One line per criterion of each preset, starting "meets" or "MISSES"."""
    out = []
    for name, per_seed in rows.items():
        to_paper = ratio(per_seed, "preset")
        worst_int8 = max(abs(r["int8"]["rel_to_fp32"]) for r in per_seed)
        identical = all(r["int8"]["bit_identical_to_golden"] for r in per_seed)
        below_control = all(r["preset"]["median"] < r["control"]["median"] for r in per_seed)
        out += [
            f"{'meets' if to_paper <= MAX_RATIO[name] else 'MISSES'}: {name} at {to_paper:.3f}× the paper-size model "
            f"(at most {MAX_RATIO[name]:.2f}×)",
            f"{'meets' if worst_int8 <= INT8_TOLERANCE and identical else 'MISSES'}: {name} int8 C within "
            f"{100 * worst_int8:.1f} % of fp32 on every seed (at most {100 * INT8_TOLERANCE:.0f} %), "
            f"{'bit-identical' if identical else 'NOT bit-identical'} to the golden model",
            f"{'meets' if below_control else 'MISSES'}: {name} below its under-trained control on every seed",
        ]
    return out


def main() -> int:
    ap = seeds_parser(__doc__.splitlines()[0], "out/bench-air-seeds")
    args = ap.parse_args()
    mean_removed = paper_mean_removed(args.out)
    rows: dict[str, list[dict[str, Any]]] = {}
    for name, config in PRESETS.items():
        per_seed = []
        for seed in args.seeds:
            paper, paper_rm = trained(PAPER, seed, args.out), trained(mean_removed, seed, args.out, None)
            mcu, control = trained(config, seed, args.out), trained(config, seed, args.out, control=True)
            row = {
                "seed": seed,
                "preset": common(mcu, paper),
                "paper": common(paper, mcu),
                "paper_mean_removed": common(paper_rm, mcu),
                "control": common(control, paper),
                "int8": int8(mcu, config, seed, args.out),
            }
            if seed == FIRMWARE_SEED:
                row["firmware_m4f"] = m4f_firmware_report(Path(row["int8"]["export"]))
            per_seed.append(row)
        rows[name] = per_seed
        med = [r["preset"]["median"] for r in per_seed]
        ref = [r["paper"]["median"] for r in per_seed]
        rel = ", ".join(f"{100 * r['int8']['rel_to_fp32']:+.1f} %" for r in per_seed)
        print(
            f"{name}: test median MAE per seed {', '.join(f'{m:.4f}' for m in med)} -> {mean_sd(med)}; "
            f"paper-size (quick) at the same instants {mean_sd(ref)}, "
            f"ratio {ratio(per_seed, 'preset'):.3f}; int8 C vs fp32 {rel}; "
            f"control {mean_sd([r['control']['median'] for r in per_seed])}",
            flush=True,
        )
    command = "python benchmarks/bench_embedded_seeds.py --seeds " + " ".join(map(str, args.seeds))
    if args.results is not None:
        args.results.mkdir(parents=True, exist_ok=True)
        (args.results / "seeds.json").write_text(
            json.dumps({"command": command, "rows": rows, "verdicts": verdicts(rows)}, indent=2) + "\n"
        )
        (args.results / "seeds.md").write_text(table(rows, args.seeds) + f"\n`{command} --results {args.results}`\n")
    lines = verdicts(rows)
    print("\n".join(lines))
    print("command: " + command + (f" --results {args.results}" if args.results else ""))
    return 0 if all(line.startswith("meets") for line in lines) else 1


if __name__ == "__main__":
    sys.exit(main())
