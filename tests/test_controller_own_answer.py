"""The learned row flies the model's own answer, so the closed loop measures the model: a stand-in
that answers the true kinematics flies like the lookup table, one that answers the training mean
is told apart from a real model by the under-trained control's ratio, the split-cycle δ is decoded
by the stroke formula, and the trainer's control and angle-weighted loss do what they say."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from flapinv.controller.characterization import TrainingRanges
from flapinv.controller.inverse import LearnedInverse, ModelInfo
from flapinv.controller.sim.characterize import swept_chain
from flapinv.controller.sim.simulate import SimOptions, run
from flapinv.controller.split_cycle import SplitDecoder, first_harmonic_gain, harmonic_feature, split_stroke
from flapinv.sim.kinematics import berman_wang_angle
from flapinv.train.config import TrainConfig
from flapinv.train.control import NOT_IN_LOOP_RATIO, control_config, in_the_loop
from flapinv.train.trainer import make_criterion

PHASES = np.asarray(LearnedInverse.PHASES)


def stand_in_chain(shrink: float | None):
    """The pair's chain flown by a stand-in model that answers, for each wing, the steady stroke of
    the template amplitude of its lift target shrunk by ``shrink`` towards the envelope's middle
    (1: the true kinematics, lagging a tenth of a wingbeat), or (None) the training mean of every
    angle, whatever the window."""
    chain = swept_chain("pair", "lookup")
    char = chain.characterization
    ranges = TrainingRanges.from_provenance(None)
    info = ModelInfo("test", "stand-in", ("F1", "F2", "F3", "F4"), ("N",) * 4, 5000.0, 512, 0, "t", ranges)
    asked: dict[str, np.ndarray] = {}

    def answer(windows: np.ndarray) -> np.ndarray:
        lifts = asked["lifts"]
        out = np.zeros((len(lifts), len(PHASES), 3))
        if shrink is not None:
            amp = np.interp(lifts, char.lifts, char.amplitudes)
            middle = 0.5 * (char.amplitudes[0] + char.amplitudes[-1])
            amp = middle + shrink * (amp - middle)
            out[:, :, 0] = berman_wang_angle(PHASES[None, :] - 0.1, 1.0, char.bw_k, amp[:, None])
        assert len(windows) == out.shape[0] * out.shape[1]
        return out.reshape(-1, 3)

    policy = LearnedInverse(SimpleNamespace(info=info), chain.windows, chain.table, predictor=answer)
    command = policy.command

    def asking(lifts, offsets, t_beat, splits=None):
        asked["lifts"] = np.asarray(lifts, dtype=np.float64)
        return command(lifts, offsets, t_beat, splits)

    policy.command = asking  # type: ignore[method-assign]
    return dataclasses.replace(chain, policy=policy)


def hover(chain=None) -> tuple[float, float]:
    m = run(SimOptions(scenario="hover", controller="lookup" if chain is None else "learned"), chain=chain).metrics
    return m["wrench"]["tracking_error"], m["attitude"]["angle_rms_deg"]


def test_a_stand_in_answering_the_true_kinematics_flies_like_the_table() -> None:
    table = hover()
    truth = hover(stand_in_chain(1.0))
    assert truth[0] == pytest.approx(table[0], rel=0.05) and truth[1] == pytest.approx(table[1], rel=0.05)


def test_a_stand_in_answering_the_training_mean_is_reported_as_not_in_the_loop() -> None:
    weak = hover(stand_in_chain(0.3))  # a control that has learned little: the answer shrunk to 30 %
    mean = hover(stand_in_chain(None))
    truth = hover(stand_in_chain(1.0))
    ratio, verdict = in_the_loop(mean[0], weak[0])
    assert verdict == "model not in the loop" and ratio < NOT_IN_LOOP_RATIO
    ratio, verdict = in_the_loop(truth[0], weak[0])
    assert verdict == "model in the loop" and ratio >= 3.0


@pytest.mark.parametrize("split", [-0.3, -0.12, 0.0, 0.2, 0.3])
@pytest.mark.parametrize("shift", [0.0, 0.037, 0.41])
def test_the_own_answer_decodes_a_split_stroke_by_its_formula(split: float, shift: float) -> None:
    k, amp = 0.5, math.radians(47.0)
    phi = amp * split_stroke(PHASES + shift, k, split)[None, :]
    decoded = SplitDecoder.kinematic(k, PHASES).split(harmonic_feature(phi, PHASES))
    assert decoded[0] == pytest.approx(split, abs=0.015)
    c1 = abs(phi[0] @ np.exp(-2j * np.pi * PHASES)) * 2.0 / len(PHASES)
    assert 2.0 * c1 / first_harmonic_gain(k, np.array([split]))[0] == pytest.approx(amp, rel=0.01)


def test_the_control_config_trains_one_epoch_on_a_256th_of_the_windows() -> None:
    cfg = TrainConfig(n_epochs=30, stride=32, warmup_epochs=2.0, seed=7, learning_rate=0.003, ema_decay=0.999)
    ctl = control_config(cfg)
    assert (ctl.n_epochs, ctl.stride, ctl.seed, ctl.learning_rate) == (1, 256, 7, 0.003)
    assert ctl.ema_decay == 0.0  # its last step's weights, not an average that barely left the initial ones
    ctl.validate()


def test_the_angle_weighted_loss_is_the_plain_loss_at_equal_weights_and_ignores_a_zero_weight() -> None:
    gen = torch.Generator().manual_seed(0)
    pred, target = torch.randn(5, 1, 3, generator=gen), torch.randn(5, 1, 3, generator=gen)
    plain = make_criterion("L1Loss")(pred, target)
    assert float(make_criterion("L1Loss", (2.0, 2.0, 2.0))(pred, target)) == pytest.approx(float(plain), rel=1e-6)
    stroke_only = make_criterion("L1Loss", (1.0, 0.0, 0.0))(pred, target)
    assert float(stroke_only) == pytest.approx(float((pred - target)[..., 0].abs().mean()), rel=1e-6)
    moved = target.clone()
    moved[..., 1:] += 5.0
    assert float(make_criterion("L1Loss", (1.0, 0.0, 0.0))(pred, moved)) == pytest.approx(float(stroke_only))
