"""The learned policy's calibration on the steady templates and its stroke-offset rule (the
allocated offset is flown, the model's offset answer only reported)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flapinv.controller.calibration import AmplitudeCalibration
from flapinv.controller.characterization import TrainingRanges
from flapinv.controller.inverse import LearnedInverse
from flapinv.controller.sim.characterize import swept_chain
from flapinv.errors import FlapinvError

DEG = math.pi / 180.0
AMPS = np.linspace(30.0, 60.0, 9) * DEG


def test_calibration_inverts_a_compressed_answer_exactly_at_the_templates() -> None:
    raw = 0.46 * AMPS + 19.0 * DEG
    cal = AmplitudeCalibration.fit(AMPS, raw, np.zeros_like(AMPS))
    np.testing.assert_allclose(cal.amplitude(raw), AMPS, atol=1e-12)
    mid = 0.5 * (raw[3] + raw[4])
    assert cal.amplitude(mid) == pytest.approx(0.5 * (AMPS[3] + AMPS[4]), abs=1e-12)
    assert cal.amplitude(raw[0] - 0.1) == pytest.approx(AMPS[0])
    assert cal.amplitude(raw[-1] + 0.1) == pytest.approx(AMPS[-1])
    s = cal.summary()
    assert s["slope"] == pytest.approx(0.46, abs=1e-9) and s["intercept_deg"] == pytest.approx(19.0, abs=1e-7)
    assert s["noise_gain"] == pytest.approx(1 / 0.46, rel=1e-9) and s["raw_increasing"]
    assert s["max_correction_deg"] == pytest.approx(abs(0.54 * 60.0 - 19.0), abs=1e-7)


def test_a_non_monotone_answer_gets_a_monotone_inverse() -> None:
    raw = AMPS.copy()
    raw[4], raw[5] = raw[5], raw[4]
    cal = AmplitudeCalibration.fit(AMPS, raw, np.zeros_like(AMPS))
    assert np.all(np.diff(cal.fitted) >= 0) and not cal.summary()["raw_increasing"]
    grid = np.linspace(raw.min(), raw.max(), 200)
    assert np.all(np.diff(cal.amplitude(grid)) >= -1e-15)
    tie = cal.fitted[4]
    assert cal.amplitude(tie) == pytest.approx(0.5 * (AMPS[4] + AMPS[5]))


@pytest.mark.parametrize(
    "raw, match", [(np.full(9, 0.7), "does not change"), (np.r_[np.full(8, 0.7), np.nan], "non-finite")]
)
def test_an_answer_that_cannot_be_inverted_is_a_clear_error(raw: np.ndarray, match: str) -> None:
    with pytest.raises(FlapinvError, match=match):
        AmplitudeCalibration.fit(AMPS, raw, np.zeros_like(AMPS))


class _Model:
    """A stand-in with the model interface whose answer is known: for each wing of a batch, the
    Berman–Wang stroke (the vehicle's K) at the decoding phases of a steady wing of amplitude
    0.5·Φ + 0.3 rad (a compressing model), lagging by a tenth of a wingbeat, plus an offset bias.
    It does not read the windows: the lifts behind each call are queued by the test (the
    calibration's call first: the template lifts)."""

    def __init__(self, chain, offsets: tuple[float, float]) -> None:
        from flapinv.controller.inverse import ModelInfo

        self.info = ModelInfo(
            kind="test",
            source="test",
            force_channels=("F1", "F2", "F3", "F4"),
            force_units=("N",) * 4,
            fs=5000.0,
            feature_win=512,
            target_lag=0,
            dataset="t",
            ranges=TrainingRanges((30 * DEG, 60 * DEG), (5.0, 20.0), (0.01, 1.0), offsets),
        )
        self.characterization = chain.characterization
        self.bias = 0.02
        self.queue = [chain.characterization.lifts]

    def predict(self, windows: np.ndarray) -> np.ndarray:
        from flapinv.sim.kinematics import berman_wang_angle

        lifts = self.queue.pop(0)
        phases = np.asarray(LearnedInverse.PHASES)
        assert len(windows) == len(phases) * len(lifts)
        amp = 0.5 * np.interp(lifts, self.characterization.lifts, self.characterization.amplitudes) + 0.3
        out = np.zeros((len(lifts), len(phases), 3))
        bw_k = self.characterization.bw_k
        out[:, :, 0] = berman_wang_angle(phases[None, :] - 0.1, 1.0, bw_k, amp[:, None]) + self.bias
        return out.reshape(-1, 3)


@pytest.mark.parametrize("offsets", [(0.0, 0.0), (-0.17, 0.17)])
def test_the_calibrated_policy_commands_the_template_amplitude_and_the_allocated_offset(offsets) -> None:
    chain = swept_chain("pair", "lookup")
    model = _Model(chain, offsets)
    policy = LearnedInverse(model, chain.windows, chain.table, calibration="templates")
    raw = LearnedInverse(model, chain.windows, chain.table)
    lifts = 0.5 * (chain.characterization.lifts[[2, 5]] + chain.characterization.lifts[[3, 6]])
    allocated = np.array([0.05, -0.03])
    model.queue += [lifts, lifts]
    cmd = policy.command(lifts, allocated, 0.0)
    amps = np.interp(lifts, chain.characterization.lifts, chain.characterization.amplitudes)
    np.testing.assert_allclose(cmd.strokes[:, 0], amps, atol=1e-9)
    np.testing.assert_allclose(cmd.strokes[:, 0], chain.table.command(lifts, allocated, 0.0).strokes[:, 0], atol=1e-9)
    np.testing.assert_allclose(cmd.strokes[:, 2], allocated, atol=1e-12)
    uncal = raw.command(lifts, allocated, 0.0)
    np.testing.assert_allclose(uncal.strokes[:, 0], np.clip(0.5 * amps + 0.3, *chain.table.bounds), rtol=2e-3)
    np.testing.assert_allclose(uncal.strokes[:, 2], allocated, atol=1e-12)
    np.testing.assert_allclose(policy.calibration.offsets, model.bias, atol=1e-12)


def test_an_unknown_calibration_is_refused() -> None:
    chain = swept_chain("pair", "lookup")
    with pytest.raises(FlapinvError, match="none, templates"):
        LearnedInverse(_Model(chain, (0.0, 0.0)), chain.windows, chain.table, calibration="linear")
    model = _Model(chain, (0.0, 0.0))
    model.queue = [np.full(9, np.nan)]
    model.predict = lambda w: np.full((len(w), 3), np.nan)
    with pytest.raises(FlapinvError, match="non-finite"):
        LearnedInverse(model, chain.windows, chain.table, calibration="templates")


@pytest.mark.parametrize("k, share", [(0.0, 1.0), (1.0, 8.0 / math.pi**2)])
def test_the_first_harmonic_share_of_the_berman_wang_stroke(k: float, share: float) -> None:
    from flapinv.controller.inverse import first_harmonic_share

    assert first_harmonic_share(k) == pytest.approx(share, rel=1e-6)
    assert first_harmonic_share(0.0) > first_harmonic_share(0.5) > first_harmonic_share(1.0)
