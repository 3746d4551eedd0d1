"""Where built datasets live: a cache keyed by a hash of the simulator parameters and seed.

The cache folder is ``$FLAPINV_DATA`` or ``~/.cache/flapinv``. A file name carries the
dataset name and the first 16 hex digits of the key, so changing any simulator parameter
or the seed builds a new file instead of silently reusing an old one.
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


def cache_key(name: str, seed: int, config: dict[str, Any]) -> str:
    """sha256 over the dataset name, seed and full simulator config (canonical JSON)."""
    blob = json.dumps({"name": name, "seed": int(seed), "config": config}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


def cached_path(name: str, seed: int, config: dict[str, Any]) -> Path:
    """The cache file for this dataset build."""
    return cache_dir() / f"{name}-{cache_key(name, seed, config)[:16]}.npz"
