"""A human-readable summary of a dataset: events, lengths, rate, per-channel ranges."""

from __future__ import annotations

import numpy as np

from flapinv.data.dataset import Dataset
from flapinv.data.windowing import min_event_length
from flapinv.errors import FlapinvError


def channel_table(ds: Dataset) -> list[tuple[str, str, float, float, float, float]]:
    """Per channel (name, unit, min, max, mean, std) over all samples of all events."""
    forces = np.concatenate([e.forces for e in ds.events], axis=0).astype(np.float64)
    kin = np.concatenate([e.kinematics for e in ds.events], axis=0).astype(np.float64)
    rows = []
    for arr, names, units in (
        (forces, ds.force_channels, ds.force_units),
        (kin, ds.kinematic_channels, ds.kinematic_units),
    ):
        for j, (n, u) in enumerate(zip(names, units)):
            col = arr[:, j]
            rows.append((n, u, float(col.min()), float(col.max()), float(col.mean()), float(col.std())))
    return rows


def summarize(ds: Dataset) -> str:
    """Multi-line text summary as printed by ``flapinv data info``."""
    lengths = ds.lengths
    lines = [
        f"dataset      {ds.name}",
        f"events       {len(ds)}",
        f"fs           {ds.fs:g} Hz",
        f"samples      {int(lengths.sum())} (per event min {lengths.min()}, "
        f"median {int(np.median(lengths))}, max {lengths.max()})",
        f"duration     {lengths.min() / ds.fs:.3f}–{lengths.max() / ds.fs:.3f} s per event",
        f"windows      feature_win up to {lengths.max()} samples (the longest event)",
    ]
    source = ds.provenance.get("source")
    if source:
        lines.append(f"source       {source}")
    lines.append(f"{'channel':<12} {'unit':<6} {'min':>12} {'max':>12} {'mean':>12} {'std':>12}")
    for n, u, lo, hi, mean, std in channel_table(ds):
        lines.append(f"{n:<12} {u:<6} {lo:>12.5g} {hi:>12.5g} {mean:>12.5g} {std:>12.5g}")
    return "\n".join(lines)


def check_trainable(ds: Dataset, source: object, feature_win: int | None = None) -> None:
    """Refuse a dataset nothing can be trained from: every event a single sample, or (given
    ``feature_win``) no event long enough for one window (target_win 1, intersect 1)."""
    longest = int(ds.lengths.max())
    if longest < 2:
        raise FlapinvError(
            f"{source}: every event is a single sample, so no window can be cut and nothing trained; "
            "record events of at least feature_win samples"
        )
    if feature_win is not None and longest < min_event_length(feature_win):
        raise FlapinvError(
            f"{source}: no event is long enough for feature_win = {feature_win} (the longest has {longest} "
            "samples); record longer events or lower feature_win"
        )
