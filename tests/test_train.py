"""Training, resume and evaluation on a small learnable dataset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from safetensors.torch import load_file

from flapinv.errors import FlapinvError
from flapinv.train.config import TrainConfig, config_from_dict, load_config
from flapinv.train.evaluate import evaluate_run
from flapinv.train.trainer import train

SMALL_MODEL = {
    "enc_embedding_size": 8,
    "enc_hidden_size": 16,
    "dec_embedding_size": 8,
    "dec_hidden_size": 16,
    "asl": {"freq_threshold": 100.0},
}


def small_config(**over) -> TrainConfig:
    base = dict(
        dataset="toy",
        feature_win=32,
        target_win=1,
        stride=2,
        eval_stride=2,
        batch_size=32,
        n_epochs=6,
        patience=10,
        model_args=SMALL_MODEL,
        learning_rate=0.01,
    )
    base.update(over)
    return config_from_dict(base)


class Crash(RuntimeError):
    pass


@pytest.mark.slow
def test_train_writes_run_dir_and_beats_training_mean(toy_dataset, tmp_path: Path) -> None:
    run = tmp_path / "run"
    res = train(small_config(), toy_dataset, run, progress=False)
    for name in ("config.json", "data.json", "normalizers.json", "model.safetensors", "metrics.jsonl"):
        assert (run / name).is_file(), name
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == list(range(1, res.epochs_run + 1))
    assert rows[-1]["train_loss"] < rows[0]["train_loss"]
    assert res.best_val_loss == pytest.approx(min(r["val_loss"] for r in rows))
    out = evaluate_run(run, toy_dataset, "test", latency_repeats=5)
    assert out["events"] == len(json.loads((run / "data.json").read_text())["split"]["test"])
    assert out["mae_median"] <= max(e["mae"] for e in out["per_event"])
    assert out["mae_mean"] < 0.5 * out["baseline_train_mean"]["mae_mean"]
    assert out["n_parameters"] > 0 and out["latency_batch1"]["p50_ms"] > 0


@pytest.mark.slow
def test_killed_run_resumes_to_identical_weights(toy_dataset, tmp_path: Path) -> None:
    cfg = small_config(n_epochs=4)
    train(cfg, toy_dataset, tmp_path / "straight", progress=False)

    def crash(epoch: int, batch: int) -> None:
        if epoch == 3 and batch == 2:
            raise Crash

    with pytest.raises(Crash):
        train(cfg, toy_dataset, tmp_path / "killed", progress=False, on_batch=crash)
    state = json.loads((tmp_path / "killed" / "state" / "trainer.json").read_text())
    assert state["epoch"] == 2 and not state["finished"]
    train(cfg, toy_dataset, tmp_path / "killed", resume=True, progress=False)
    a = load_file(str(tmp_path / "straight" / "model.safetensors"))
    b = load_file(str(tmp_path / "killed" / "model.safetensors"))
    assert a.keys() == b.keys()
    for key in a:
        assert np.array_equal(a[key].numpy(), b[key].numpy()), key
    assert (tmp_path / "straight" / "metrics.jsonl").read_text().count("\n") == 4


@pytest.mark.slow
def test_early_stopping_counts_epochs_without_real_improvement(toy_dataset, tmp_path: Path) -> None:
    res = train(
        small_config(n_epochs=20, patience=2, patience_tolerance=10.0), toy_dataset, tmp_path / "r", progress=False
    )
    # epoch 1 improves on "no model yet"; epochs 2 and 3 cannot beat it by 10 rad → stop after 3
    assert res.stopped_early and res.epochs_run == 3


@pytest.mark.slow
def test_same_seed_same_weights_other_seed_differs(toy_dataset, tmp_path: Path) -> None:
    cfg = small_config(n_epochs=1)
    train(cfg, toy_dataset, tmp_path / "a", progress=False)
    train(cfg, toy_dataset, tmp_path / "b", progress=False)
    train(small_config(n_epochs=1, seed=1), toy_dataset, tmp_path / "c", progress=False)
    a, b, c = (load_file(str(tmp_path / n / "model.safetensors")) for n in "abc")
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)
    assert any(not np.array_equal(a[k].numpy(), c[k].numpy()) for k in a)


def test_fast_and_reference_recurrence_train_the_same_weights(toy_dataset, tmp_path: Path) -> None:
    """``recurrence = "fast"`` and ``"reference"`` (nn.GRU, the default) take the same steps up to
    float rounding: after 2 epochs (≈ 10 Adam steps at lr 0.01) the weights agree within 1e-4."""
    weights = {}
    for recurrence in ("fast", "reference"):
        train(small_config(n_epochs=2, recurrence=recurrence), toy_dataset, tmp_path / recurrence, progress=False)
        weights[recurrence] = load_file(str(tmp_path / recurrence / "model.safetensors"))
    assert weights["fast"].keys() == weights["reference"].keys()
    diff = max(float((weights["fast"][k] - weights["reference"][k]).abs().max()) for k in weights["fast"])
    assert diff < 1e-4, diff


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        ({"feature_wim": 3}, "unknown key 'feature_wim'"),
        ({"feature_win": "512"}, "'feature_win'"),
        ({"batch_size": 1.5}, "'batch_size'"),
        ({"criterion_name": "L3Loss"}, "criterion_name"),
        ({"model_args": {"enc_hidden_sise": 3}}, "enc_hidden_sise"),
        ({"lr_schedule": "step"}, "lr_schedule"),
        ({"ema_decay": 1.0}, "ema_decay"),
        ({"augment_gain": 1.5}, "augment_gain"),
        ({"warmup_epochs": 50.0}, "warmup_epochs"),
        ({"grad_clip_norm": -1.0}, "grad_clip_norm"),
        ({"recurrence": "cudnn"}, "recurrence"),
    ],
)
def test_bad_config_is_a_one_line_error(toy_dataset, tmp_path: Path, raw: dict, message: str) -> None:
    with pytest.raises(FlapinvError) as err:
        cfg = config_from_dict({"feature_win": 32, **raw})
        train(cfg, toy_dataset, tmp_path / "r", progress=False)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_an_empty_validation_split_is_named_with_its_fix(toy_dataset, tmp_path: Path) -> None:
    """16 toy events: 5 % validation is int(0.8) = 0 events."""
    with pytest.raises(FlapinvError) as err:
        train(small_config(val_percent=0.05), toy_dataset, tmp_path / "r", progress=False)
    assert "the val split holds none of the dataset's 16 events; raise val_percent" in str(err.value)
    assert "\n" not in str(err.value) and not (tmp_path / "r" / "model.safetensors").exists()


def test_window_longer_than_every_event_is_an_error(toy_dataset, tmp_path: Path) -> None:
    with pytest.raises(FlapinvError, match="feature_win"):
        train(small_config(feature_win=10_000), toy_dataset, tmp_path / "r", progress=False)


def test_shipped_configs_load_with_and_without_quick_preset() -> None:
    for path in sorted(Path(__file__).parents[1].glob("configs/*.toml")):
        full, quick = load_config(path), load_config(path, preset="quick")
        assert quick.n_epochs < full.n_epochs and quick.stride > full.stride, path
        # the quick preset may add the decimating front end (the recipe), never change the model
        assert full.model_args == {
            k: v for k, v in quick.model_args.items() if k != "decimation" or "decimation" in full.model_args
        }, path
        if "decimation" in quick.model_args and "decimation" not in full.model_args:
            paper = load_config(path, preset="paper-quick")  # the official recipe at the same budget
            assert paper.model_args == full.model_args and paper.n_epochs == quick.n_epochs, path
            assert (paper.stride, paper.batch_size) == (quick.stride, quick.batch_size), path


def test_preset_model_args_tables_merge_key_by_key_into_the_config() -> None:
    from flapinv.train.config import config_from_dict

    raw = {
        "dataset": "bench-air",
        "model_args": {"enc_hidden_size": 13, "decimation": {"factor": 12, "cutoff": 0.6}},
        "presets": {"q": {"n_epochs": 2, "model_args": {"decimation": {"remove_mean": True}}}},
    }
    cfg = config_from_dict(raw, preset="q")
    assert cfg.model_args == {"enc_hidden_size": 13, "decimation": {"factor": 12, "cutoff": 0.6, "remove_mean": True}}
    assert config_from_dict(raw).model_args["decimation"] == {"factor": 12, "cutoff": 0.6}


def test_learning_rate_warms_up_linearly_then_follows_the_cosine_to_zero() -> None:
    from flapinv.train.trainer import learning_rate

    cfg = small_config(n_epochs=4, learning_rate=0.01, lr_schedule="cosine", warmup_epochs=1.0)
    lrs = [learning_rate(cfg, step, 10) for step in range(40)]
    assert lrs[:10] == pytest.approx([0.001 * (k + 1) for k in range(10)])
    assert lrs[10] == pytest.approx(0.01) and lrs[-1] < 1e-4
    assert all(a >= b for a, b in zip(lrs[10:], lrs[11:], strict=False))
    assert learning_rate(cfg, 25, 10) == pytest.approx(0.005, rel=0.03)  # half-way through the decay
    assert {learning_rate(small_config(), s, 10) for s in (0, 5, 39)} == {0.01}


@pytest.mark.slow
def test_killed_run_with_weight_average_resumes_to_identical_weights(toy_dataset, tmp_path: Path) -> None:
    cfg = small_config(n_epochs=3, ema_decay=0.9, lr_schedule="cosine", warmup_epochs=0.5, grad_clip_norm=1.0)
    train(cfg, toy_dataset, tmp_path / "straight", progress=False)

    def crash(epoch: int, batch: int) -> None:
        if epoch == 2 and batch == 1:
            raise Crash

    with pytest.raises(Crash):
        train(cfg, toy_dataset, tmp_path / "killed", progress=False, on_batch=crash)
    train(cfg, toy_dataset, tmp_path / "killed", resume=True, progress=False)
    a = load_file(str(tmp_path / "straight" / "model.safetensors"))
    b = load_file(str(tmp_path / "killed" / "model.safetensors"))
    for key in a:
        assert np.array_equal(a[key].numpy(), b[key].numpy()), key
    plain = small_config(n_epochs=3, lr_schedule="cosine", warmup_epochs=0.5, grad_clip_norm=1.0)
    train(plain, toy_dataset, tmp_path / "plain", progress=False)
    c = load_file(str(tmp_path / "plain" / "model.safetensors"))
    assert any(not np.array_equal(a[k].numpy(), c[k].numpy()) for k in a)  # the average is what was saved
