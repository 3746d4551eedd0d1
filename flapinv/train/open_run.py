"""Open a run directory: config, data record, normalizers and the model with its best weights.

The one reader of run directories for every consumer (evaluation, export, the controller and the
bridge). It needs no dataset: the model is rebuilt from the data record's channel count and rate.
Everything that can be wrong (missing, corrupt or incomplete files) is a one-line
:class:`~flapinv.errors.FlapinvError` naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from flapinv.data.normalize import Normalizer
from flapinv.errors import FlapinvError
from flapinv.models.registry import build_model
from flapinv.train import run_dir as run_files
from flapinv.train.config import TrainConfig


@dataclass
class LoadedRun:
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


def open_run(run_dir: Path) -> LoadedRun:
    """Read ``run_dir`` and rebuild its model with the best weights (eval mode)."""
    run = Path(run_dir)
    if not run.is_dir():
        raise FlapinvError(f"{run}: run directory not found; give the --out folder of 'flapinv train'")
    cfg = run_files.read_config(run)
    data = run_files.read_json(run / run_files.DATA, "data record")  # fields checked against run_dir.SPECS
    norms = run_files.read_json(run / run_files.NORMALIZERS, "normalizers")
    fnorm = Normalizer.from_json(norms["features"], source=f"{run / run_files.NORMALIZERS} features")
    tnorm = Normalizer.from_json(norms["targets"], source=f"{run / run_files.NORMALIZERS} targets")
    model = build_model(
        cfg.model_name,
        cfg.model_args,
        n_features=len(data["force_channels"]),
        feature_win=cfg.feature_win,
        target_win=cfg.target_win,
        fs=float(data["fs"]),
    )
    run_files.load_weights_into(model, run / run_files.WEIGHTS)
    model.eval()
    return LoadedRun(run, cfg, model, fnorm, tnorm, data)
