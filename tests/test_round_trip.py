"""The force round trip: prescribed-kinematics replay against the simulator, zero for the truth,
the size of a known bias, and ``evaluate_run(round_trip=True)`` end to end."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from flapinv.errors import FlapinvError
from flapinv.sim import bench_air as ba
from flapinv.sim.replay import WingLoads, replay, rig_config, wingbeat_means
from flapinv.train.config import config_from_dict
from flapinv.train.evaluate import evaluate_run, markdown_report
from flapinv.train.round_trip import event_round_trip
from flapinv.train.trainer import train

from conftest import make_toy_dataset


def _clean() -> ba.BenchAirConfig:
    return dataclasses.replace(
        ba.BenchAirConfig().without_sensor_errors(),
        n_events=3,
        min_length=1500,
        max_length=2500,
        wake_amplitude=(0.0, 0.0),
        freq_hz=(10.0, 14.0),
    )


@pytest.fixture(scope="module")
def clean_sim() -> ba.BenchAirResult:
    return ba.simulate(_clean(), seed=2, record_truth=True)


def _params(res: ba.BenchAirResult, i: int) -> dict:
    return {k: np.asarray(v)[i] for k, v in res.params.items()}


def test_replaying_the_true_kinematics_gives_the_simulators_wingbeat_mean_fluid_force(clean_sim) -> None:
    cfg = _clean()
    for i in range(cfg.n_events):
        length, f = int(clean_sim.params["length"][i]), float(clean_sim.params["freq_hz"][i])
        loads = replay(clean_sim.truth["true_kinematics"][:length, i], cfg.fs, _params(clean_sim, i), cfg)
        skip = int(round(cfg.fs / f))
        mine = wingbeat_means(WingLoads(loads.fluid[skip:], loads.fluid[skip:], loads.fluid[skip:]), cfg.fs, f)[0]
        sim = clean_sim.truth["fluid_force"][skip:length, i]
        theirs = wingbeat_means(WingLoads(sim, sim, sim), cfg.fs, f)[0]
        scale = np.abs(theirs).max()
        np.testing.assert_allclose(mine[:-1], theirs[:-1], atol=0.02 * scale)


def test_the_truth_scores_zero_and_a_compressed_stroke_loses_lift(clean_sim) -> None:
    cfg = _clean()
    i = 1
    length = int(clean_sim.params["length"][i])
    times = np.arange(0, length, 16)
    true = clean_sim.kinematics[times, i][:, None, :]
    same = event_round_trip(times, true.copy(), true, cfg.fs, _params(clean_sim, i), cfg)
    assert same["wingbeats"] >= 4
    assert same["lift_error_mN"] == 0.0 and same["force_error_rel"] == 0.0 and same["moment_error_rel"] == 0.0
    biased = true.copy()
    biased[..., 0] *= 0.8
    trip = event_round_trip(times, biased, true, cfg.fs, _params(clean_sim, i), cfg)
    assert 0.2 < trip["lift_error_mN"] / trip["lift_mN"] < 0.5
    assert trip["force_error_rel"] > 0.1


def test_a_dataset_without_simulator_parameters_is_a_clear_error() -> None:
    with pytest.raises(FlapinvError, match="simulated bench-air"):
        rig_config(None)
    with pytest.raises(FlapinvError, match="rod_mass"):
        replay(np.zeros((64, 3)), 5000.0, {"c_rot": 1.0}, _clean())


def test_evaluate_reports_the_round_trip_of_a_trained_run(tmp_path: Path) -> None:
    cfg_sim = dataclasses.replace(ba.BenchAirConfig(), n_events=12, min_length=700, max_length=1200)
    ds = ba.build(cfg_sim, seed=4)
    cfg = config_from_dict(
        dict(
            dataset="sim",
            feature_win=64,
            target_win=1,
            stride=16,
            eval_stride=16,
            batch_size=64,
            n_epochs=1,
            patience=5,
            learning_rate=0.01,
            split_scheme="random",
            model_args={
                "enc_embedding_size": 4,
                "enc_hidden_size": 8,
                "dec_embedding_size": 4,
                "dec_hidden_size": 8,
                "asl": {"freq_threshold": 400.0},
            },
        )
    )
    run = tmp_path / "run"
    train(cfg, ds, run, progress=False)
    res = evaluate_run(run, ds, round_trip=True, latency_repeats=2)
    trip = res["round_trip"]
    assert trip["events"] >= 1 and trip["wingbeats"] >= 1
    assert np.isfinite(trip["lift_error_mN"]["mean"]) and trip["lift_error_mN"]["mean"] > 0
    assert all("round_trip" in e for e in res["per_event"] if e["windows"] > 40)
    assert "round trip" in markdown_report(res)
    assert "round_trip" not in evaluate_run(run, ds, latency_repeats=2)
    toy = make_toy_dataset(n_events=12, seed=1, fs=5000.0)
    toy_run = tmp_path / "toy"
    train(dataclasses.replace(cfg, dataset="toy"), toy, toy_run, progress=False)
    with pytest.raises(FlapinvError, match="simulated bench-air"):
        evaluate_run(toy_run, toy, round_trip=True, latency_repeats=2)
