"""Train-or-reuse of run directories shared by benchmark, ablate and sweep."""

from __future__ import annotations

from pathlib import Path

from flapinv.data.dataset import Dataset
from flapinv.errors import FlapinvError
from flapinv.train import run_dir as run_files
from flapinv.train.config import TrainConfig
from flapinv.train.trainer import same_config, train


def run_state(run: Path) -> str:
    """``"finished"``, ``"partial"`` (resumable) or ``"new"`` for run directory ``run``."""
    state = Path(run) / run_files.STATE / "trainer.json"
    if not state.exists():
        return "new"
    return "finished" if run_files.read_json(state, "trainer state").get("finished") else "partial"


def ensure_trained(cfg: TrainConfig, ds: Dataset, run: Path, progress: bool = False) -> str:
    """Train ``cfg`` into ``run`` unless it already finished there; returns what was done.

    A finished run with another config or other data is an error (choose a new ``--out``);
    a partial one resumes from its last epoch.
    """
    run = Path(run)
    status = run_state(run)
    if status == "finished":
        saved = run_files.read_json(run / run_files.CONFIG, "config")
        if not same_config(saved, cfg):
            raise FlapinvError(
                f"{run / run_files.CONFIG}: a finished run with a different config; delete it or use another --out"
            )
        if run_files.read_json(run / run_files.DATA, "data record")["fingerprint"] != run_files.dataset_fingerprint(ds):
            raise FlapinvError(
                f"{run / run_files.DATA}: a finished run on different data; delete it or use another --out"
            )
        return "reused"
    train(cfg, ds, run, resume=True, progress=progress)
    return "resumed" if status == "partial" else "trained"
