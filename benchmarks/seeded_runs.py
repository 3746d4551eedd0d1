"""Shared by the benchmarks that repeat a training config over seeds: the CLI runner, one
quick-preset run of a config per seed (``<out>/<config stem>-s<seed>``, trained unless a finished
run of the same seeded config is there; the seeded copy of the config is written beside it), its
int8 export (remade when older than the run's weights), and the common command-line options."""

from __future__ import annotations

import argparse
import json
import re
import shutil
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "bench-air-seq2seq-asl.toml"
"""The paper-size model (Seq2Seq+ASL at the paper's configuration) on bench-air."""
MCU_PRESETS = {
    "2 ms": ROOT / "configs" / "bench-air-seq2seq-asl-embedded.toml",
    "10 ms": ROOT / "configs" / "bench-air-seq2seq-asl-embedded-10ms.toml",
}
"""The bench-air MCU presets by their M4F latency class."""
MEAN_REMOVED = {"model_args": {"decimation": {"remove_mean": True}}}
"""The change that removes each channel's window mean in the front end."""


def flapinv(*args: str, tool: str = "flapinv") -> None:
    """Run a console script of this environment (``flapinv`` or ``flapinv-export``), quietly."""
    subprocess.run([str(Path(sys.executable).parent / tool), *args], check=True, stdout=subprocess.DEVNULL)


def finished_with(run: Path, seeded: Path, preset: str | None, control: bool) -> bool:
    """Whether ``run`` finished training exactly the config ``flapinv train seeded --preset preset
    [--control]`` trains (the run's recorded config, compared as ``flapinv.studies.runs`` does)."""
    from flapinv.studies.runs import run_state
    from flapinv.train import run_dir
    from flapinv.train.config import load_config
    from flapinv.train.control import control_config
    from flapinv.train.trainer import same_config

    if run_state(run) != "finished":
        return False
    cfg = load_config(seeded, preset)
    return same_config(run_dir.read_json(run / run_dir.CONFIG, "config"), control_config(cfg) if control else cfg)


def seeded_run(config: Path, seed: int, out: Path, preset: str | None = "quick", control: bool = False) -> Path:
    """The ``preset`` run (None: the config as written) of ``config`` with ``seed`` (its ``seed = …``
    line replaced); ``control``: its under-trained control instead (``flapinv train --control``,
    :mod:`flapinv.train.control`)."""
    stem = config.stem if preset in ("quick", None) else f"{config.stem}-{preset}"
    run = out / f"{stem}-s{seed}{'-control' if control else ''}"
    seeded = out / f"{stem}-s{seed}.toml"
    seeded.parent.mkdir(parents=True, exist_ok=True)
    seeded.write_text(re.sub(r"^seed = .*$", f"seed = {seed}", config.read_text(), flags=re.M))
    if not finished_with(run, seeded, preset, control):
        shutil.rmtree(run, ignore_errors=True)  # absent, unfinished or another config's: trained anew
        extra = (["--preset", preset] if preset else []) + (["--control"] if control else [])
        flapinv("train", str(seeded), *extra, "--out", str(run), "--no-progress")
    return run


def variant_config(config: Path, preset: str | None, out: Path, name: str, **changes: Any) -> Path:
    """``config`` with ``preset`` applied and ``changes`` laid on top (top-level fields; a
    ``model_args`` dict merges table by table), written as a preset-free config ``out/name.toml``."""
    from flapinv.studies.sweep import toml_dumps
    from flapinv.train.config import config_from_dict, load_config

    raw = load_config(config, preset).to_dict()
    model_args = changes.pop("model_args", {})
    raw.update(changes)
    cfg = config_from_dict({**raw, "presets": {"v": {"model_args": model_args}}}, str(config), preset="v")
    path = out / f"{name}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    what = json.dumps({**changes, **({"model_args": model_args} if model_args else {})})
    source = f"{config.name}{f' --preset {preset}' if preset else ''}"
    path.write_text(f"# {source} with {what}\n" + toml_dumps(cfg.to_dict()))
    return path


def paper_mean_removed(out: Path) -> Path:
    """The paper-size model's quick preset with the window mean removed, as a variant config in
    ``out`` (one name, so every benchmark that trains it shares the runs)."""
    return variant_config(PAPER, "quick", out, "bench-air-seq2seq-asl-mean-removed", **MEAN_REMOVED)


def seeded_export(run: Path, config: Path, seed: int, out: Path) -> Path:
    """The int8 ONNX file of ``flapinv-export --int8`` of the seeded ``run`` (made unless there)."""
    export = out / f"{config.stem}-s{seed}-export"
    onnx = export / "model_int8.onnx"
    if not onnx.exists() or onnx.stat().st_mtime < (run / "model.safetensors").stat().st_mtime:
        flapinv("--int8", str(run), "-o", str(export), "--force", tool="flapinv-export")
    return export / "model_int8.onnx"


def mean_and_sd(values: list[float]) -> tuple[float, float]:
    """Mean and sample standard deviation over seeds (sd 0 for a single seed)."""
    return statistics.mean(values), statistics.stdev(values) if len(values) > 1 else 0.0


def seeds_parser(description: str, out: str) -> argparse.ArgumentParser:
    """``--seeds`` (default 3407 1 2), ``--out`` (default ``out``) and ``--results``."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--seeds", type=int, nargs="+", default=[3407, 1, 2])
    ap.add_argument("--out", type=Path, default=Path(out))
    ap.add_argument("--results", type=Path, default=None, help="also write seeds.md/json/png into this folder")
    return ap
