"""Parity metrics: each deployed variant against the PyTorch training model on test windows."""

from __future__ import annotations

from typing import Any

import numpy as np

from flapinv.export.windows import WindowSet


def median_event_mae(pred: np.ndarray, windows: WindowSet) -> float:
    """The paper's metric: per-event MAE (rad, all windows, steps and angles), median over events."""
    err = np.abs(pred.astype(np.float64) - windows.y.astype(np.float64)).mean(axis=(1, 2))
    per_event = [err[windows.events == e].mean() for e in np.unique(windows.events)]
    return float(np.median(per_event))


def parity_row(pred: np.ndarray, reference: np.ndarray, windows: WindowSet) -> dict[str, Any]:
    """Max/mean |pred − reference| (rad) and the test median MAE of ``pred``."""
    diff = np.abs(pred.astype(np.float64) - reference.astype(np.float64))
    return {
        "max_abs_err": float(diff.max()),
        "mean_abs_err": float(diff.mean()),
        "test_median_mae": median_event_mae(pred, windows),
        "windows": int(len(pred)),
    }


def bit_identical(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """How many windows of two float32 outputs agree bit for bit."""
    same = (
        (np.ascontiguousarray(a, np.float32).view(np.uint32) == np.ascontiguousarray(b, np.float32).view(np.uint32))
        .reshape(len(a), -1)
        .all(axis=1)
    )
    return {"identical_windows": int(same.sum()), "windows": int(len(a)), "all_identical": bool(same.all())}
