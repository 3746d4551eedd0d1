"""The closed loop end to end with a tiny trained model: outputs, determinism, NaN fallback,
bad input, and the ``flapinv simulate`` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flapinv.cli.argtypes import OneLineParser
from flapinv.cli.main import run_cli
from flapinv.controller import cli as controller_cli
from flapinv.controller.inverse import open_model
from flapinv.controller.sim.simulate import SimOptions, run, write_outputs
from flapinv.errors import FlapinvError
from flapinv.train.config import config_from_dict
from flapinv.train.trainer import train

from conftest import make_toy_dataset

TINY = {
    "enc_embedding_size": 4,
    "enc_hidden_size": 8,
    "dec_embedding_size": 4,
    "dec_hidden_size": 8,
    "asl": {"freq_threshold": 200.0},
}


def _train(folder: Path, fs: float) -> Path:
    ds = make_toy_dataset(n_events=12, seed=1, fs=fs)
    cfg = config_from_dict(
        dict(
            dataset="toy",
            feature_win=32,
            target_win=1,
            stride=8,
            eval_stride=8,
            batch_size=64,
            n_epochs=1,
            patience=5,
            model_args=TINY,
            learning_rate=0.01,
        )
    )
    train(cfg, ds, folder, progress=False)
    return folder


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """A tiny model trained on force channels F1–F4 in N at the vehicle's 5 kHz."""
    return _train(tmp_path_factory.mktemp("runs") / "tiny", 5000.0)


@pytest.fixture(scope="module")
def tiny_model(tiny_run: Path):
    model = open_model(tiny_run)
    model.load()
    return model


SHORT = dict(duration=0.25, spinup_beats=6)


def test_hover_with_the_learned_model_writes_metrics_series_and_plots(tiny_model, tmp_path: Path) -> None:
    res = run(SimOptions(scenario="hover", controller="learned", **SHORT), tiny_model)
    paths = write_outputs(res, tmp_path)
    names = {p.name for p in paths}
    assert {"metrics.json", "wingbeats.csv", "timeseries.npz", "attitude.png", "wrench.png", "wing_angles.png"} <= names
    m = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("wrench", "attitude", "settling_time_s", "saturation", "allocation", "policy", "speed"):
        assert key in m
    assert m["allocation"]["solve_us_p50"] > 0 and m["allocation"]["solve_us_p99"] >= m["allocation"]["solve_us_p50"]
    assert m["policy"]["calls"] == m["wingbeats"] and "predicted_vs_plant_mae_deg" in m["policy"]
    assert len((tmp_path / "wingbeats.csv").read_text().splitlines()) == m["wingbeats"] + 1
    assert tiny_model.backend_used in ("onnxruntime", "torch")


def test_same_seed_gives_identical_runs_and_another_seed_does_not(tiny_model) -> None:
    a = run(SimOptions(scenario="step-roll", controller="learned", seed=4, **SHORT), tiny_model)
    b = run(SimOptions(scenario="step-roll", controller="learned", seed=4, **SHORT), tiny_model)
    c = run(SimOptions(scenario="step-roll", controller="learned", seed=5, **SHORT), tiny_model)
    for key in a.series:
        np.testing.assert_array_equal(a.series[key], b.series[key])
    for key in ("command", "achieved", "lift", "strokes", "predicted"):
        np.testing.assert_array_equal(a.beats[key], b.beats[key])
    assert not np.array_equal(a.series["euler"], c.series["euler"])


def test_onnxruntime_backend_matches_pytorch(tiny_run: Path) -> None:
    fast, slow = open_model(tiny_run, "onnxruntime"), open_model(tiny_run, "torch")
    fast.load()
    slow.load()
    windows = (np.random.default_rng(0).standard_normal((4, 32, 4)) * 1e-3).astype(np.float32)
    assert slow.backend_used == "torch"
    np.testing.assert_allclose(fast.predict(windows), slow.predict(windows), atol=1e-5)


def test_nan_from_the_model_falls_back_is_counted_and_the_flight_continues(tiny_model) -> None:
    calls = {"n": 0}

    def flaky(windows: np.ndarray) -> np.ndarray:
        calls["n"] += 1
        out = tiny_model.predict(windows)
        if calls["n"] % 3 == 0:
            out[:2] = np.nan  # the first wing's two windows
        return out

    res = run(SimOptions(scenario="hover", controller="learned", **SHORT), tiny_model, predictor=flaky)
    m = res.metrics
    assert m["policy"]["nan_fallbacks"] > 0
    assert m["policy"]["nan_fallbacks"] == int(res.beats["policy_fallback"].sum())
    assert res.beats["policy_fallback"][:, 1].sum() == 0
    assert m["wingbeats"] == int(round(0.25 * 12)) and np.isfinite(res.series["euler"]).all()
    lo, hi = np.radians(30.0), np.radians(60.0)
    assert np.all((res.beats["strokes"][:, :, 0] >= lo - 1e-12) & (res.beats["strokes"][:, :, 0] <= hi + 1e-12))


def test_a_model_with_other_force_channels_is_refused(tmp_path: Path) -> None:
    run_dir = _train(tmp_path / "slow", 1000.0)
    model = open_model(run_dir)
    with pytest.raises(FlapinvError, match="do not match the vehicle's wing units"):
        run(SimOptions(scenario="hover", controller="learned", **SHORT), model)


def _cli(argv: list[str]) -> int:
    """The simulate verb as ``flapinv`` parses it: option errors exit 2 with one line too."""
    parser = OneLineParser(prog="flapinv")
    sub = parser.add_subparsers(dest="command", required=True)
    controller_cli.register(sub)
    try:
        return run_cli(parser.parse_args(argv))
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["simulate", "--scenario", "loop-the-loop"], "unknown scenario 'loop-the-loop'"),
        (["simulate", "--controller", "magic"], "unknown controller 'magic'"),
        (["simulate", "--vehicle", "blimp"], "unknown vehicle 'blimp'"),
        (["simulate", "--duration", "nan"], "--duration: 'nan' is not a finite number"),
        (["simulate", "--controller", "learned"], "needs a model"),
        (["simulate", "--model", "/nonexistent/run"], "neither a run directory"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv: list[str], message: str, capsys) -> None:
    assert _cli(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("flapinv: error: ") and message in err and "\n" not in err


def test_cli_comparison_writes_table_with_its_command(tiny_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    rc = _cli(
        [
            "simulate",
            "--scenario",
            "hover",
            "--controller",
            "all",
            "--model",
            str(tiny_run),
            "--duration",
            "0.2",
            "--out",
            str(out),
            "--no-plots",
        ]
    )
    assert rc == 0
    table = (out / "comparison.md").read_text()
    assert "flapinv simulate --scenario hover --controller all" in table
    for name in ("learned", "qs-inversion", "lookup"):
        assert f"| hover | {name} |" in table
        assert (out / f"hover-{name}" / "metrics.json").is_file()


def test_non_finite_wrench_command_is_an_error() -> None:
    with pytest.raises(FlapinvError, match="unknown scenario"):
        run(SimOptions(scenario="hover-ish"))
    with pytest.raises(FlapinvError, match="--duration"):
        run(SimOptions(scenario="hover", controller="lookup", duration=float("inf")))
