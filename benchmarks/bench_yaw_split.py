"""The split-cycle yaw channel over training seeds: the pair's yaw turn, hover and roll step flown by
the learned policy with split-cycle force windows against the same model on symmetric strokes, the
quasi-steady inversion and the lookup table (both symmetric: the pair cannot yaw with them).

For each seed the yaw channel's MCU model (``configs/bench-air-split-seq2seq-asl-embedded.toml``,
quick preset) is trained and exported (``flapinv-export --int8``); then each scenario is flown
(pair, plant seed 0, 5 % wing spread) by the learned policy on the model's own answer (amplitude and
δ decoded by the stroke formula) — PyTorch model through onnxruntime, and the exported int8 ONNX
model — with the split-cycle channel, by the config's under-trained control (``flapinv train
--control``) the same way, by the PyTorch model calibrated on the plant's sweep (labelled), by the
PyTorch model without the channel (``--no-split-cycle``), once by each baseline, and once by a
split-cycle lookup table: the sweep itself interpolated in (lift, δ) and flying the allocated δ
(:class:`SweepTable`, an oracle of the same templates the learned policy is asked about, to tell the
model's share of the yaw tracking from the plant's). Prints and writes mean ± sample standard
deviation over seeds of the attitude RMS per axis and of the per-axis wrench error in physical units
(the wrench tracking error of ``flapinv simulate`` is normalised by each chain's own axis scales,
which differ once yaw is actuated), a JSON, and two figures. Finished runs are reused.

    python benchmarks/bench_yaw_split.py [--seeds 3407 1 2] [--out out/yaw-seeds]
        [--results benchmarks/results/controller/yaw]
"""

from __future__ import annotations

import json
import math
import statistics
import time
from pathlib import Path

from seeded_runs import seeded_export, seeded_run, seeds_parser

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "bench-air-split-seq2seq-asl-embedded.toml"
SCENARIOS = ("yaw-turn", "hover", "step-roll")
LEARNED = {
    "learned, split-cycle": ("run", "learned", True),
    "learned int8, split-cycle": ("int8", "learned", True),
    "control, split-cycle": ("control", "learned", True),
    "sweep-calibrated, split-cycle": ("run", "learned-calibrated", True),
    "learned, symmetric": ("run", "learned", False),
}
"""Rows flown by a model: its own answer (amplitude and δ decoded by the stroke formula; PyTorch and
the int8 ONNX model), the under-trained control's own answer, the answer calibrated on the plant's
sweep (amplitude per sweep column and the δ decoder fitted on its templates), and the own answer on
symmetric strokes."""
BASELINES = ("qs-inversion", "lookup")
ORACLE = "split-cycle table (sweep oracle)"


class SweepTable:
    """A split-cycle lookup table: per wing, the split sweep's own amplitude for (lift, δ)
    (bilinear over the two bracketing columns) and the allocated δ clipped to ±MAX_SPLIT — what a
    table in both parameters would fly from the templates the learned policy is asked about."""

    name = "split-cycle table"

    def __init__(self, sweep) -> None:
        self.sweep = sweep

    def command(self, lifts, offsets, t_beat, splits=None):
        import numpy as np

        from flapinv.controller.commands import StrokeCommand
        from flapinv.controller.split_cycle import MAX_SPLIT

        splits = np.clip(np.zeros(len(lifts)) if splits is None else np.asarray(splits), -MAX_SPLIT, MAX_SPLIT)
        amps = [self.sweep.amplitude_for_lift(lift, split) for lift, split in zip(lifts, splits, strict=True)]
        n = len(lifts)
        k = np.full(n, self.sweep.symmetric.bw_k)
        strokes = np.stack([np.asarray(amps), k, np.asarray(offsets), splits], axis=1)
        return StrokeCommand(strokes=strokes, t_beat=t_beat, fallback=np.zeros(n, bool), clipped=np.zeros(n, bool))


