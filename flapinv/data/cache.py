"""Where built datasets live: a cache keyed by a hash of the simulator parameters and seed.

The cache folder is ``$FLAPINV_DATA`` or ``~/.cache/flapinv``. A file name carries the
dataset name and the first 16 hex digits of the key. The key covers every simulator
parameter, the seed and the simulator's source code, so changing any of them builds a new
file instead of silently reusing an old one.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any


def cache_dir() -> Path:
    """The dataset cache folder (created on demand by writers, not here)."""
    env = os.environ.get("FLAPINV_DATA")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "flapinv"


def simulator_source_hash() -> str:
    """sha256 over the source files of ``flapinv.sim`` (a code change is a new dataset)."""
    import flapinv.sim

    h = hashlib.sha256()
    for path in sorted(Path(flapinv.sim.__file__).parent.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def cache_key(name: str, seed: int, config: dict[str, Any]) -> str:
    """sha256 over the dataset name, seed, full simulator config (canonical JSON) and the
    simulator's source code."""
    blob = json.dumps(
        {"name": name, "seed": int(seed), "config": config, "simulator_source": simulator_source_hash()},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


def cached_path(name: str, seed: int, config: dict[str, Any]) -> Path:
    """The cache file for this dataset build."""
    return cache_dir() / f"{name}-{cache_key(name, seed, config)[:16]}.npz"
