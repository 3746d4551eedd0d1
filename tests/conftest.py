"""Shared fixtures and helpers: a small learnable dataset, the embedded preset trained and exported
once per session, and the ``flapinv`` command run in a subprocess."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch

from flapinv.data.dataset import Dataset, Event

# One intra-op thread, as the CLI default: tests stay fast when other processes share the cores.
torch.set_num_threads(1)


def make_toy_dataset(
    n_events: int = 16, seed: int = 0, fs: float = 1000.0, lengths: tuple[int, int] = (180, 260)
) -> Dataset:
    """Events of a sinusoidal stroke whose phase and amplitude are encoded in four force
    channels (a learnable forward map), with per-event frequency and amplitude; event lengths
    drawn from ``lengths`` (samples)."""
    rng = np.random.default_rng(seed)
    events = []
    for _ in range(n_events):
        n = int(rng.integers(*lengths))
        t = np.arange(n) / fs
        f, amp, ph = rng.uniform(8, 16), rng.uniform(0.4, 1.0), rng.uniform(0, 2 * np.pi)
        phase = 2 * np.pi * f * t + ph
        kin = np.stack([amp * np.sin(phase), 0.2 * amp * np.sin(2 * phase), 0.6 * np.cos(phase)], axis=1)
        forces = np.stack(
            [amp * np.sin(phase), amp * np.cos(phase), amp**2 * np.sin(2 * phase), 0.05 * rng.standard_normal(n)],
            axis=1,
        )
        events.append(Event(forces, kin, {"f": f, "amp": amp}))
    return Dataset(
        name="toy",
        fs=fs,
        force_channels=["F1", "F2", "F3", "F4"],
        force_units=["N"] * 4,
        events=events,
        provenance={"source": "tests/conftest.py synthetic"},
    )


def flapinv(*args: str, env_extra: dict | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m flapinv ARGS`` in a subprocess (text output captured, 10 min limit)."""
    env = dict(os.environ, **(env_extra or {}))
    return subprocess.run(
        [sys.executable, "-m", "flapinv", *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=600
    )


def assert_one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> None:
    """Exit code 2 and exactly one ``flapinv: error: …`` line on stderr holding every needle."""
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flapinv: error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.fixture(scope="session")
def toy_dataset() -> Dataset:
    return make_toy_dataset()


EMBEDDED = Path(__file__).resolve().parents[1] / "configs" / "bench-air-seq2seq-asl-embedded.toml"
CONTROLLER_MCU = Path(__file__).resolve().parents[1] / "configs" / "bench-air-control-seq2seq-asl-embedded.toml"
BENCH_AIR_FS = 5000.0


def embedded_shape_config(data: Path, fs: float, preset: Path = EMBEDDED) -> dict:
    """The embedded ``preset``'s window and model (front end included), with the ASL cut-off
    scaled so that a toy at ``fs`` keeps the same bins; a short training budget."""
    raw = tomllib.loads(preset.read_text())
    args = copy.deepcopy(raw["model_args"])
    args["asl"]["freq_threshold"] = raw["model_args"]["asl"]["freq_threshold"] * fs / BENCH_AIR_FS
    return dict(
        dataset=str(data),
        feature_win=raw["feature_win"],
        target_win=raw["target_win"],
        stride=4,
        eval_stride=4,
        batch_size=32,
        n_epochs=2,
        patience=10,
        learning_rate=0.01,
        model_args=args,
    )


def embedded_toy_dataset() -> Dataset:
    """The toy dataset with events long enough for the embedded preset's raw window."""
    win = tomllib.loads(EMBEDDED.read_text())["feature_win"]
    return make_toy_dataset(n_events=12, lengths=(win + 60, win + 160))


def train_and_export(dataset: Dataset, root: Path, cfg: dict) -> Path:
    """Train ``cfg`` on ``dataset`` (saved as ``root/toy.npz``) and ``flapinv-export --int8`` it."""
    from flapinv.data.npz_format import save_dataset
    from flapinv.export.cli import main as export_main
    from flapinv.train.config import config_from_dict
    from flapinv.train.trainer import train

    save_dataset(dataset, root / "toy.npz")
    train(config_from_dict(cfg), dataset, root / "run", progress=False)
    out = root / "export"
    assert export_main(["--int8", str(root / "run"), "-o", str(out), "--calibration", "32"]) == 0
    return out


@pytest.fixture(scope="session")
def embedded_export(tmp_path_factory) -> Path:
    """The embedded preset's shapes trained briefly on a toy and exported once per session."""
    root = tmp_path_factory.mktemp("embedded_export")
    toy = embedded_toy_dataset()
    return train_and_export(toy, root, embedded_shape_config(root / "toy.npz", toy.fs))


@pytest.fixture(scope="session")
def controller_mcu_export(tmp_path_factory) -> Path:
    """The controller's MCU preset's shapes (its front end removes the window mean) trained briefly
    on a toy and exported once per session."""
    root = tmp_path_factory.mktemp("controller_mcu_export")
    toy = embedded_toy_dataset()
    return train_and_export(toy, root, embedded_shape_config(root / "toy.npz", toy.fs, CONTROLLER_MCU))
