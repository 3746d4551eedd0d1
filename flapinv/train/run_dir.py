"""The run directory: everything a trained model needs to be evaluated, exported or resumed.

Layout::

    RUN_DIR/
      config.json          resolved TrainConfig (after presets)
      data.json            dataset name, fingerprint (sha256 of content), fs, channels, split
      normalizers.json     feature and target normalizer statistics
      model.safetensors    best weights (lowest validation loss)
      metrics.jsonl        one JSON line per finished epoch
      state/               resume state of the last finished epoch: trainer.json (counters) names
                           state.<sha256>.safetensors (weights, optimizer, RNG) and its digest
      tb/                  TensorBoard scalars and hparams
      eval/                evaluation results (written by ``flapinv evaluate``)

Every file is written atomically; weights use safetensors, metadata JSON — nothing is pickled.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from safetensors import SafetensorError

from flapinv import schema
from flapinv.atomic import atomic_path, write_bytes_atomic, write_text_atomic
from flapinv.data.dataset import Dataset
from flapinv.errors import FlapinvError

if TYPE_CHECKING:
    import torch
from flapinv.train.config import TrainConfig, config_from_dict

CONFIG = "config.json"
DATA = "data.json"
NORMALIZERS = "normalizers.json"
WEIGHTS = "model.safetensors"
METRICS = "metrics.jsonl"
STATE = "state"


def write_json(path: Path, obj: Any) -> None:
    """Atomic, deterministic JSON."""
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


_SPLIT = {"train": [int], "val?": [int], "test": [int]}
# The fields every reader of a run directory relies on, by file name (flapinv.schema spec language).
SPECS: dict[str, Any] = {
    CONFIG: dict,
    DATA: {
        "name": str,
        "fs": float,
        "force_channels": [str],
        "force_units": [str],
        "split": _SPLIT,
        "fingerprint": str,
        "kinematic_channels?": [str],
    },
    NORMALIZERS: {"features": dict, "targets": dict},
    "trainer.json": dict,
}
_RETRAIN = "re-run training to rewrite the run directory (flapinv train ... --out)"
FIXES = {
    CONFIG: _RETRAIN,
    DATA: _RETRAIN,
    NORMALIZERS: _RETRAIN,
    "trainer.json": "delete the run's state/ folder to restart it from epoch 1, or train into a new --out",
}
METRICS_ROW = {"epoch": int, "train_loss?": (float, type(None)), "val_loss?": (float, type(None)), "seconds?": float}


def read_json(path: Path, what: str) -> Any:
    """Read a run directory's JSON file and check the fields readers use (:data:`SPECS`); a
    missing, corrupt, non-UTF-8, wrong-typed or incomplete file is a one-line error."""
    path = Path(path)
    fix = FIXES.get(path.name, "re-run training")
    if not path.exists() and not path.is_symlink():
        raise FlapinvError(f"{path}: missing {what}; is this a complete run directory (flapinv train ... --out)?")
    return schema.read_json(path, what, fix, SPECS.get(path.name))


def read_config(run: Path) -> TrainConfig:
    """The training config of run directory ``run`` (checked like a config file)."""
    path = Path(run) / CONFIG
    return config_from_dict(read_json(path, "config"), source=str(path))


def save_tensors(path: Path, tensors: dict[str, torch.Tensor], metadata: dict[str, str] | None = None) -> None:
    """Atomic safetensors write (contiguous CPU copies)."""
    from safetensors.torch import save_file  # torch on first use: the metadata readers do not need it

    flat = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    with atomic_path(path, suffix=".safetensors") as tmp:
        save_file(flat, str(tmp), metadata=metadata)


def load_tensors(path: Path, what: str = "weights") -> dict[str, torch.Tensor]:
    """Read safetensors, turning a missing or corrupt file into a one-line error."""
    if not path.exists():
        raise FlapinvError(f"{path}: missing {what}; train first or point at a finished run directory")
    from safetensors.torch import load_file

    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise FlapinvError(f"{path}: corrupt {what} ({str(exc).splitlines()[0]}); re-run training") from None


def save_tensors_by_digest(folder: Path, stem: str, tensors: dict[str, torch.Tensor]) -> tuple[str, str]:
    """Write ``tensors`` atomically to ``folder/<stem>.<sha256[:16]>.safetensors``; return (name, sha256).

    Different content never overwrites a file of the same name, so a record that names the
    previous file stays valid until it is itself replaced.
    """
    from safetensors.torch import save

    data = save({k: v.detach().cpu().contiguous() for k, v in tensors.items()})
    digest = hashlib.sha256(data).hexdigest()
    name = f"{stem}.{digest[:16]}.safetensors"
    write_bytes_atomic(folder / name, data)
    return name, digest


def digest_name_pattern(stem: str) -> re.Pattern[str]:
    """File names written by :func:`save_tensors_by_digest` for ``stem``."""
    return re.compile(re.escape(stem) + r"\.[0-9a-f]{16}\.safetensors")


def load_tensors_checked(path: Path, sha256: str, what: str, fix: str) -> dict[str, torch.Tensor]:
    """Read safetensors whose bytes must hash to ``sha256``; any mismatch is a one-line error ending in ``fix``."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise FlapinvError(f"{path}: missing {what}; {fix}") from None
    except OSError as exc:
        raise FlapinvError(f"{path}: cannot read {what} ({exc.strerror}); {fix}") from None
    if hashlib.sha256(data).hexdigest() != sha256:
        raise FlapinvError(f"{path}: {what} does not match its sha256 record; {fix}")
    from safetensors.torch import load

    try:
        return load(data)
    except (SafetensorError, ValueError) as exc:
        raise FlapinvError(f"{path}: corrupt {what} ({str(exc).splitlines()[0]}); {fix}") from None


def load_weights_into(model: torch.nn.Module, path: Path) -> None:
    """Load ``model.safetensors`` into ``model``; key or shape mismatches are one-line errors."""
    state = load_tensors(path)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise FlapinvError(
            f"{path}: weights do not match the configured model (missing {missing[:3]}, unexpected "
            f"{unexpected[:3]}); the file belongs to another config"
        )
    for key, value in state.items():
        if tuple(value.shape) != tuple(expected[key].shape):
            raise FlapinvError(
                f"{path}: tensor '{key}' has shape {tuple(value.shape)}, model expects "
                f"{tuple(expected[key].shape)}; the file belongs to another config"
            )
    model.load_state_dict(state)


def dataset_fingerprint(ds: Dataset) -> str:
    """sha256 over the dataset's arrays and metadata, independent of the file format."""
    h = hashlib.sha256()
    h.update(json.dumps(ds.metadata(), sort_keys=True, default=str).encode())
    for ev in ds.events:
        h.update(np.ascontiguousarray(ev.forces).tobytes())
        h.update(np.ascontiguousarray(ev.kinematics).tobytes())
    return h.hexdigest()


def read_metrics(run_dir: Path) -> list[dict[str, Any]]:
    """Per-epoch metrics written so far (empty when none)."""
    path = run_dir / METRICS
    if not path.exists():
        return []
    return schema.read_json_lines(path, "epoch metrics", "re-run training (or delete the run directory)", METRICS_ROW)


def write_metrics(run_dir: Path, rows: list[dict[str, Any]]) -> None:
    """Rewrite ``metrics.jsonl`` atomically with ``rows``."""
    write_text_atomic(run_dir / METRICS, "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))
