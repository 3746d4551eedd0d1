"""Data-parallel training (``flapinv train --nproc``): the same global batch, the same weights."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file

from flapinv.data.npz_format import save_dataset
from flapinv.train.distributed import World
from flapinv.train.trainer import batch_slices

from conftest import flapinv, make_toy_dataset

# Dropout off: dropout masks are drawn per rank, everything else is shared.
CONFIG = """
dataset = "{data}"
feature_win = 32
stride = 2
eval_stride = 2
batch_size = 32
n_epochs = 2
optimizer_name = "SGD"
learning_rate = 0.1
[model_args]
enc_embedding_size = 8
enc_hidden_size = 16
dec_embedding_size = 8
dec_hidden_size = 16
[model_args.asl]
freq_threshold = 100.0
dropout = 0.0
"""
TOLERANCE = 1e-5
"""max |Δw| after 2 epochs of plain SGD: the two runs differ only by the float32 rounding of the
split gradient sums (≈ 1e-7 relative), times lr, per step. SGD, not Adam: Adam divides each step by
the gradient's running RMS, so rounding in a near-zero gradient moves a weight by up to lr per step
and the bound says nothing (9.3e-4 with Adam on AVX-512 and under ATEN_CPU_CAPABILITY=default)."""


def test_world_rows_cover_a_batch_once_in_order() -> None:
    for n in (1, 5, 32, 33):
        for size in (1, 2, 3):
            rows = [World(rank, size).rows(n) for rank in range(size)]
            assert [i for r in rows for i in range(n)[r]] == list(range(n))
            assert max(r.stop - r.start for r in rows) - min(r.stop - r.start for r in rows) <= 1


def test_a_tail_smaller_than_the_world_joins_the_batch_before() -> None:
    assert batch_slices(65, 32, World(0, 2)) == [slice(0, 32), slice(32, 65)]
    assert batch_slices(65, 32, World()) == [slice(0, 32), slice(32, 64), slice(64, 65)]


@pytest.mark.slow
def test_two_processes_reach_the_weights_of_one(tmp_path: Path) -> None:
    data = save_dataset(make_toy_dataset(n_events=12), tmp_path / "toy.npz")
    cfg = tmp_path / "toy.toml"
    cfg.write_text(CONFIG.format(data=data))
    weights = {}
    for nproc in (1, 2):
        run = tmp_path / f"run-{nproc}"
        proc = flapinv("train", str(cfg), "--out", str(run), "--no-progress", "--nproc", str(nproc))
        assert proc.returncode == 0, proc.stderr
        weights[nproc] = load_file(str(run / "model.safetensors"))
        assert len((run / "metrics.jsonl").read_text().splitlines()) == 2
        assert (
            json.loads((run / "config.json").read_text())["batch_size"] == tomllib.loads(cfg.read_text())["batch_size"]
        )
    assert weights[1].keys() == weights[2].keys()
    diff = max(float(np.abs(weights[1][k] - weights[2][k]).max()) for k in weights[1])
    assert diff < TOLERANCE, diff