def fly(model, scenario: str, controller: str, split_cycle: bool = True, oracle: bool = False) -> dict:
    """One pair flight's figures: attitude RMS (deg), per-axis wrench RMS error (N, N·m), the
    split-cycle figures of the policy and the yaw trace (``oracle``: the learned chain flown by
    :class:`SweepTable`)."""
    import dataclasses

    import numpy as np

    from flapinv.controller.chain import LEARNED as LEARNED_CONTROLLERS
    from flapinv.controller.sim.characterize import swept_chain
    from flapinv.controller.sim.simulate import SimOptions, run

    opts = SimOptions(scenario=scenario, controller=controller, vehicle="pair", split_cycle=split_cycle)
    chain = None
    if oracle:
        chain = swept_chain("pair", "learned", model)
        chain = dataclasses.replace(chain, policy=SweepTable(chain.split))
    res = run(opts, model if controller in LEARNED_CONTROLLERS else None, chain=chain)
    m = res.metrics
    return {
        "attitude_rms_deg": m["attitude"]["rms_deg"],
        "wingbeat_mean_rms_deg": m["attitude"]["wingbeat_mean_rms_deg"],
        "angle_rms_deg": m["attitude"]["angle_rms_deg"],
        "wrench_rms_error": {k: v["rms_error"] for k, v in m["wrench"]["axes"].items()},
        "tracking_error": m["wrench"]["tracking_error"],
        "split_cycle": m["policy"].get("split_cycle"),
        "trace": {
            "t": [float(v) for v in res.series["t"][::4]],
            "yaw_deg": [float(v) for v in np.degrees(res.series["euler"][::4, 2])],
            "beat_t": [float(v) for v in res.beats["t"] - 0.5 / res.metrics["flap_hz"]],
            "beat_yaw_deg": [float(v) for v in np.degrees(res.beats["euler"][:, 2])],
        },
    }


def split_effect(splits: tuple[float, ...] = (0.1, 0.2, 0.3)) -> list[str]:
    """The plant's answer to a split on the nominal pair at the hover amplitude, both wings at the
    same (Φ, K) and opposite δ (wing 0 +δ, wing 1 −δ), wingbeat 4 of a clamped start: mean lift of
    the pair and its yaw torque, against the symmetric stroke."""
    import numpy as np

    from flapinv.controller.sim.characterize import swept_chain
    from flapinv.controller.sim.plant import Plant, make_context, stroke_input

    chain = swept_chain("pair", "lookup")
    vehicle = chain.vehicle
    amp = chain.characterization.amplitude_for_lift(vehicle.weight / 2)
    plant = Plant(vehicle, compile=False)
    ctx = make_context(0.0, clamp=True, ramp_start=0.0, ramp_duration=1.0 / vehicle.flap_hz)

    def wrench(delta: float):
        cmd = np.array([[amp, vehicle.bw_k, 0.0, delta], [amp, vehicle.bw_k, 0.0, -delta]])
        roll = plant.rollout(plant.initial_state(), stroke_input(cmd, cmd), ctx, 4)
        return roll.body_wrench[-plant.steps_per_beat :].mean(axis=0)

    base = wrench(0.0)
    lines = [
        f"Plant, nominal pair at the hover amplitude Φ = {np.degrees(amp):.2f}° (K {vehicle.bw_k:g}, "
        f"{vehicle.flap_hz:g} Hz), wing 0 at +δ and wing 1 at −δ, wingbeat-mean of the 4th wingbeat:",
        "",
        "| δ | lift [mN] | lift change | yaw torque [µN·m] | steady yaw rate [°/s] |",
        "|---|---|---|---|---|",
        f"| 0 | {1e3 * base[2]:.4f} | — | {1e6 * base[5]:.3f} | 0 |",
    ]
    for d in splits:
        w = wrench(d)
        rate = np.degrees(w[5] / vehicle.rate_damping[2])
        lines.append(
            f"| {d:g} | {1e3 * w[2]:.4f} | {100 * (w[2] / base[2] - 1):+.2f} % | {1e6 * w[5]:.3f} | {rate:.1f} |"
        )
    lines += ["", "Steady yaw rate: yaw torque / the pair's yaw rate damping (constant amplitude, so lift drops)."]
    return lines


