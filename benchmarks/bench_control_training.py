"""Control-grade training of the controller's inverse model: each training idea, scored by what the
vehicle flies on the model's own answer.

Every variant is the controller's MCU preset (``configs/bench-air-control-seq2seq-asl-embedded.toml``,
quick preset) with some fields changed (:data:`VARIANTS`); each is trained (``flapinv train``),
evaluated with the force round trip (``flapinv evaluate --round-trip``) and then scored by

- the paper's metric, the test median MAE over the three angles (rad);
- the force round trip's force error (share of the wingbeat-mean force);
- the model's raw amplitude answer on the pair's 17 steady templates: the line Φ̂ ≈ slope·Φ +
  intercept and its RMS error (deg) — 1 and 0 for a model that answers the true amplitude;
- the pair's hover flown on the model's own answer (plant seed 0, 5 % wing spread): wrench tracking
  error and attitude RMS, against the lookup table and the quasi-steady inversion in the same run.

The ``control`` variant is the under-trained control every closed-loop benchmark flies
(:mod:`flapinv.train.control`); ``no-drift`` trains on a copy of bench-air-control whose load cells
do not drift (a diagnostic of what drift costs, not a recipe: a real rig drifts). The config's
front end removes each window's mean (``model_args.decimation.remove_mean``); only the
:data:`WINDOW_MEAN` variants keep that, the others see the window's level as when they were
measured. Finished runs
are reused when their recorded config is the variant's. Prints and writes a Markdown table and JSON.

    python benchmarks/bench_control_training.py [--variants NAME ...] [--seeds 3407 1 2]
        [--out out/control-training] [--results benchmarks/results/controller/training]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from pathlib import Path

from seeded_runs import flapinv

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "bench-air-control-seq2seq-asl-embedded.toml"
QUICK = {
    "stride": 32,
    "eval_stride": 16,
    "batch_size": 64,
    "learning_rate": 0.003,
    "n_epochs": 10,
    "patience": 5,
    "ema_decay": 0.0,
}
"""The quick preset the config had before this benchmark (the baseline's budget, no weight average)."""
LIGHT = {"elevation_loss_weight": 0.1, "pitch_loss_weight": 0.1}
VARIANTS: dict[str, dict] = {
    "baseline": dict(QUICK, elevation_loss_weight=1.0, pitch_loss_weight=1.0),
    "control": dict(QUICK, elevation_loss_weight=1.0, pitch_loss_weight=1.0),
    "stroke only": dict(QUICK, elevation_loss_weight=0.0, pitch_loss_weight=0.0),
    "θ, ψ weight 0.03": dict(QUICK, elevation_loss_weight=0.03, pitch_loss_weight=0.03),
    "θ, ψ weight 0.1": dict(QUICK, **LIGHT),
    "θ, ψ weight 0.1, 4× windows": dict(QUICK, **LIGHT, stride=8),
    "θ, ψ weight 0.1, 8× windows": dict(QUICK, **LIGHT, stride=4),
    "θ, ψ weight 0.1, 4× windows, EMA 0.999": dict(QUICK, **LIGHT, stride=8, ema_decay=0.999),
    "θ, ψ weight 0.03, 4× windows": dict(QUICK, elevation_loss_weight=0.03, pitch_loss_weight=0.03, stride=8),
    "θ, ψ weight 0.03, no load-cell drift": dict(QUICK, elevation_loss_weight=0.03, pitch_loss_weight=0.03),
    "θ, ψ weight 0.1, 4× windows, window mean removed": dict(QUICK, **LIGHT, stride=8),
    "θ, ψ weight 0.03, 4× windows, window mean removed": dict(
        QUICK, elevation_loss_weight=0.03, pitch_loss_weight=0.03, stride=8
    ),
    "θ, ψ weight 0.1, 4× windows, window mean removed, EMA 0.999": dict(QUICK, **LIGHT, stride=8, ema_decay=0.999),
    "θ, ψ weight 0.1, window mean removed, 480 events, stride 32": dict(QUICK, **LIGHT),
    "θ, ψ weight 0.1, window mean removed, 1,920 events, stride 128": dict(QUICK, **LIGHT, stride=128),
    "θ, ψ weight 0.1, window mean removed, 480 events, stride 32, EMA 0.999": dict(QUICK, **LIGHT, ema_decay=0.999),
}
WINDOW_MEAN = tuple(name for name in VARIANTS if "window mean removed" in name)
"""The variants with the config's front end, which removes each window's mean
(``model_args.decimation.remove_mean``); the others see the window's level, as they were measured."""
DATASETS: dict[str, tuple[str, dict]] = {
    "θ, ψ weight 0.03, no load-cell drift": ("no-drift", {"drift": (0.0, 0.0), "tare_error": False}),
    "θ, ψ weight 0.1, window mean removed, 480 events, stride 32": ("480-events", {"n_events": 480}),
    "θ, ψ weight 0.1, window mean removed, 1,920 events, stride 128": ("1920-events", {"n_events": 1920}),
    "θ, ψ weight 0.1, window mean removed, 480 events, stride 32, EMA 0.999": ("480-events", {"n_events": 480}),
}
"""Variants trained on a changed copy of bench-air-control: (file suffix, rig fields replaced)."""
CONTROL = "control"
"""The baseline's budget through :func:`flapinv.train.control.control_config`, as every closed-loop
benchmark makes its control."""


def slug(name: str) -> str:
    """An ASCII folder name for variant ``name``."""
    name = name.lower().replace("θ", "theta").replace("ψ", "psi").replace("×", "x")
    out = "".join(c if c.isascii() and c.isalnum() else "-" for c in name)
    while "--" in out:
        out = out.replace("--", "-")
    return out.strip("-")


def variant_dataset(out: Path, suffix: str, fields: dict) -> Path:
    """bench-air-control with the rig ``fields`` replaced (everything else, the seed included, kept)."""
    path = out / f"bench-air-control-{suffix}.npz"
    if not path.exists():
        from flapinv.data.npz_format import save_dataset
        from flapinv.sim import bench_air

        cfg = dataclasses.replace(bench_air.control_config(), **fields)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_dataset(bench_air.build(cfg, seed=3407, name=bench_air.CONTROL_NAME), path)
    return path


def variant_run(name: str, seed: int, out: Path) -> Path:
    """Train (unless finished with the same config, :func:`flapinv.studies.runs.ensure_trained`) and
    evaluate variant ``name`` with ``seed``."""
    from flapinv.data.sources import open_dataset
    from flapinv.studies.runs import ensure_trained
    from flapinv.train.config import config_from_dict, read_toml
    from flapinv.train.control import control_config

    raw = read_toml(CONFIG)
    raw.pop("presets", None)
    raw.update(VARIANTS[name], seed=seed)
    if name not in WINDOW_MEAN:
        raw["model_args"]["decimation"].pop("remove_mean")
    if name in DATASETS:
        raw["dataset"] = str(variant_dataset(out, *DATASETS[name]))
    cfg = config_from_dict(raw)
    if name == CONTROL:
        cfg = control_config(cfg)
    run = out / f"{slug(name)}-s{seed}"
    ensure_trained(cfg, open_dataset(cfg.dataset, seed=cfg.data_seed), run)
    result = run / "eval" / "test.json"
    if not result.exists() or "round_trip" not in json.loads(result.read_text()):
        flapinv("evaluate", str(run), "--round-trip")
    return run


def score(run: Path) -> dict:
    """The figures of one trained variant (see the module docstring)."""
    import numpy as np

    from flapinv.controller.inverse import open_model
    from flapinv.controller.sim.characterize import swept_chain
    from flapinv.controller.sim.simulate import SimOptions
    from flapinv.controller.sim.simulate import run as simulate

    ev = json.loads((run / "eval" / "test.json").read_text())
    model = open_model(run)
    model.load()
    cal = swept_chain("pair", "learned-calibrated", model).policy.calibration
    truth, raw = np.degrees(cal.truth), np.degrees(cal.predicted)
    slope, intercept = np.polyfit(truth, raw, 1)
    m = simulate(SimOptions(scenario="hover", controller="learned"), model).metrics
    return {
        "mae_median": ev["mae_median"],
        "force_error": ev["round_trip"]["force_error_rel"]["mean"],
        "slope": float(slope),
        "intercept_deg": float(intercept),
        "amplitude_rms_deg": float(np.sqrt(np.mean((raw - truth) ** 2))),
        "hover_wrench": m["wrench"]["tracking_error"],
        "hover_attitude_deg": m["attitude"]["angle_rms_deg"],
    }


def baselines() -> dict:
    from flapinv.controller.sim.simulate import SimOptions
    from flapinv.controller.sim.simulate import run as simulate

    out = {}
    for name in ("lookup", "qs-inversion"):
        m = simulate(SimOptions(scenario="hover", controller=name)).metrics
        out[name] = (m["wrench"]["tracking_error"], m["attitude"]["angle_rms_deg"])
    return out


def cell(values: list[float], spec: str) -> str:
    if len(values) == 1:
        return format(values[0], spec)
    return f"{format(statistics.mean(values), spec)} ± {format(statistics.stdev(values), spec)}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS), metavar="NAME")
    ap.add_argument("--seeds", type=int, nargs="+", default=[3407])
    ap.add_argument("--three-seeds", nargs="*", default=[], metavar="NAME", help="variants also run on seeds 1, 2")
    ap.add_argument("--out", type=Path, default=Path("out/control-training"))
    ap.add_argument("--results", type=Path, default=None)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    rows = {}
    for name in args.variants:
        seeds = sorted(set(args.seeds) | ({3407, 1, 2} if name in args.three_seeds else set()), key=[3407, 1, 2].index)
        rows[name] = {seed: score(variant_run(name, seed, args.out)) for seed in seeds}
        first = rows[name][seeds[0]]
        print(f"{name}: hover {first['hover_wrench']:.4f} / {first['hover_attitude_deg']:.2f}° (seed {seeds[0]})")
    base = baselines()
    command = "python benchmarks/bench_control_training.py"
    if args.three_seeds:
        command += " --three-seeds " + " ".join(f"'{n}'" for n in args.three_seeds)
    if args.results is not None:
        command += f" --results {args.results}"
    lines = [
        "# Control-grade training of the controller's inverse model",
        "",
        f"Command: `{command}` ({time.perf_counter() - t0:.0f} s on this machine, finished runs reused).",
        "",
        "| variant | seeds | test median MAE [rad] | round-trip force error | raw answer Φ̂ ≈ a·Φ + b: a / b [°] "
        "| its RMS error [°] | pair hover, own answer: wrench error / attitude RMS |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, by_seed in rows.items():
        r = list(by_seed.values())

        def col(key: str, r: list[dict] = r) -> list[float]:
            return [x[key] for x in r]

        lines.append(
            f"| {name} | {', '.join(map(str, by_seed))} | {cell(col('mae_median'), '.4f')} | "
            f"{cell([100 * v for v in col('force_error')], '.0f')} % | {cell(col('slope'), '.2f')} / "
            f"{cell(col('intercept_deg'), '.1f')} | {cell(col('amplitude_rms_deg'), '.2f')} | "
            f"{cell(col('hover_wrench'), '.4f')} / {cell(col('hover_attitude_deg'), '.2f')}° |"
        )
    lines += [
        "",
        f"Same run: lookup table {base['lookup'][0]:.4f} / {base['lookup'][1]:.2f}°, quasi-steady inversion "
        f"{base['qs-inversion'][0]:.4f} / {base['qs-inversion'][1]:.2f}°. Cells: one seed, or mean ± sample "
        "standard deviation over seeds 3407, 1, 2. Variants: the config with the fields of "
        "`VARIANTS` in `benchmarks/bench_control_training.py` (quick budget: stride 32, 10 epochs; "
        "'4× windows' = stride 8).",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.results is not None:
        args.results.mkdir(parents=True, exist_ok=True)
        (args.results / "README.md").write_text(text)
        record = {"command": command, "variants": VARIANTS, "rows": rows, "baselines": base}
        (args.results / "results.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
