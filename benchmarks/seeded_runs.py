"""Shared by the benchmarks that repeat a training config over seeds: the CLI runner, one
quick-preset run of a config per seed (``<out>/<config stem>-s<seed>``, trained unless a finished
run of the same seeded config is there; the seeded copy of the config is written beside it), its
int8 export (remade when older than the run's weights), and the common command-line options."""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from pathlib import Path


def flapinv(*args: str, tool: str = "flapinv") -> None:
    """Run a console script of this environment (``flapinv`` or ``flapinv-export``), quietly."""
    subprocess.run([str(Path(sys.executable).parent / tool), *args], check=True, stdout=subprocess.DEVNULL)


def finished_with(run: Path, seeded: Path, preset: str, control: bool) -> bool:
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


def seeded_run(config: Path, seed: int, out: Path, preset: str = "quick", control: bool = False) -> Path:
    """The ``preset`` run of ``config`` with ``seed`` (its ``seed = …`` line replaced); ``control``:
    its under-trained control instead (``flapinv train --control``, :mod:`flapinv.train.control`)."""
    stem = config.stem if preset == "quick" else f"{config.stem}-{preset}"
    run = out / f"{stem}-s{seed}{'-control' if control else ''}"
    seeded = out / f"{stem}-s{seed}.toml"
    seeded.parent.mkdir(parents=True, exist_ok=True)
    seeded.write_text(re.sub(r"^seed = .*$", f"seed = {seed}", config.read_text(), flags=re.M))
    if not finished_with(run, seeded, preset, control):
        shutil.rmtree(run, ignore_errors=True)  # absent, unfinished or another config's: trained anew
        extra = ["--control"] if control else []
        flapinv("train", str(seeded), "--preset", preset, *extra, "--out", str(run), "--no-progress")
    return run


def seeded_export(run: Path, config: Path, seed: int, out: Path) -> Path:
    """The int8 ONNX file of ``flapinv-export --int8`` of the seeded ``run`` (made unless there)."""
    export = out / f"{config.stem}-s{seed}-export"
    onnx = export / "model_int8.onnx"
    if not onnx.exists() or onnx.stat().st_mtime < (run / "model.safetensors").stat().st_mtime:
        flapinv("--int8", str(run), "-o", str(export), "--force", tool="flapinv-export")
    return export / "model_int8.onnx"


def seeds_parser(description: str, out: str) -> argparse.ArgumentParser:
    """``--seeds`` (default 3407 1 2), ``--out`` (default ``out``) and ``--results``."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--seeds", type=int, nargs="+", default=[3407, 1, 2])
    ap.add_argument("--out", type=Path, default=Path(out))
    ap.add_argument("--results", type=Path, default=None, help="also write seeds.md/json/png into this folder")
    return ap