def without_traces(rows: dict) -> dict:
    """``rows`` without the flights' yaw traces (they are in yaw-turn.png; the JSON keeps the figures)."""

    def strip(run: dict) -> dict:
        return {k: v for k, v in run.items() if k != "trace"}

    return {
        scenario: {name: [strip(x) for x in v] if isinstance(v, list) else strip(v) for name, v in r.items()}
        for scenario, r in rows.items()
    }


def control_line(row: dict) -> str:
    """The yaw turn's control / learned yaw RMS and whether the model is in the loop."""
    from flapinv.train.control import in_the_loop

    learned, control = (spread([x["attitude_rms_deg"]["yaw"] for x in row[n]])[0] for n in LEARNED_VS_CONTROL)
    ratio, verdict = in_the_loop(learned, control)
    return (
        f"Yaw turn: the control (1 epoch on 1/256 of the windows) flies at {control:.2f}° yaw RMS, ×{ratio:.1f} the "
        f"learned policy's {learned:.2f}° ({verdict})."
    )


LEARNED_VS_CONTROL = ("learned, split-cycle", "control, split-cycle")


def spread(values: list[float]) -> tuple[float, float]:
    return statistics.mean(values), (statistics.stdev(values) if len(values) > 1 else 0.0)


def cell(runs: list[dict], get) -> str:
    mean, sd = spread([get(r) for r in runs])
    return f"{mean:.2f} ± {sd:.2f}" if len(runs) > 1 else f"{mean:.2f}"


