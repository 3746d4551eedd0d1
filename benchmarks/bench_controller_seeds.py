"""The learned controller over training seeds against the quasi-steady inversion and the lookup table.

For each seed the controller's model (default: the MCU preset on bench-air-control,
``configs/bench-air-control-seq2seq-asl-embedded.toml``, quick preset) is trained, evaluated with
the force round trip (``flapinv evaluate --round-trip``) and exported (``flapinv-export --int8``);
then every (vehicle, scenario) is flown in closed loop by the learned policy on the model's own
answer (nothing fitted on the plant's sweep) — the PyTorch model (run through onnxruntime after an
in-memory export checked against PyTorch), the exported int8 ONNX model and the C int8 kernel's
arithmetic (``export/golden.py``, bit-identical to the exported C; rebuilt from the run as the
export builds it) — by the config's under-trained control (``flapinv train --control``: 1 epoch on
1/256 of the windows) the same way, by the PyTorch model calibrated on the plant's steady templates
(a separate, labelled column), and
once by each baseline (they do not depend on the seed). Prints and writes mean ± spread (sample
standard deviation) over seeds with the done-criteria verdicts of each row, the control/learned ratio
("model not in the loop" below ×2), per-seed numbers, a
JSON and a figure. Finished runs and exports are reused.

    python benchmarks/bench_controller_seeds.py [--seeds 3407 1 2] [--out out/controller-seeds]
        [--results benchmarks/results/controller]
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

from seeded_runs import flapinv, seeded_export, seeded_run, seeds_parser

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "bench-air-control-seq2seq-asl-embedded.toml"
SCENARIOS = ("hover", "step-roll", "step-pitch", "gust")
VEHICLES = ("pair", "quad")
LEARNED = {
    "learned": ("run", "learned"),
    "learned int8": ("int8", "learned"),
    "learned C int8": ("c_int8", "learned"),
    "control": ("control", "learned"),
    "sweep-calibrated": ("run", "learned-calibrated"),
}
"""Columns: the model's own answer (PyTorch, ONNX int8, the C int8 kernel's arithmetic), the
under-trained control's own answer, and the PyTorch model's answer calibrated on the plant's sweep."""
CRITERION = ("learned", "learned int8", "learned C int8")
"""The columns the done criterion (≤ QS inversion and ≤ 1.5× table) is checked on."""


def c_int8_model(run: Path, export: Path):
    """The C int8 kernel of ``run`` as a controller model: the integer model rebuilt exactly as
    ``flapinv-export --int8`` builds it (same calibration windows), run by the golden model."""
    import numpy as np

    from flapinv.controller.inverse import OnnxInverse
    from flapinv.export.deploy_model import capture_taps, deploy
    from flapinv.export.frontend import model_windows
    from flapinv.export.golden import run_int8
    from flapinv.export.int8_model import build_int_model
    from flapinv.export.pipeline import DEFAULT_CALIBRATION, DEFAULT_METHOD
    from flapinv.export.source import load_source, open_source_dataset
    from flapinv.export.windows import calibration_windows

    src = load_source(run)
    calib = calibration_windows(
        src.cfg, open_source_dataset(src, None), src.data["split"]["train"], DEFAULT_CALIBRATION
    )
    deployed = deploy(src.model, src.features_normalizer, src.targets_normalizer)
    int_model = build_int_model(deployed, capture_taps(deployed, calib.x), DEFAULT_METHOD)

    class CInt8(OnnxInverse):
        def load(self) -> None:
            pass

        def predict(self, windows, keys=None):
            x = np.ascontiguousarray(windows[:, ::-1, :] if self._reverse else windows, dtype=np.float32)
            return run_int8(int_model, model_windows(deployed, x, self._reverse))[:, 0, :].astype(np.float64)

    return CInt8(export / "model_int8.onnx")


