"""The stages of ``flapinv demo`` on the embedded default data, and where each writes.

data → train (quick Seq2Seq+ASL on bench-air) → evaluate → export (``flapinv-export --int8``) →
embedded (the embedded preset: train, evaluate, export — the model sized for a Cortex-M4F) →
firmware (its int8 C on emulated Cortex-M4F, budget verdict) → controller (the same MCU model
trained on the controller-grade bench-air-control data, evaluated with the force round trip,
flown in closed-loop hover and roll step) → yaw (the MCU model trained on bench-air-split flies the
pair's yaw turn with split-cycle strokes against the symmetric baselines) → hil (lockstep replay of
the step-roll fixture through the bridge, golden check) → report.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flapinv.demo.stages import Command, Stage
from flapinv.resources import CONFIGS, FIXTURES, package_dir
from flapinv.sim.registry import DATASET_NAMES as DATASETS

CONFIG = CONFIGS / "bench-air-seq2seq-asl.toml"
EMBEDDED_CONFIG = CONFIGS / "bench-air-seq2seq-asl-embedded.toml"
CONTROL_CONFIG = CONFIGS / "bench-air-control-seq2seq-asl-embedded.toml"
YAW_CONFIG = CONFIGS / "bench-air-split-seq2seq-asl-embedded.toml"
FIXTURE = FIXTURES / "step-roll"
SCENARIOS = ("hover", "step-roll")
FIRMWARE_TARGET = "cortex-m4"


@dataclass(frozen=True)
class Paths:
    """Every output location under ``out``."""

    out: Path

    @property
    def run(self) -> Path:
        return self.out / "runs" / "bench-air-seq2seq-asl-quick"

    @property
    def export(self) -> Path:
        return self.out / "exports" / "bench-air-seq2seq-asl-quick"

    @property
    def embedded_run(self) -> Path:
        return self.out / "runs" / "bench-air-seq2seq-asl-embedded-quick"

    @property
    def embedded_export(self) -> Path:
        return self.out / "exports" / "bench-air-seq2seq-asl-embedded-quick"

    @property
    def control_run(self) -> Path:
        return self.out / "runs" / "bench-air-control-seq2seq-asl-embedded-quick"

    @property
    def control_model(self) -> Path:
        """The controller config's under-trained control (:mod:`flapinv.train.control`)."""
        return self.out / "runs" / "bench-air-control-seq2seq-asl-embedded-quick-control"

    @property
    def sim_control(self) -> Path:
        return self.out / "sim-control"

    @property
    def yaw_control(self) -> Path:
        return self.out / "runs" / "bench-air-split-seq2seq-asl-embedded-quick-control"

    @property
    def yaw_sim_control(self) -> Path:
        return self.out / "sim-yaw-control"

    @property
    def yaw_run(self) -> Path:
        return self.out / "runs" / "bench-air-split-seq2seq-asl-embedded-quick"

    @property
    def yaw_sim(self) -> Path:
        return self.out / "sim-yaw"

    @property
    def data(self) -> Path:
        return self.out / "demo" / "data"

    @property
    def firmware(self) -> Path:
        return self.out / "firmware" / f"{FIRMWARE_TARGET}.json"

    @property
    def sim(self) -> Path:
        return self.out / "sim"

    @property
    def hil(self) -> Path:
        return self.out / "hil" / f"{FIXTURE.name}.json"

    @property
    def report(self) -> Path:
        return self.out / "report"


def _train(config: Path, run: Path, export: Path, data: str | None) -> tuple[Command, ...]:
    d = ("--data", data) if data else ()
    return (
        Command(("flapinv", "train", str(config), "--preset", "quick", "--out", str(run), *d), resumable=True),
        Command(("flapinv", "evaluate", str(run), *d)),
        Command(("flapinv-export", "--int8", str(run), "-o", str(export), "--force", *d)),
    )


def _common_instants(run: Path, other: Path, data: str | None) -> tuple[Command, ...]:
    """Evaluate each of two runs at the test instants both have a window for (other windows or lags)."""
    d = ("--data", data) if data else ()
    return (
        Command(("flapinv", "evaluate", str(other), "--common-with", str(run), *d)),
        Command(("flapinv", "evaluate", str(run), "--common-with", str(other), *d)),
    )


def _control(config: Path, run: Path, scenarios: str, out: Path) -> tuple[Command, Command]:
    """Train ``config``'s under-trained control into ``run`` and fly its own answer in ``scenarios``:
    what the learned row must be told apart from (:mod:`flapinv.train.control`)."""
    return (
        Command(("flapinv", "train", str(config), "--preset", "quick", "--control", "--out", str(run)), resumable=True),
        Command(
            ("flapinv", "simulate", "--scenario", scenarios, "--controller", "learned", "--model", str(run))
            + ("--no-plots", "--out", str(out))
        ),
    )