def table(rows: dict, seeds: list[int]) -> list[str]:
    lines = [
        "| scenario | controller | yaw RMS [°] | wingbeat-mean yaw RMS [°] | roll RMS [°] | pitch RMS [°] "
        "| attitude angle RMS [°] | yaw torque error [µN·m] | thrust error [mN] | flown δ RMS |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario, r in rows.items():
        for name in (*BASELINES, *LEARNED, ORACLE):
            runs = r[name] if name in LEARNED else [r[name]]
            split = runs[0]["split_cycle"]
            lines.append(
                f"| {scenario} | {name} | {cell(runs, lambda x: x['attitude_rms_deg']['yaw'])} | "
                + f"{cell(runs, lambda x: x['wingbeat_mean_rms_deg']['yaw'])} | "
                + " | ".join(cell(runs, lambda x, a=a: x["attitude_rms_deg"][a]) for a in ("roll", "pitch"))
                + f" | {cell(runs, lambda x: x['angle_rms_deg'])}"
                + f" | {cell(runs, lambda x: 1e6 * x['wrench_rms_error']['yaw'])}"
                + f" | {cell(runs, lambda x: 1e3 * x['wrench_rms_error']['thrust'])}"
                + f" | {cell(runs, lambda x: x['split_cycle']['flown_rms']) if split else '0'} |"
            )
    lines += [
        "",
        f"Learned rows: mean ± sample standard deviation over training seeds {', '.join(map(str, seeds))}; "
        f"the baselines do not depend on the seed; the {ORACLE} row uses the sweep of seed {seeds[0]}'s chain "
        "(the sweep depends only on the training ranges, the same for every seed).",
    ]
    return lines


def figures(rows: dict, seeds: list[int], folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from flapinv.controller.sim.scenarios import scenario_by_name

    r = rows["yaw-turn"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [3, 2]})
    t = np.linspace(0.0, 2.5, 501)
    ref = [math.degrees(scenario_by_name("yaw-turn").setpoint(v).euler[2]) for v in t]
    for ax in axes:
        ax.plot(t, ref, "k--", label="reference")
    ax = axes[0]
    for name in (*BASELINES, ORACLE):
        ax.plot(r[name]["trace"]["beat_t"], r[name]["trace"]["beat_yaw_deg"], lw=1.6, label=name)
    for name in LEARNED:
        for i, run in enumerate(r[name]):
            style = ":" if "int8" in name else "-"
            ax.plot(run["trace"]["beat_t"], run["trace"]["beat_yaw_deg"], style, lw=0.9, label=name if i == 0 else None)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("wingbeat-mean yaw (deg)")
    ax.set_title(f"pair yaw turn at 30°/s (learned: seeds {', '.join(map(str, seeds))})")
    ax.legend(fontsize=7)
    ax = axes[1]
    for name, run in (("lookup", r["lookup"]), (f"learned, split-cycle (seed {seeds[0]})", r[next(iter(LEARNED))][0])):
        ax.plot(run["trace"]["t"], run["trace"]["yaw_deg"], lw=0.9, label=name)
    ax.set_xlim(1.0, 1.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("yaw (deg)")
    ax.set_title("within the wingbeat: the split stroke's yaw ripple")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(folder / "yaw-turn.png", dpi=110)
    plt.close(fig)

    names = [*BASELINES, *LEARNED, ORACLE]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    width = 0.8 / len(names)
    for ax, key, label in ((axes[0], "yaw", "yaw RMS (deg)"), (axes[1], None, "attitude angle RMS (deg)")):
        for j, name in enumerate(names):
            vals = []
            for scenario in rows:
                runs = rows[scenario][name] if name in LEARNED else [rows[scenario][name]]
                vals.append(spread([x["attitude_rms_deg"][key] if key else x["angle_rms_deg"] for x in runs]))
            ax.bar(
                np.arange(len(rows)) + j * width,
                [v[0] for v in vals],
                width,
                yerr=[v[1] for v in vals],
                label=name,
                capsize=2,
            )
        ax.set_xticks(np.arange(len(rows)) + 0.4 - width / 2, list(rows))
        ax.set_ylabel(label)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(folder / "seeds.png", dpi=110)
    plt.close(fig)


def main() -> int:
    ap = seeds_parser(__doc__.splitlines()[0], "out/yaw-seeds")
    ap.add_argument("--config", type=Path, default=CONFIG)
    args = ap.parse_args()
    import torch

    from flapinv.controller.inverse import open_model

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    models = {}
    for seed in args.seeds:
        run = seeded_run(args.config, seed, args.out)
        models[seed] = {
            "run": open_model(run),
            "int8": open_model(seeded_export(run, args.config, seed, args.out)),
            "control": open_model(seeded_run(args.config, seed, args.out, control=True)),
        }
        for m in models[seed].values():
            m.load()
        print(f"seed {seed}: {run}", flush=True)
    rows: dict = {}
    for scenario in SCENARIOS:
        r: dict = {b: fly(None, scenario, b) for b in BASELINES}
        for name, (kind, controller, split) in LEARNED.items():
            r[name] = [fly(models[s][kind], scenario, controller, split) for s in args.seeds]
        r[ORACLE] = fly(models[args.seeds[0]]["run"], scenario, "learned", oracle=True)
        rows[scenario] = r
        print(
            f"{scenario}: yaw RMS "
            + ", ".join(
                f"{n} {spread([x['attitude_rms_deg']['yaw'] for x in (r[n] if n in LEARNED else [r[n]])])[0]:.2f}°"
                for n in (*BASELINES, *LEARNED, ORACLE)
            ),
            flush=True,
        )
    command = "python benchmarks/bench_yaw_split.py --seeds " + " ".join(map(str, args.seeds))
    if args.config != CONFIG:
        command += f" --config {args.config}"
    if args.results is not None:
        command += f" --results {args.results}"
    text = "\n".join(
        [
            f"# Split-cycle yaw channel over {len(args.seeds)} training seeds (`{args.config.name}`, quick preset)",
            "",
            f"Command: `{command}` ({time.perf_counter() - t0:.0f} s on this machine). Pair vehicle, plant seed 0, "
            "5 % wing spread.",
            "",
            *table(rows, args.seeds),
            "",
            control_line(rows["yaw-turn"]),
            "",
            *split_effect(),
        ]
    )
    print(text)
    for folder in filter(None, (args.out, args.results)):
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "seeds.md").write_text(text + "\n")
        record = {"command": command, "rows": without_traces(rows)}
        (folder / "seeds.json").write_text(json.dumps(record, indent=2) + "\n")
        figures(rows, args.seeds, folder)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