def prepared(config: Path, seed: int, out: Path) -> tuple[Path, Path]:
    """Run directory and int8 ONNX file of ``config`` trained with ``seed`` (made unless there)."""
    run = seeded_run(config, seed, out)
    result = run / "eval" / "test.json"
    if not result.exists() or "round_trip" not in json.loads(result.read_text()):
        flapinv("evaluate", str(run), "--round-trip")
    return run, seeded_export(run, config, seed, out)


def fly(model, vehicle: str, scenario: str, controller: str) -> dict:
    from flapinv.controller.chain import LEARNED as LEARNED_CONTROLLERS
    from flapinv.controller.sim.simulate import SimOptions, run

    m = run(
        SimOptions(scenario=scenario, controller=controller, vehicle=vehicle, seed=0, wing_spread=0.05),
        model if controller in LEARNED_CONTROLLERS else None,
    ).metrics
    return {"wrench": m["wrench"]["tracking_error"], "attitude": m["attitude"]["angle_rms_deg"]}


def loop_verdict(row: dict) -> tuple[float, str]:
    """Mean control / mean learned wrench error of a row and whether the model is in the loop."""
    from flapinv.train.control import in_the_loop

    trained = spread([s["learned"]["wrench"] for s in row["seeds"]])[0]
    return in_the_loop(trained, spread([s["control"]["wrench"] for s in row["seeds"]])[0])


def spread(values: list[float]) -> tuple[float, float]:
    return statistics.mean(values), (statistics.stdev(values) if len(values) > 1 else 0.0)


def table(rows: dict, seeds: list[int]) -> list[str]:
    lines = [
        "| vehicle | scenario | QS inversion | lookup table | "
        + " | ".join(LEARNED)
        + " | ≤ QS and ≤ 1.5× table (both metrics) | control / learned wrench error |",
        "|---|---|---|---|" + "---|" * (len(LEARNED) + 2),
    ]
    for key, r in rows.items():
        vehicle, scenario = key.split("/")
        cells = [f"{r[b]['wrench']:.3f} / {r[b]['attitude']:.2f}°" for b in ("qs-inversion", "lookup")]
        verdicts = []
        for name in LEARNED:
            w, a = (spread([s[name][k] for s in r["seeds"]]) for k in ("wrench", "attitude"))
            cells.append(f"{w[0]:.3f} ± {w[1]:.3f} / {a[0]:.2f} ± {a[1]:.2f}°")
            ok = all(
                v[0] <= min(r["qs-inversion"][k], 1.5 * r["lookup"][k]) for v, k in ((w, "wrench"), (a, "attitude"))
            )
            if name in CRITERION or name == "sweep-calibrated":
                verdicts.append(f"{name}: {'yes' if ok else 'no'}")
        ratio, verdict = loop_verdict(r)
        lines.append(
            f"| {vehicle} | {scenario} | "
            + " | ".join(cells)
            + " | "
            + ", ".join(verdicts)
            + f" | ×{ratio:.1f} ({verdict}) |"
        )
    lines.append("")
    lines.append(
        "Each cell: wrench tracking error / attitude RMS; model columns mean ± sample standard deviation "
        f"over seeds {', '.join(map(str, seeds))}. learned: the model's own answer (nothing fitted on the "
        "plant's sweep); control: the same config trained 1 epoch on 1/256 of the windows, flown the same way; "
        "sweep-calibrated: the amplitude calibration fitted on the plant's templates (a correction, not the model)."
    )
    return lines


