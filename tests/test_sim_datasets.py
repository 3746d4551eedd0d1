"""The default datasets: the full bench-air from the dataset cache (built on first use), oil-bayiz
built here through the registry, and seeded determinism of both builders."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from flapinv.data.sources import open_dataset
from flapinv.errors import FlapinvError
from flapinv.sim import SIM_VERSION, bench_air
from flapinv.sim.registry import DATASET_NAMES, build_dataset, dataset_config


@pytest.fixture(scope="module")
def bench_air_full():
    """The cached default bench-air (the training and CLI tests build the same cache)."""
    return open_dataset("bench-air", seed=3407)


@pytest.fixture(scope="module")
def oil():
    return build_dataset("oil-bayiz", seed=3407)


@pytest.mark.slow
def test_bench_air_full(bench_air_full) -> None:
    ds = bench_air_full
    assert len(ds) == 153 and ds.fs == 5000.0
    assert ds.n_force_channels == 4 and all(e.kinematics.shape[1] == 3 for e in ds.events)
    assert ds.lengths.min() == 550 and ds.lengths.max() == 3787
    assert np.all((ds.lengths >= 550) & (ds.lengths <= 3787))
    ds.validate()
    json.dumps(ds.metadata())


@pytest.mark.slow
def test_oil_bayiz_full(oil) -> None:
    ds = oil
    assert len(ds) == 548 and ds.fs == 25.0 and ds.n_force_channels == 5
    assert all(e.forces.shape == (470, 5) and e.kinematics.shape == (470, 3) for e in ds.events)
    split = ds.provenance["published_split"]
    assert split["train"] == list(range(512)) and split["test"] == list(range(512, 548))
    ds.validate()
    json.dumps(ds.metadata())


def _same_events(a, b) -> None:
    assert len(a) == len(b)
    for x, y in zip(a.events, b.events):
        assert np.array_equal(x.forces, y.forces) and np.array_equal(x.kinematics, y.kinematics)
        assert x.params == y.params


@pytest.mark.slow
def test_same_seed_gives_identical_arrays(oil) -> None:
    """Two bench-air builds with one seed (8 events of the default config) are identical, and the
    dataset cache (built on first use by whichever process asked first, read back from its .npz)
    holds this process's oil-bayiz build."""
    small = replace(bench_air.BenchAirConfig(), n_events=8)
    _same_events(bench_air.build(small, seed=3407), bench_air.build(small, seed=3407))
    _same_events(oil, open_dataset("oil-bayiz", seed=3407))


@pytest.mark.slow
def test_another_seed_gives_different_data(oil) -> None:
    other = build_dataset("oil-bayiz", seed=3408)
    assert all(np.array_equal(a.kinematics, b.kinematics) for a, b in zip(oil.events, other.events))
    assert not any(np.array_equal(a.forces, b.forces) for a, b in zip(oil.events, other.events))


def test_registry_config_and_names() -> None:
    assert DATASET_NAMES == ("bench-air", "oil-bayiz", "bench-air-control", "bench-air-split")
    configs = [dataset_config(name) for name in DATASET_NAMES]
    for cfg in configs:
        assert cfg["simulator_version"] == SIM_VERSION
        json.dumps(cfg, sort_keys=True)
    assert configs[0] != configs[1] and configs[0]["config"] != configs[2]["config"] != configs[3]["config"]
    assert configs[1]["kinematics_sha256"].startswith("ab298181")
    with pytest.raises(FlapinvError, match="bench-air, oil-bayiz, bench-air-control, bench-air-split"):
        build_dataset("nope")
    with pytest.raises(FlapinvError):
        dataset_config("nope")
