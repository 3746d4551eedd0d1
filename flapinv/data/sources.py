"""Turn what a user names (a default dataset or a file) into a :class:`Dataset`.

A default dataset name (``bench-air``, ``oil-bayiz``) is built by the simulator once and
then read from the cache; anything else is a path handed to the format loaders.
"""

from __future__ import annotations

from pathlib import Path

from flapinv.data.cache import cached_path
from flapinv.data.dataset import Dataset
from flapinv.data.loaders import load_dataset
from flapinv.data.npz_format import load_npz, save_dataset
from flapinv.sim.registry import DATASET_NAMES, build_dataset, dataset_config

DEFAULT_SEED = 3407


def ensure_built(name: str, seed: int = DEFAULT_SEED, progress: bool = False) -> tuple[Path, bool]:
    """Path of the cached default dataset ``name`` for ``seed``, building it if needed.

    Returns ``(path, built)`` where ``built`` says whether the simulator ran.
    """
    path = cached_path(name, seed, dataset_config(name))
    if path.exists():
        return path, False
    save_dataset(build_dataset(name, seed=seed, progress=progress), path)
    return path, True


def open_dataset(spec: str | Path, seed: int = DEFAULT_SEED, progress: bool = False) -> Dataset:
    """Load a default dataset by name (building it on first use) or any supported file."""
    if str(spec) in DATASET_NAMES:
        path, _ = ensure_built(str(spec), seed=seed, progress=progress)
        return load_npz(path)
    return load_dataset(Path(spec))
