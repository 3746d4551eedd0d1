"""The two baselines the learned inverse model is compared with, both behind :class:`StrokePolicy`.

- :class:`QuasiSteadyInversion`: the textbook design model solved for the stroke. Mean lift of a
  rigid wing at a design angle of attack α_d (Dickinson, Lehmann & Sane 1999 coefficients) is
  L̄ = ½ρ C_L(α_d) ∫x²c dr · ⟨φ̇²⟩ with ⟨φ̇²⟩ = (Φ/2)²ω²κ(K) for the Berman–Wang stroke, so
  Φ = 2√(L̄ / (½ρ C_L ∫x²c dr ω² κ)). The frequency is the vehicle's common flapping frequency;
  the offset is the allocated stroke offset (a rotation about the stroke axis, exact in any
  model of an axisymmetric unit). It ignores the passive pitch dynamics, rotational lift, added mass, wake capture
  and the membrane's circulation loss — which is what a learned model should capture.
- :class:`LookupTable`: open-loop table of wingbeat parameters, lift → Φ (at the vehicle's f
  and K; offset = the allocated offset), tabulated from the steady sweep of the nominal wing
  (:mod:`flapinv.controller.characterization`).
  Exact for the nominal wing in steady state; blind to the plant's manufacturing spread.

Both clip Φ to the training amplitude range, the bound every policy shares.
"""

from __future__ import annotations

import math

import numpy as np

from flapinv.controller.characterization import WingCharacterization
from flapinv.controller.commands import StrokeCommand
from flapinv.controller.vehicle import VehicleParams, WingUnitParams, build_wing_model
from flapinv.sim.aero import force_coefficients

Array = np.ndarray


def berman_wang_rate_factor(k: float, n: int = 4096) -> float:
    """κ(K) = ⟨(dφ/dt)²⟩ / ((Φ/2)ω)² of the Berman–Wang stroke (1/2 for a sine)."""
    s = 2.0 * math.pi * (np.arange(n) + 0.5) / n
    if k < 1e-9:
        return 0.5
    rate = k * np.cos(s) / (math.asin(k) * np.sqrt(1.0 - (k * np.sin(s)) ** 2))
    return float(np.mean(rate**2))


class LookupTable:
    """Open-loop lift → stroke amplitude table of the nominal wing."""

    name = "lookup"

    def __init__(self, characterization: WingCharacterization) -> None:
        self.characterization = characterization
        self.bounds = (float(characterization.amplitudes[0]), float(characterization.amplitudes[-1]))

    def amplitude(self, lift: float) -> float:
        return self.characterization.amplitude_for_lift(lift)

    def command(self, lifts: Array, offsets: Array, t_beat: float, splits: Array | None = None) -> StrokeCommand:
        lifts = np.asarray(lifts, dtype=np.float64)
        amps = np.array([self.amplitude(float(lift)) for lift in lifts])
        bw_k = np.full(len(lifts), self.characterization.bw_k)
        strokes = np.stack([amps, bw_k, np.asarray(offsets, dtype=np.float64)], axis=1)
        lo, hi = self.characterization.lift_range
        clipped = (lifts < lo) | (lifts > hi)
        return StrokeCommand(strokes=strokes, t_beat=t_beat, clipped=clipped, fallback=np.zeros(len(lifts), bool))


class QuasiSteadyInversion:
    """Closed-form quasi-steady inversion for the stroke amplitude (see the module docstring).

    ``design_aoa`` α_d (rad): the angle of attack the designer assumes at mid-stroke (45°, where
    the Dickinson lift coefficient peaks; the nominal wing's passive pitch gives ≈ 43° there).
    """

    name = "qs-inversion"

    def __init__(
        self,
        vehicle: VehicleParams,
        amplitude_bounds: tuple[float, float],
        wing: WingUnitParams | None = None,
        design_aoa: float = math.radians(45.0),
    ) -> None:
        model = build_wing_model(wing or WingUnitParams(), vehicle.rig)
        c_l, _ = force_coefficients(np.asarray(design_aoa), vehicle.rig.coefficients)
        omega = 2.0 * math.pi * vehicle.flap_hz
        self.bw_k = float(vehicle.bw_k)
        self.lift_per_half_amp2 = (
            0.5
            * vehicle.rig.rho
            * float(c_l)
            * model.planform.integrals().int_x2c
            * omega**2
            * berman_wang_rate_factor(self.bw_k)
        )
        self.bounds = amplitude_bounds

    def amplitude(self, lift: float) -> float:
        """Φ (rad, unclipped) for a mean lift (N); 0 for lift ≤ 0."""
        return 2.0 * math.sqrt(max(lift, 0.0) / self.lift_per_half_amp2)

    def command(self, lifts: Array, offsets: Array, t_beat: float, splits: Array | None = None) -> StrokeCommand:
        raw = np.array([self.amplitude(float(lift)) for lift in np.asarray(lifts, dtype=np.float64)])
        amps = np.clip(raw, *self.bounds)
        strokes = np.stack([amps, np.full(len(raw), self.bw_k), np.asarray(offsets, dtype=np.float64)], axis=1)
        return StrokeCommand(strokes=strokes, t_beat=t_beat, clipped=amps != raw, fallback=np.zeros(len(raw), bool))
