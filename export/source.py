"""Open a run directory for export: config, data record, normalizers, weights and the dataset.

Everything that can be wrong with a run directory (missing or corrupt files, an
architecture the exporter does not know, a dataset that does not match) becomes a
one-line :class:`FlapinvError` before anything is written.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from flapinv.data.dataset import Dataset
from flapinv.data.normalize import Normalizer
from flapinv.digest import sha256_file
from flapinv.errors import FlapinvError
from flapinv.models.registry import MODEL_REGISTRY, build_model
from flapinv.train import run_dir as rd
from flapinv.train.config import TrainConfig, config_from_dict

EXPORTABLE_MODELS: tuple[str, ...] = ("seq2seq",)
RUN_FILES: tuple[str, ...] = (rd.CONFIG, rd.DATA, rd.NORMALIZERS, rd.WEIGHTS)


@dataclass
class ExportSource:
    """A trained model and what it needs to run on raw forces, read from one run directory."""

    run_dir: Path
    cfg: TrainConfig
    model: torch.nn.Module
    features_normalizer: Normalizer
    targets_normalizer: Normalizer
    data: dict[str, Any]

    @property
    def n_features(self) -> int:
        return len(self.data["force_channels"])


def _data_record(run: Path) -> dict[str, Any]:
    data = rd.read_json(run / rd.DATA, "data record")
    for key in ("name", "fs", "force_channels", "force_units", "split", "fingerprint"):
        if not isinstance(data, dict) or key not in data:
            raise FlapinvError(f"{run / rd.DATA}: missing '{key}'; re-run training to rewrite the run directory")
    return data


def load_source(run_dir: Path) -> ExportSource:
    """Read ``run_dir`` and rebuild its model with the best weights (no dataset needed)."""
    run = Path(run_dir)
    if not run.is_dir():
        raise FlapinvError(f"{run}: run directory not found; give the --out folder of 'flapinv train'")
    cfg = config_from_dict(rd.read_json(run / rd.CONFIG, "config"), source=str(run / rd.CONFIG))
    if cfg.model_name not in MODEL_REGISTRY:
        raise FlapinvError(f"{run / rd.CONFIG}: unknown architecture model_name={cfg.model_name!r}; "
                           f"flapinv-export supports {', '.join(EXPORTABLE_MODELS)}")
    if cfg.model_name not in EXPORTABLE_MODELS:
        raise FlapinvError(f"{run / rd.CONFIG}: model_name={cfg.model_name!r} has no export path yet; "
                           f"flapinv-export supports {', '.join(EXPORTABLE_MODELS)}")
    data = _data_record(run)
    norms = rd.read_json(run / rd.NORMALIZERS, "normalizers")
    if not isinstance(norms, dict) or "features" not in norms or "targets" not in norms:
        raise FlapinvError(f"{run / rd.NORMALIZERS}: needs 'features' and 'targets'; re-run training")
    fnorm = Normalizer.from_json(norms["features"], source=f"{run / rd.NORMALIZERS} features")
    tnorm = Normalizer.from_json(norms["targets"], source=f"{run / rd.NORMALIZERS} targets")
    model = build_model(cfg.model_name, cfg.model_args, n_features=len(data["force_channels"]),
                        feature_win=cfg.feature_win, target_win=cfg.target_win, fs=float(data["fs"]))
    rd.load_weights_into(model, run / rd.WEIGHTS)
    model.eval()
    return ExportSource(run, cfg, model, fnorm, tnorm, data)


def open_source_dataset(src: ExportSource, data: str | None) -> Dataset:
    """The dataset the run was trained on (its config's ``dataset``, or ``data``), fingerprint-checked."""
    try:
        from flapinv.data.sources import open_dataset
    except ImportError as exc:
        raise FlapinvError(f"cannot open datasets ({exc}); install flapinv completely") from None
    ds = open_dataset(data or src.cfg.dataset, seed=src.cfg.data_seed)
    if rd.dataset_fingerprint(ds) != src.data["fingerprint"]:
        raise FlapinvError(f"{src.run_dir / rd.DATA}: the run was trained on other data (fingerprint mismatch); "
                           "pass the dataset it was trained on with --data")
    return ds


def run_dir_digest(run_dir: Path) -> dict[str, Any]:
    """sha256 of each model-defining file of the run and one digest over all of them."""
    files = {name: sha256_file(Path(run_dir) / name) for name in RUN_FILES}
    total = hashlib.sha256("".join(f"{n}:{d}\n" for n, d in sorted(files.items())).encode()).hexdigest()
    return {"files": files, "sha256": total}
