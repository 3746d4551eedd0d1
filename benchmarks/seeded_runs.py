"""Shared by the benchmarks that repeat a training config over seeds: the CLI runner and one
quick-preset run of a config per seed (``<out>/<config stem>-s<seed>``, trained unless its weights
are there; the seeded copy of the config is written beside it)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path


def flapinv(*args: str, tool: str = "flapinv") -> None:
    """Run a console script of this environment (``flapinv`` or ``flapinv-export``), quietly."""
    subprocess.run([str(Path(sys.executable).parent / tool), *args], check=True, stdout=subprocess.DEVNULL)


def seeded_run(config: Path, seed: int, out: Path, preset: str = "quick") -> Path:
    """The ``preset`` run of ``config`` with ``seed`` (its ``seed = …`` line replaced)."""
    stem = config.stem if preset == "quick" else f"{config.stem}-{preset}"
    run = out / f"{stem}-s{seed}"
    if not (run / "model.safetensors").exists():
        seeded = out / f"{stem}-s{seed}.toml"
        seeded.parent.mkdir(parents=True, exist_ok=True)
        seeded.write_text(re.sub(r"^seed = .*$", f"seed = {seed}", config.read_text(), flags=re.M))
        flapinv("train", str(seeded), "--preset", preset, "--out", str(run), "--no-progress")
    return run