def figure(rows: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    keys = list(rows)
    names = ["qs-inversion", "lookup", *LEARNED]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, metric, label in (
        (axes[0], "wrench", "wrench tracking error (–)"),
        (axes[1], "attitude", "attitude RMS (deg)"),
    ):
        width = 0.8 / len(names)
        for j, name in enumerate(names):
            if name in LEARNED:
                vals = [spread([s[name][metric] for s in rows[k]["seeds"]]) for k in keys]
                mean, sd = [v[0] for v in vals], [v[1] for v in vals]
            else:
                mean, sd = [rows[k][name][metric] for k in keys], None
            ax.bar(np.arange(len(keys)) + j * width, mean, width, yerr=sd, label=name, capsize=2)
        ax.set_xticks(np.arange(len(keys)) + 0.4 - width / 2, keys, rotation=30, ha="right")
        ax.set_ylabel(label)
        ax.set_yscale("log" if metric == "wrench" else "linear")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = seeds_parser(__doc__.splitlines()[0], "out/controller-seeds")
    ap.add_argument("--config", type=Path, default=CONFIG)
    args = ap.parse_args()
    import torch

    from flapinv.controller.inverse import open_model

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    models, evals = {}, {}
    for seed in args.seeds:
        run, int8 = prepared(args.config, seed, args.out)
        control = seeded_run(args.config, seed, args.out, control=True)
        models[seed] = {
            "run": open_model(run),
            "int8": open_model(int8),
            "c_int8": c_int8_model(run, int8.parent),
            "control": open_model(control),
        }
        for m in models[seed].values():
            m.load()
        ev = json.loads((run / "eval" / "test.json").read_text())
        evals[seed] = {"mae_median": ev["mae_median"], "round_trip": ev.get("round_trip")}
        print(f"seed {seed}: test median MAE {ev['mae_median']:.4f} rad", flush=True)
    rows: dict = {}
    for vehicle in VEHICLES:
        for scenario in SCENARIOS:
            r = {b: fly(None, vehicle, scenario, b) for b in ("qs-inversion", "lookup")}
            r["seeds"] = []
            for seed in args.seeds:
                r["seeds"].append(
                    {
                        name: fly(models[seed][kind], vehicle, scenario, controller)
                        for name, (kind, controller) in LEARNED.items()
                    }
                )
            rows[f"{vehicle}/{scenario}"] = r
            print(
                f"{vehicle}/{scenario}: "
                + ", ".join(f"{n} {spread([s[n]['wrench'] for s in r['seeds']])[0]:.3f}" for n in LEARNED)
                + f"; qs {r['qs-inversion']['wrench']:.3f}, table {r['lookup']['wrench']:.3f}",
                flush=True,
            )
    command = "python benchmarks/bench_controller_seeds.py --seeds " + " ".join(map(str, args.seeds))
    if args.config != CONFIG:
        command += f" --config {args.config} --out {args.out}"
    if args.results is not None:
        command += f" --results {args.results}"
    hover = [s["learned"]["wrench"] for s in rows["pair/hover"]["seeds"]]
    m, sd = spread(hover)
    lines = [
        f"# Learned controller over {len(args.seeds)} training seeds (`{args.config.name}`, quick preset)",
        "",
        f"Command: `{command}` ({time.perf_counter() - t0:.0f} s on this machine).",
        "",
        *table(rows, args.seeds),
        "",
        f"Pair hover wrench error of the learned policy (the model's own answer): {m:.4f} ± {sd:.4f} "
        f"(spread {100 * sd / m:.1f} % of the mean); the control's is ×{loop_verdict(rows['pair/hover'])[0]:.1f} "
        f"({loop_verdict(rows['pair/hover'])[1]}).",
        "",
        "| seed | test median MAE [rad] | round-trip lift error [mN] (mean over events) | force error | moment error |",
        "|---|---|---|---|---|",
    ]
    for seed, ev in evals.items():
        rt = ev["round_trip"] or {}
        lift = rt.get("lift_error_mN", {}).get("mean", float("nan"))
        lines.append(
            f"| {seed} | {ev['mae_median']:.4f} | {lift:.3f} | "
            f"{100 * rt.get('force_error_rel', {}).get('mean', float('nan')):.1f} % | "
            f"{100 * rt.get('moment_error_rel', {}).get('mean', float('nan')):.1f} % |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    for folder in filter(None, (args.out, args.results)):
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "seeds.md").write_text(text)
        (folder / "seeds.json").write_text(
            json.dumps({"command": command, "rows": rows, "evaluations": evals}, indent=2) + "\n"
        )
        figure(rows, folder / "seeds.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
