"""Load-cell offset/drift augmentation: sizes in sensor units, time direction, determinism."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file

from flapinv.data.normalize import Normalizer
from flapinv.errors import FlapinvError
from flapinv.train.augment import SensorAugment
from flapinv.train.config import config_from_dict
from flapinv.train.trainer import train


def _normalizer(scale: list[float]) -> Normalizer:
    n = Normalizer("zscore")
    n.fit(np.random.default_rng(0).standard_normal((500, len(scale))) * np.asarray(scale))
    return n


@pytest.mark.parametrize("reverse", [False, True])
def test_offsets_and_ramps_have_their_sizes_in_sensor_units_and_run_oldest_to_newest(reverse: bool) -> None:
    norm = _normalizer([2e-3, 5e-3, 1e-2])
    aug = SensorAugment(3e-3, 1e-3, norm, 64, reverse, seed=7)
    x = np.zeros((256, 64, 3), np.float32)
    raw = aug(x, 1, 0) * norm.scale.astype(np.float32)  # back to newtons
    if reverse:
        raw = raw[:, ::-1, :]
    offset, ramp = raw[:, 0, :], raw[:, -1, :] - raw[:, 0, :]
    assert np.abs(offset).max() <= 3e-3 * (1 + 1e-5) and np.abs(offset).max() > 2.5e-3
    assert np.abs(ramp).max() <= 1e-3 * (1 + 1e-4) and np.abs(ramp).max() > 0.8e-3
    straight = raw[:, 0:1, :] + ramp[:, None, :] * np.linspace(0, 1, 64)[None, :, None]
    np.testing.assert_allclose(raw, straight, atol=1e-8)
    assert abs(offset.mean()) < 3e-4 and abs(ramp.mean()) < 1e-4


def test_draws_repeat_per_epoch_and_batch_and_differ_otherwise() -> None:
    aug = SensorAugment(1e-3, 1e-3, _normalizer([1e-3] * 4), 16, True, seed=1)
    x = np.ones((8, 16, 4), np.float32)
    np.testing.assert_array_equal(aug(x, 2, 3), aug(x, 2, 3))
    assert not np.array_equal(aug(x, 2, 3), aug(x, 2, 4)) and not np.array_equal(aug(x, 2, 3), aug(x, 3, 3))
    np.testing.assert_array_equal(x, 1.0)


def test_per_event_normalizers_and_negative_sizes_are_refused() -> None:
    per_event = Normalizer("zscore", global_normalizer=False)
    per_event.fit([np.ones((10, 2))])
    assert not SensorAugment(0.0, 0.0, per_event, 8, True, 0).active
    with pytest.raises(FlapinvError, match="global features normalizer"):
        SensorAugment(1e-3, 0.0, per_event, 8, True, 0)
    with pytest.raises(FlapinvError, match="augment_ramp"):
        config_from_dict({"augment_ramp": -1.0}).validate()


def test_augmented_training_is_deterministic_and_changes_the_weights(toy_dataset, tmp_path: Path) -> None:
    base = config_from_dict(
        dict(
            dataset="toy",
            feature_win=32,
            target_win=1,
            stride=8,
            batch_size=32,
            n_epochs=1,
            model_args={
                "enc_embedding_size": 4,
                "enc_hidden_size": 8,
                "dec_embedding_size": 4,
                "dec_hidden_size": 8,
                "asl": {"freq_threshold": 200.0},
            },
        )
    )
    aug = dataclasses.replace(base, augment_offset=0.2, augment_ramp=0.1)
    weights = {}
    for name, cfg in (("a", aug), ("b", aug), ("plain", base)):
        train(cfg, toy_dataset, tmp_path / name, progress=False)
        weights[name] = load_file(str(tmp_path / name / "model.safetensors"))
    assert all(np.array_equal(weights["a"][k], weights["b"][k]) for k in weights["a"])
    assert any(not np.array_equal(weights["a"][k], weights["plain"][k]) for k in weights["a"])


def test_gain_errors_scale_the_raw_reading_and_noise_has_its_sigma_in_sensor_units() -> None:
    norm = _normalizer([2e-3, 5e-3, 1e-2])
    shift, scale = norm.shift.astype(np.float32), norm.scale.astype(np.float32)
    raw = np.random.default_rng(1).standard_normal((512, 16, 3)).astype(np.float32) * scale + shift
    x = (raw - shift) / scale
    gained = SensorAugment(0.0, 0.0, norm, 16, True, seed=3, gain=0.05)(x, 2, 0) * scale + shift
    ratio = gained / raw  # one gain per window and channel, inside 1 ± 0.05
    np.testing.assert_allclose(ratio, ratio[:, :1, :].repeat(16, axis=1), rtol=1e-3)
    assert 0.95 - 1e-4 <= ratio.min() and ratio.max() <= 1.05 + 1e-4 and ratio.max() - ratio.min() > 0.09
    noisy = SensorAugment(0.0, 0.0, norm, 16, True, seed=3, noise=1e-3)(x, 2, 0) * scale + shift
    assert np.std(noisy - raw) == pytest.approx(1e-3, rel=0.05)


def test_a_rank_draws_its_rows_of_the_global_batch() -> None:
    norm = _normalizer([2e-3, 5e-3, 1e-2])
    aug = SensorAugment(3e-3, 1e-3, norm, 32, True, seed=5, noise=1e-3, gain=0.02)
    x = np.random.default_rng(2).standard_normal((10, 32, 3)).astype(np.float32)
    whole = aug(x, 4, 7)
    rows = slice(6, 10)
    np.testing.assert_array_equal(aug(x[rows], 4, 7, rows=rows, batch_len=10), whole[rows])
