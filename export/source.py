"""Open a run directory for export: config, data record, normalizers, weights and the dataset.

Everything that can be wrong with a run directory (missing or corrupt files, an
architecture the exporter does not know, a dataset that does not match) becomes a
one-line :class:`FlapinvError` before anything is written.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from flapinv.data.dataset import Dataset
from flapinv.digest import sha256_file
from flapinv.errors import FlapinvError
from flapinv.models.registry import MODEL_REGISTRY
from flapinv.train import run_dir as run_files
from flapinv.train.open_run import LoadedRun, open_run

EXPORTABLE_MODELS: tuple[str, ...] = ("seq2seq",)
RUN_FILES: tuple[str, ...] = (run_files.CONFIG, run_files.DATA, run_files.NORMALIZERS, run_files.WEIGHTS)


ExportSource = LoadedRun
"""What the exporter reads from a run directory (:func:`flapinv.train.open_run.open_run`)."""


def load_source(run_dir: Path) -> ExportSource:
    """Read ``run_dir`` (:func:`~flapinv.train.open_run.open_run`) after checking that its
    architecture has an export path."""
    run = Path(run_dir)
    if not run.is_dir():
        raise FlapinvError(f"{run}: run directory not found; give the --out folder of 'flapinv train'")
    cfg = run_files.read_config(run)
    if cfg.model_name not in MODEL_REGISTRY:
        raise FlapinvError(
            f"{run / run_files.CONFIG}: unknown architecture model_name={cfg.model_name!r}; "
            f"flapinv-export supports {', '.join(EXPORTABLE_MODELS)}"
        )
    if cfg.model_name not in EXPORTABLE_MODELS:
        raise FlapinvError(
            f"{run / run_files.CONFIG}: model_name={cfg.model_name!r} has no export path yet; "
            f"flapinv-export supports {', '.join(EXPORTABLE_MODELS)}"
        )
    return open_run(run)


def open_source_dataset(src: ExportSource, data: str | None) -> Dataset:
    """The dataset the run was trained on (its config's ``dataset``, or ``data``), fingerprint-checked."""
    try:
        from flapinv.data.sources import open_dataset
    except ImportError as exc:
        raise FlapinvError(f"cannot open datasets ({exc}); install flapinv completely") from None
    ds = open_dataset(data or src.cfg.dataset, seed=src.cfg.data_seed)
    if run_files.dataset_fingerprint(ds) != src.data["fingerprint"]:
        raise FlapinvError(
            f"{src.run_dir / run_files.DATA}: the run was trained on other data (fingerprint mismatch); "
            "pass the dataset it was trained on with --data"
        )
    return ds


def run_dir_digest(run_dir: Path) -> dict[str, Any]:
    """sha256 of each model-defining file of the run and one digest over all of them."""
    files = {name: sha256_file(Path(run_dir) / name) for name in RUN_FILES}
    total = hashlib.sha256("".join(f"{n}:{d}\n" for n, d in sorted(files.items())).encode()).hexdigest()
    return {"files": files, "sha256": total}
