"""bench-air builder on small configs: structure, parameter design, determinism, validation."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from flapinv.errors import FlapinvError
from flapinv.sim.bench_air import BenchAirConfig, build, draw_parameters

SMALL = BenchAirConfig(n_events=4, min_length=550, max_length=700)


@pytest.fixture(scope="module")
def small():
    return build(SMALL, seed=7)


@pytest.mark.slow
def test_small_build_structure(small) -> None:
    ds = small
    assert ds.name == "bench-air" and ds.fs == 5000.0 and len(ds) == 4
    assert ds.force_channels == ["F1", "F2", "F3", "F4"] and ds.force_units == ["N"] * 4
    assert ds.kinematic_channels == ["stroke", "elevation", "pitch"]
    for ev in ds.events:
        assert ev.forces.shape[1] == 4 and ev.kinematics.shape[1] == 3
        assert ev.forces.shape[0] == ev.params["length"]
        assert 550 <= ev.n_samples <= 700
        assert ev.forces.dtype == np.float32
    assert ds.lengths.max() == 700  # the slowest event is stretched to max_length
    json.dumps(ds.provenance)
    json.dumps([e.params for e in ds.events])
    # Forces of the order of the QS estimate (mN) and angles of tens of degrees.
    f = np.concatenate([e.forces for e in ds.events])
    assert 1e-4 < np.abs(f).max() < 0.1
    k = np.concatenate([e.kinematics for e in ds.events])
    assert 0.2 < np.abs(k[:, 0]).max() <= np.pi / 6 + 0.05 and np.abs(k[:, 2]).max() > 0.1


@pytest.mark.slow
def test_other_seed_gives_other_data(small) -> None:
    # (Same seed → identical arrays is checked on the full datasets in test_sim_datasets.py.)
    other = build(SMALL, seed=8)
    assert not any(np.array_equal(a.forces[:500], b.forces[:500]) for a, b in zip(small.events, other.events))


def test_design_covers_the_ranges_and_hits_the_length_bounds() -> None:
    cfg = BenchAirConfig()
    p = draw_parameters(cfg, 3407)
    assert p["length"].min() == 550 and p["length"].max() == 3787
    assert np.all((p["n_wingbeats"] >= 2.0 - 1e-9) | (p["length"] == cfg.min_length))
    assert np.all(p["n_wingbeats"] <= 6.0 + 1e-9)
    for key in ("freq_hz", "bw_k", "stroke_amplitude"):
        lo, hi = getattr(cfg, key)
        v = p[key]
        assert lo <= v.min() and v.max() <= hi
        # Latin hypercube: exactly one point in each of the n equal strata.
        strata = np.floor((v - lo) / (hi - lo) * cfg.n_events).astype(int)
        assert sorted(np.clip(strata, 0, cfg.n_events - 1)) == list(range(cfg.n_events))
    assert np.all((cfg.k_psi[0] <= p["k_psi"]) & (p["k_psi"] <= cfg.k_psi[1]))
    assert set(np.unique(p["lag"])) <= {0, 1, 2}


def test_sensor_ranges_do_not_change_the_physics_draws() -> None:
    a = draw_parameters(BenchAirConfig(n_events=10), 1)
    b = draw_parameters(BenchAirConfig(n_events=10, noise=(0.0, 0.0), k_cell=(2e5, 2e5)), 1)
    for key in ("freq_hz", "bw_k", "k_psi", "k_theta", "c_rd", "rod_mass"):
        assert np.array_equal(a[key], b[key])


def test_invalid_config_is_rejected() -> None:
    with pytest.raises(FlapinvError, match="substeps"):
        BenchAirConfig(substeps=5)
    with pytest.raises(FlapinvError, match="freq_hz"):
        BenchAirConfig(freq_hz=(20.0, 5.0))
    with pytest.raises(FlapinvError, match="bw_k"):
        BenchAirConfig(bw_k=(0.0, 1.5))


@pytest.mark.slow
def test_wagner_lag_lowers_the_circulatory_force() -> None:
    # Jones' Φ(s) ≤ 1: lagged circulation can only reduce the force build-up after reversals.
    from flapinv.sim.bench_air import simulate

    cfg = BenchAirConfig(
        n_events=1,
        min_length=600,
        max_length=600,
        freq_hz=(18.0, 18.0),
        wake_amplitude=(0.0, 0.0),
        hit_length_bounds=False,
    ).without_sensor_errors()
    plain = simulate(cfg, 4, record_truth=True)
    lagged = simulate(dataclasses.replace(cfg, wagner=True), 4, record_truth=True)
    rms = [float(np.sqrt(np.mean(r.truth["fluid_force"][:, 0, 2] ** 2))) for r in (plain, lagged)]
    assert 0.5 * rms[0] < rms[1] < 0.98 * rms[0]