def stages(p: Paths, data: str | None = None) -> list[Stage]:
    """The demo's stages for outputs under ``p.out``; ``data`` (a recording in a supported format)
    replaces the simulated bench-air data for training, evaluation and export."""
    from flapinv.demo.report import write_report

    data_cmds = [Command(("flapinv", "data", "build", "all", "--no-progress"))]
    for ds in DATASETS:
        data_cmds.append(Command(("flapinv", "data", "info", ds), stdout=p.data / f"{ds}.txt"))
        data_cmds.append(Command(("flapinv", "data", "plot", ds, "--event", "0", "-o", str(p.data / f"{ds}.png"))))
    train_cmd, eval_cmd, export_cmd = _train(CONFIG, p.run, p.export, data)
    data_inputs = (Path(data),) if data and Path(data).exists() else ()
    sim = [
        Command(
            ("flapinv", "train", str(CONTROL_CONFIG), "--preset", "quick", "--out", str(p.control_run)), resumable=True
        ),
        Command(("flapinv", "evaluate", str(p.control_run), "--round-trip")),
        Command(
            (
                "flapinv",
                "simulate",
                "--scenario",
                ",".join(SCENARIOS),
                "--controller",
                "all",
                "--model",
                str(p.control_run),
                "--out",
                str(p.sim),
            )
        ),
        *_control(CONTROL_CONFIG, p.control_model, ",".join(SCENARIOS), p.sim_control),
    ]
    return [
        Stage(
            "data",
            "simulate bench-air, oil-bayiz, bench-air-control and bench-air-split (cached by parameters), "
            "summaries and plots",
            tuple(data_cmds),
            outputs=tuple(p.data / f"{ds}.{ext}" for ds in DATASETS for ext in ("txt", "png")),
        ),
        Stage(
            "train",
            "train Seq2Seq+ASL on bench-air, quick preset",
            (train_cmd,),
            inputs=(CONFIG, *data_inputs),
            outputs=(p.run / "model.safetensors",),
            clean=(p.run,),
        ),
        Stage(
            "evaluate",
            "per-event test MAE against the training-mean baseline",
            (eval_cmd,),
            outputs=(p.run / "eval" / "test.json",),
        ),
        Stage(
            "export",
            "flapinv-export --int8: ONNX fp32/int8, C kernel, parity report",
            (export_cmd,),
            outputs=(p.export / "report.json",),
        ),
        Stage(
            "embedded",
            "train, evaluate and export the embedded preset (sized for a Cortex-M4F); both models "
            "scored again at the test instants they share",
            (
                *_train(EMBEDDED_CONFIG, p.embedded_run, p.embedded_export, data),
                *_common_instants(p.run, p.embedded_run, data),
            ),
            inputs=(EMBEDDED_CONFIG, *data_inputs),
            outputs=(
                p.embedded_export / "report.json",
                p.embedded_run / "eval" / "test-common.json",
                p.run / "eval" / "test-common.json",
            ),
            clean=(p.embedded_run,),
        ),
        Stage(
            "firmware",
            "int8 C of the embedded model as firmware on emulated Cortex-M4F (QEMU), budget",
            (
                Command(
                    (
                        "flapinv",
                        "firmware",
                        "run",
                        str(p.embedded_export),
                        "--target",
                        FIRMWARE_TARGET,
                        "--events",
                        "test",
                        "--check-budget",
                        "--json",
                        str(p.firmware),
                    )
                ),
            ),
            outputs=(p.firmware,),
        ),
        Stage(
            "controller",
            "the MCU model trained on bench-air-control (force round trip), then closed-loop hover "
            "and roll step against the physics plant, learned vs quasi-steady inversion vs lookup table",
            tuple(sim),
            inputs=(CONTROL_CONFIG,),
            outputs=(
                p.control_run / "eval" / "test.json",
                p.sim / "comparison.json",
                p.sim_control / "comparison.json",
            ),
            clean=(p.control_run, p.control_model),
        ),
        Stage(
            "yaw",
            "the MCU model trained on bench-air-split (split-cycle strokes), then the pair's yaw turn: "
            "learned with split-cycle strokes vs the symmetric quasi-steady inversion and lookup table",
            (
                Command(
                    ("flapinv", "train", str(YAW_CONFIG), "--preset", "quick", "--out", str(p.yaw_run)),
                    resumable=True,
                ),
                Command(
                    (
                        "flapinv",
                        "simulate",
                        "--scenario",
                        "yaw-turn",
                        "--controller",
                        "all",
                        "--model",
                        str(p.yaw_run),
                        "--out",
                        str(p.yaw_sim),
                    )
                ),
                *_control(YAW_CONFIG, p.yaw_control, "yaw-turn", p.yaw_sim_control),
            ),
            inputs=(YAW_CONFIG,),
            outputs=(
                p.yaw_run / "model.safetensors",
                p.yaw_sim / "comparison.json",
                p.yaw_sim_control / "metrics.json",
            ),
            clean=(p.yaw_run, p.yaw_control),
        ),
        Stage(
            "hil",
            "lockstep replay of the step-roll fixture through the MAVLink bridge, golden check",
            (Command(("flapinv", "hil", "replay", str(FIXTURE), "--lockstep", "--summary", str(p.hil))),),
            inputs=(FIXTURE,),
            outputs=(p.hil,),
        ),
        Stage(
            "report",
            "report/index.md + PNGs and a self-contained report/index.html",
            (),
            inputs=(package_dir("flapinv.demo"),),
            outputs=(p.report / "index.md", p.report / "index.html"),
            python=lambda: write_report(p),
        ),
    ]
