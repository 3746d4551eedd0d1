"""Control effectiveness: the matrix is the derivative of the wrench model at the hover trim, and
the affine model is exact in the lifts."""

from __future__ import annotations

import numpy as np
import pytest

from flapinv.controller.characterization import WingCharacterization
from flapinv.controller.effectiveness import body_wrench, vehicle_effectiveness
from flapinv.controller.vehicle import VehicleParams, pair_vehicle, quad_vehicle


def synthetic_characterization(seed: int = 0) -> WingCharacterization:
    """A wing whose mean unit wrench is affine in the lift with every component nonzero (so that
    every column of the effectiveness is exercised), lifts 0.5–3 mN."""
    rng = np.random.default_rng(seed)
    lifts = np.linspace(0.5e-3, 3.0e-3, 9)
    w0 = rng.normal(scale=[1e-4, 1e-4, 0.0, 1e-6, 1e-6, 1e-6])
    w1 = rng.normal(scale=[0.1, 0.1, 0.0, 1e-2, 1e-2, 1e-2])
    w1[2] = 1.0
    wrench = w0 + lifts[:, None] * w1
    g = lifts.size
    return WingCharacterization(
        flap_hz=12.0,
        bw_k=0.5,
        amplitudes=np.linspace(0.5, 1.0, g),
        unit_wrench=wrench,
        mean_cells=np.zeros((g, 4)),
        cell_waveforms=np.zeros((g, 8, 4)),
    )


@pytest.mark.parametrize("vehicle", [pair_vehicle(), quad_vehicle()], ids=["pair", "quad"])
def test_effectiveness_is_the_jacobian_of_the_wrench_model_at_the_trim(vehicle: VehicleParams) -> None:
    wing = synthetic_characterization()
    eff = vehicle_effectiveness(vehicle, wing)
    m = 2 * vehicle.n_wings
    assert eff.matrix.shape == (4, m)
    trim = eff.trim
    np.testing.assert_allclose(body_wrench(vehicle, wing, trim), eff.matrix @ trim + eff.offset, rtol=1e-12, atol=1e-15)
    steps = np.concatenate([np.full(vehicle.n_wings, 1e-6), np.full(vehicle.n_wings, 1e-5)])
    jac = np.empty((4, m))
    for j in range(m):
        du = np.zeros(m)
        du[j] = steps[j]
        jac[:, j] = (body_wrench(vehicle, wing, trim + du) - body_wrench(vehicle, wing, trim - du)) / (2 * steps[j])
    scale = np.abs(eff.matrix).max(axis=1, keepdims=True)
    np.testing.assert_allclose(jac / scale, eff.matrix / scale, atol=1e-8)


def test_lift_columns_are_exact_away_from_the_trim_and_bounds_follow_the_envelope() -> None:
    vehicle, wing = pair_vehicle(), synthetic_characterization(1)
    eff = vehicle_effectiveness(vehicle, wing, max_offset=0.1)
    n = vehicle.n_wings
    lo, hi = wing.lift_range
    np.testing.assert_array_equal(eff.lower, [lo] * n + [-0.1] * n)
    np.testing.assert_array_equal(eff.upper, [hi] * n + [0.1] * n)
    u = np.concatenate([np.array([lo, hi]), np.zeros(n)])
    np.testing.assert_allclose(body_wrench(vehicle, wing, u), eff.matrix @ u + eff.offset, rtol=1e-10, atol=1e-15)
    # an offset away from the trim is where the linearisation is only approximate: R_z(φ0) is not linear
    u[n] = 0.1
    assert not np.allclose(body_wrench(vehicle, wing, u), eff.matrix @ u + eff.offset, rtol=1e-6, atol=0)
