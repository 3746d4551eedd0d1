"""Force windows hit their targets; the envelope and effectiveness come from the sweep."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flapinv.controller.allocation import Allocator, vehicle_problem
from flapinv.controller.baselines import LookupTable, QuasiSteadyInversion, berman_wang_rate_factor
from flapinv.controller.characterization import TrainingRanges, hover_check
from flapinv.controller.force_windows import MEAN_TOLERANCE_N, WINDOW_MEAN_TOLERANCE, ForceWindows
from flapinv.controller.sim.characterize import vehicle_characterization
from flapinv.controller.vehicle import FORCE_FS, pair_vehicle, quad_vehicle
from flapinv.errors import FlapinvError


@pytest.fixture(scope="module")
def wing():
    return vehicle_characterization(pair_vehicle(), TrainingRanges.from_provenance(None))


def test_envelope_lift_grows_with_amplitude_and_the_vehicle_can_hover(wing) -> None:
    assert np.all(np.diff(wing.lifts) > 0)
    assert np.degrees(wing.amplitudes[[0, -1]]) == pytest.approx([30.0, 60.0])
    hover_check(pair_vehicle(), wing)
    _, _, resid = wing.affine_wrench()
    assert resid < 0.01


@pytest.mark.parametrize("lift_fraction", [0.0, 0.13, 0.5, 0.77, 1.0])
def test_window_wingbeat_mean_equals_the_target(wing, lift_fraction: float) -> None:
    fw = ForceWindows(wing, FORCE_FS, 512)
    lo, hi = wing.lift_range
    lift = lo + lift_fraction * (hi - lo)
    target = fw.target_cells(lift)
    np.testing.assert_allclose(fw.waveform(lift).mean(axis=0), target, atol=MEAN_TOLERANCE_N)
    win = fw.window(lift, t_start=0.0123, t_beat=0.0)
    per_beat = int(FORCE_FS / wing.flap_hz)
    ptp = np.ptp(win, axis=0)
    assert np.all(np.abs(win[:per_beat].mean(axis=0) - target) <= WINDOW_MEAN_TOLERANCE * ptp)
    assert win.dtype == np.float32 and win.shape == (512, 4)
    # the blended template lies between its neighbours' and the sum of the cells is minus the lift
    assert -target.sum() == pytest.approx(lift, rel=0.01)


def test_window_is_the_template_at_the_window_phases(wing) -> None:
    fw = ForceWindows(wing, FORCE_FS, 256)
    lift = wing.lifts[3]
    period = 1.0 / wing.flap_hz
    a = fw.window(lift, t_start=0.3 * period, t_beat=0.0)
    b = fw.window(lift, t_start=1.3 * period, t_beat=period)
    np.testing.assert_allclose(a, b, atol=1e-7)
    np.testing.assert_allclose(fw.waveform(lift), wing.cell_waveforms[3], atol=1e-12)


def test_pair_controls_thrust_roll_pitch_but_not_yaw_and_quad_all_four(wing) -> None:
    pair = vehicle_problem(pair_vehicle(), wing)
    assert pair.actuated.tolist() == [True, True, True, False]
    quad_wing = vehicle_characterization(quad_vehicle(), TrainingRanges.from_provenance(None))
    quad = vehicle_problem(quad_vehicle(), quad_wing)
    assert quad.actuated.all()
    assert np.linalg.matrix_rank(quad.effectiveness[:, :4] / quad.axis_scale[:, None], tol=1e-6) == 4
    hover = Allocator(pair).solve(np.array([pair_vehicle().weight, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(hover.u[:2], pair_vehicle().weight / 2, rtol=1e-3)


def test_baselines_map_lift_to_amplitude(wing) -> None:
    table = LookupTable(wing)
    np.testing.assert_allclose([table.amplitude(lift) for lift in wing.lifts], wing.amplitudes, atol=1e-12)
    qs = QuasiSteadyInversion(pair_vehicle(), table.bounds)
    amps = [qs.amplitude(lift) for lift in wing.lifts]
    assert np.all(np.diff(amps) > 0) and qs.amplitude(4 * wing.lifts[2]) == pytest.approx(2 * amps[2])
    assert berman_wang_rate_factor(0.0) == 0.5
    assert berman_wang_rate_factor(1.0) == pytest.approx(4 / math.pi**2, rel=1e-3)
    cmd = qs.command(np.array([0.0, 1.0]), np.array([0.01, -0.01]), 0.0)
    assert cmd.clipped.all() and np.all(cmd.strokes[:, 0] >= table.bounds[0] - 1e-12)
    np.testing.assert_allclose(cmd.strokes[:, 2], [0.01, -0.01])


def test_vehicle_outside_the_training_kinematics_is_refused() -> None:
    with pytest.raises(FlapinvError, match="outside the training data"):
        vehicle_characterization(pair_vehicle(flap_hz=25.0), TrainingRanges.from_provenance(None))
    with pytest.raises(FlapinvError, match="does not grow"):
        vehicle_characterization(pair_vehicle(flap_hz=18.0), TrainingRanges.from_provenance(None))
    assert math.isfinite(pair_vehicle().weight)
