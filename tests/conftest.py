"""Shared fixtures: a small learnable dataset for training and CLI tests."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flapinv.data.dataset import Dataset, Event

# One intra-op thread, as the CLI default: tests stay fast when other processes share the cores.
torch.set_num_threads(1)


def make_toy_dataset(n_events: int = 16, seed: int = 0, fs: float = 1000.0) -> Dataset:
    """Events of a sinusoidal stroke whose phase and amplitude are encoded in four force
    channels (a learnable forward map), with per-event frequency and amplitude."""
    rng = np.random.default_rng(seed)
    events = []
    for _ in range(n_events):
        n = int(rng.integers(180, 260))
        t = np.arange(n) / fs
        f, amp, ph = rng.uniform(8, 16), rng.uniform(0.4, 1.0), rng.uniform(0, 2 * np.pi)
        phase = 2 * np.pi * f * t + ph
        kin = np.stack([amp * np.sin(phase), 0.2 * amp * np.sin(2 * phase), 0.6 * np.cos(phase)], axis=1)
        forces = np.stack([amp * np.sin(phase), amp * np.cos(phase), amp**2 * np.sin(2 * phase),
                           0.05 * rng.standard_normal(n)], axis=1)
        events.append(Event(forces, kin, {"f": f, "amp": amp}))
    return Dataset(name="toy", fs=fs, force_channels=["F1", "F2", "F3", "F4"], force_units=["N"] * 4,
                   events=events, provenance={"source": "tests/conftest.py synthetic"})


@pytest.fixture(scope="session")
def toy_dataset() -> Dataset:
    return make_toy_dataset()
