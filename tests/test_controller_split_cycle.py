"""The split-cycle yaw channel: the warped stroke, its training data, the plant's yaw torque, the
allocation's yaw authority, the learned policy's δ decoding, and the attitude loop's reference-rate
feed-forward that the yaw turn needs."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from flapinv.controller.allocation import vehicle_problem
from flapinv.controller.characterization import TrainingRanges
from flapinv.controller.inverse import LearnedInverse, ModelInfo
from flapinv.controller.sim.characterize import split_sweep, swept_chain
from flapinv.controller.sim.plant import Plant, make_context, stroke_input
from flapinv.controller.split_cycle import DEFAULT_SPLITS, MAX_SPLIT, SplitDecoder, harmonic_feature
from flapinv.controller.vehicle import pair_vehicle
from flapinv.sim import bench_air as ba
from flapinv.sim.kinematics import berman_wang_angle, split_cycle_phase

DEG = math.pi / 180.0
SPLIT_RANGES = TrainingRanges.from_provenance(ba.config_dict(ba.split_config()))


@pytest.mark.parametrize("split", [-0.3, 0.0, 0.2])
def test_the_warped_phase_moves_the_lower_reversal_and_nothing_else(split: float) -> None:
    phase = np.linspace(-1.0, 3.0, 4001)
    warped = split_cycle_phase(phase, split)
    assert warped.min() >= 0.25 and warped.max() < 1.25
    q = np.mod(phase - 0.25, 1.0)
    if split == 0.0:
        np.testing.assert_allclose(warped, q + 0.25, atol=1e-15)
    one = (phase >= 0.25) & (phase < 1.25)
    assert np.all(np.diff(warped[one]) > 0)  # monotone within a wingbeat
    down = 0.5 * (1.0 + split)
    assert split_cycle_phase(0.25 + down, split) == pytest.approx(0.75, abs=1e-12)  # the lower reversal
    x = ca.SX.sym("x", 2)
    sym = ca.Function("w", [x], [split_cycle_phase(x[0], x[1], ca)])
    np.testing.assert_allclose([float(sym([p, split])) for p in phase[::97]], warped[::97], atol=1e-14)


def test_the_split_data_adds_delta_last_and_leaves_the_control_data_alone() -> None:
    control, split = ba.draw_parameters(ba.control_config(), 5), ba.draw_parameters(ba.split_config(), 5)
    assert "segment_split" not in control and set(split) - set(control) == {"segment_split"}
    for key, value in control.items():
        np.testing.assert_array_equal(value, split[key])
    d = split["segment_split"]
    assert d.min() >= -0.35 and d.max() <= 0.35 and np.ptp(d) > 0.4
    assert SPLIT_RANGES.has_splits and SPLIT_RANGES.split_cycle == (-0.35, 0.35)
    assert not TrainingRanges.from_provenance(ba.config_dict(ba.control_config())).has_splits
    assert all(SPLIT_RANGES.split_cycle[0] <= s <= SPLIT_RANGES.split_cycle[1] for s in DEFAULT_SPLITS)


def test_the_scheduled_split_stroke_is_berman_wang_at_the_warped_phase() -> None:
    cfg = ba.split_config()
    p = ba.draw_parameters(cfg, 1)
    for key in ("segment_amplitude", "segment_offset", "segment_split"):
        p[key][:] = p[key][:, :1]
    t = np.linspace(1.0, 1.4, 801)[:, None]  # after the fade-in
    got = ba.scheduled_command(t, p, cfg.ramp_cycles / p["freq_hz"], cfg.transition_cycles)
    f, delta = p["freq_hz"], p["segment_split"][:, 0]
    want = berman_wang_angle(split_cycle_phase(t * f, delta) / f, f, p["bw_k"], p["segment_amplitude"][:, 0])
    np.testing.assert_allclose(got, want + p["segment_offset"][:, 0], atol=1e-12)


def _last_beat_wrench(plant: Plant, cmd: np.ndarray) -> np.ndarray:
    ctx = make_context(0.0, clamp=True, ramp_start=0.0, ramp_duration=1.0 / plant.vehicle.flap_hz)
    roll = plant.rollout(plant.initial_state(), stroke_input(cmd, cmd), ctx, 4)
    return roll.body_wrench[-plant.steps_per_beat :].mean(axis=0)


def test_opposite_splits_on_the_pair_yaw_it_and_no_split_changes_nothing() -> None:
    plant = Plant(pair_vehicle(), compile=False)
    base = np.array([[45.0 * DEG, 0.5, 0.0]] * 2)
    with_zero = np.concatenate([base, np.zeros((2, 1))], axis=1)
    np.testing.assert_array_equal(stroke_input(base, base), stroke_input(with_zero, with_zero))
    plus = np.concatenate([base, [[0.2], [-0.2]]], axis=1)
    minus = np.concatenate([base, [[-0.2], [0.2]]], axis=1)
    w0, wp, wm = (_last_beat_wrench(plant, c) for c in (base, plus, minus))
    assert abs(w0[5]) < 1e-12  # the symmetric pair does not yaw
    assert wp[5] == pytest.approx(-wm[5], rel=1e-6)  # mirrored splits, mirrored yaw torque
    assert abs(wp[5]) > 4e-6  # N·m (6.25 µN·m at the hover amplitude, docs/physics.md §2.3)
    assert wp[2] == pytest.approx(wm[2], rel=1e-9) and 0.9 * w0[2] < wp[2] < w0[2]  # lift drops a few %


@pytest.mark.slow
def test_the_split_columns_make_the_pair_yaw_actuated() -> None:
    vehicle = pair_vehicle()
    chain = swept_chain("pair", "lookup")
    plain = vehicle_problem(vehicle, chain.characterization)
    sweep = split_sweep(vehicle, SPLIT_RANGES, chain.characterization)
    assert sweep.symmetric is chain.characterization
    split = vehicle_problem(vehicle, chain.characterization, split=sweep)
    assert not plain.actuated[3] and split.actuated[3]
    yaw = np.asarray(split.effectiveness)[3, 4:]
    assert yaw[0] == pytest.approx(-yaw[1], rel=1e-6) and abs(yaw[0]) > 1e-6
    assert (
        np.asarray(split.effectiveness).shape == (4, 6) and split.lower[4] == -MAX_SPLIT and split.upper[5] == MAX_SPLIT
    )


def _split_stroke(phases: np.ndarray, amp: np.ndarray, split: np.ndarray, shift: float) -> np.ndarray:
    warped = split_cycle_phase(phases[None, :] - shift, split[:, None])
    return berman_wang_angle(warped, 1.0, 0.5, amp[:, None])


def test_the_harmonic_feature_reads_the_split_at_any_lag() -> None:
    phases = np.asarray(LearnedInverse.PHASES)
    grid = np.array(DEFAULT_SPLITS)
    amps = np.linspace(35.0, 55.0, 5) * DEG
    deltas, a = np.repeat(grid, len(amps)), np.tile(amps, len(grid))
    decoder = SplitDecoder.fit(harmonic_feature(_split_stroke(phases, a, deltas, 0.0), phases), deltas)
    assert decoder.residual < 0.01
    for shift in (0.0, 0.13, 0.37):
        test = np.array([-0.15, -0.05, 0.07, 0.18])
        got = decoder.split(harmonic_feature(_split_stroke(phases, np.full(4, 45.0 * DEG), test, shift), phases))
        np.testing.assert_allclose(got, test, atol=0.02)


class _SplitModel:
    """A stand-in whose answer is known: for each wing of a call, the split-cycle stroke at the
    decoding phases of the (amplitude, δ) queued by the test, lagging a fifth of a wingbeat, with
    δ answered as ``gain``·δ (gain 1: the truth; 0.5: a model that halves the split)."""

    def __init__(self, chain, gain: float) -> None:
        self.info = ModelInfo("test", "test", ("F1", "F2", "F3", "F4"), ("N",) * 4, 5000.0, 512, 0, "t", SPLIT_RANGES)
        self.c = chain.characterization
        self.gain = gain
        self.nan_wing: int | None = None
        self.queue = [(self.c.lifts, np.zeros(len(self.c.lifts)))]
        self.queue += [(self.c.lifts, np.full(len(self.c.lifts), s)) for s in DEFAULT_SPLITS]

    def predict(self, windows: np.ndarray) -> np.ndarray:
        lifts, splits = self.queue.pop(0)
        phases = np.asarray(LearnedInverse.PHASES)
        assert len(windows) == len(phases) * len(lifts)
        amp = np.interp(lifts, self.c.lifts, self.c.amplitudes)
        out = np.zeros((len(lifts), len(phases), 3))
        out[:, :, 0] = _split_stroke(phases, amp, self.gain * np.asarray(splits), 0.2)
        if self.nan_wing is not None:
            out[self.nan_wing] = np.nan
        return out.reshape(-1, 3)


@pytest.mark.slow
@pytest.mark.parametrize("gain", [1.0, 0.5])
def test_the_learned_policy_flies_the_allocated_split_from_the_model_answer(gain: float) -> None:
    chain = swept_chain("pair", "lookup")
    sweep = split_sweep(pair_vehicle(), SPLIT_RANGES, chain.characterization)
    model = _SplitModel(chain, gain)
    policy = LearnedInverse(model, chain.windows, chain.table, calibration="templates", split=sweep)
    assert not model.queue and policy.split_decoder is not None and policy.split_decoder.residual < 0.01
    lifts = chain.characterization.lifts[[5, 7]]
    splits = np.array([0.12, -0.4])
    model.queue.append((lifts, splits))
    cmd = policy.command(lifts, np.zeros(2), 0.0, splits)
    assert cmd.strokes.shape == (2, 4)
    np.testing.assert_allclose(cmd.strokes[:, 3], [0.12, -MAX_SPLIT], atol=0.01)  # -0.4: clipped to ±max_split
    model.queue.append((lifts, np.zeros(2)))
    assert policy.command(lifts, np.zeros(2), 0.0).strokes.shape == (2, 3)  # no split asked: symmetric
    model.queue.append((lifts, splits))
    model.nan_wing = 1
    bad = policy.command(lifts, np.zeros(2), 0.0, splits)
    assert list(bad.fallback) == [False, True] and bad.strokes[1, 3] == 0.0  # a fallback row flies δ = 0
    np.testing.assert_array_equal(bad.strokes[1, :3], chain.table.command(lifts, np.zeros(2), 0.0).strokes[1])
    np.testing.assert_allclose(bad.strokes[0], cmd.strokes[0], atol=1e-12)


@pytest.mark.parametrize("gain", [1.0, 0.5])
def test_the_own_answer_flies_the_split_the_model_answers(gain: float) -> None:
    """Without the sweep's fit the policy flies the δ of the predicted stroke's own half-stroke
    timing: the allocated one for a model that answers the truth, half of it for one that halves it."""
    chain = swept_chain("pair", "lookup")
    sweep = split_sweep(pair_vehicle(), SPLIT_RANGES, chain.characterization)
    model = _SplitModel(chain, gain)
    model.queue = []  # the own answer runs nothing on the templates
    policy = LearnedInverse(model, chain.windows, chain.table, split=sweep)
    lifts = chain.characterization.lifts[[5, 7]]
    splits = np.array([0.2, -0.12])
    model.queue.append((lifts, splits))
    cmd = policy.command(lifts, np.zeros(2), 0.0, splits)
    np.testing.assert_allclose(cmd.strokes[:, 3], gain * splits, atol=0.015)
    np.testing.assert_allclose(cmd.strokes[:, 0], chain.characterization.amplitudes[[5, 7]], rtol=0.01)


def test_the_attitude_loop_feeds_the_reference_rate_forward_as_its_damping_torque() -> None:
    from flapinv.controller.attitude import AttitudeController

    vehicle = pair_vehicle()
    args = (np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    rates = np.array([0.0, 0.0, math.radians(30.0)])
    still = AttitudeController(vehicle, 1.0 / vehicle.flap_hz).command(*args, np.zeros(3), 0.0)
    turning = AttitudeController(vehicle, 1.0 / vehicle.flap_hz).command(*args, rates, 0.0)
    np.testing.assert_allclose(turning - still, [0.0, 0.0, 0.0, vehicle.rate_damping[2] * rates[2]], atol=1e-18)
    masked = AttitudeController(vehicle, 1.0 / vehicle.flap_hz, actuated=np.array([True, True, True, False]))
    assert masked.command(*args, rates, 0.0)[3] == 0.0  # an unactuated axis gets no torque, fed forward or not
