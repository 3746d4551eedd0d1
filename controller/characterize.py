"""What one wing unit can do at the vehicle's flapping frequency: its steady wingbeat per amplitude.

The allocation needs each wing's achievable envelope, the force-window generator needs waveform
templates, the lookup-table baseline needs lift → amplitude and the learned policy's calibration
needs templates of known amplitude. All come from one sweep of the plant's physics for the
*nominal* wing (the controller does not know the plant's perturbed wings): stroke amplitude Φ on
a grid of 17 amplitudes over the training data's amplitude range (1.9° apart over 30–60°; the
table and the calibration interpolate linearly between them, and with 9 their interpolation
errors of ~0.1° differed enough between wings to show in the pair's roll), at the vehicle's
frequency f and Berman–Wang K (both must lie inside the training ranges), body held fixed,
integrated from rest until periodic; the last wingbeat gives the mean unit wrench (force and
moment about the hinge, unit axes), the mean and the phase-resolved waveform of the four ideal
cells, and the angle waveforms.

Why the simulator and not the recorded training means: in bench-air each cell drifts by 1–5 mN
over an event (plus tare residual), as much as the mean lift itself (0.3–4 mN per wing), so the
recorded wingbeat means cannot give the envelope; the kinematic *ranges* come from the training
data's provenance.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from flapinv.controller.sim.plant import Plant, make_context, stroke_input
from flapinv.controller.vehicle import Mount, VehicleParams, WingUnitParams, unit_axes
from flapinv.errors import FlapinvError
from flapinv.sim import bench_air

Array = np.ndarray


@dataclass(frozen=True)
class TrainingRanges:
    """Kinematic ranges of the training data (rad, Hz, –): stroke amplitude Φ (peak-to-peak),
    flapping frequency, Berman–Wang K and stroke offset φ0 ((0, 0): never varied)."""

    stroke_amplitude: tuple[float, float]
    freq_hz: tuple[float, float]
    bw_k: tuple[float, float]
    stroke_offset: tuple[float, float] = (0.0, 0.0)

    @property
    def has_offsets(self) -> bool:
        """Whether the training data varied the stroke offset (so the model learned it)."""
        return self.stroke_offset[1] > self.stroke_offset[0]

    @classmethod
    def from_provenance(cls, config: dict | None) -> TrainingRanges:
        """From a bench-air provenance config (``data.json`` of a run); defaults when absent."""
        d = bench_air.BenchAirConfig()
        c = config or {}
        return cls(
            stroke_amplitude=tuple(c.get("stroke_amplitude", d.stroke_amplitude)),
            freq_hz=tuple(c.get("freq_hz", d.freq_hz)),
            bw_k=tuple(c.get("bw_k", d.bw_k)),
            stroke_offset=tuple(c.get("stroke_offset", (0.0, 0.0))),
        )


@dataclass(frozen=True)
class WingCharacter:
    """The steady sweep of one wing: per amplitude ``amplitudes`` [G] (rad), ``unit_wrench``
    [G, 6] mean force (N) and moment about the hinge (N·m) in unit axes, ``mean_cells`` [G, 4]
    (N), ``cell_waveforms`` [G, P, 4] (N) and ``angle_waveforms`` [G, P, 3] (rad) over one
    wingbeat at phases k/P, all at ``flap_hz``, ``bw_k``."""

    flap_hz: float
    bw_k: float
    amplitudes: Array
    unit_wrench: Array
    mean_cells: Array
    cell_waveforms: Array
    angle_waveforms: Array

    @property
    def lifts(self) -> Array:
        """Mean lift (unit z force, N) per amplitude, strictly increasing."""
        return self.unit_wrench[:, 2]

    @property
    def lift_range(self) -> tuple[float, float]:
        return float(self.lifts[0]), float(self.lifts[-1])

    def bracket(self, lift: float) -> tuple[int, float]:
        """Grid interval ``j`` and weight λ ∈ [0, 1] with lift = (1 − λ)L_j + λL_{j+1} (clipped)."""
        lifts = self.lifts
        x = float(np.clip(lift, lifts[0], lifts[-1]))
        j = int(np.clip(np.searchsorted(lifts, x) - 1, 0, len(lifts) - 2))
        lam = (x - lifts[j]) / (lifts[j + 1] - lifts[j])
        return j, float(np.clip(lam, 0.0, 1.0))

    def amplitude_for_lift(self, lift: float) -> float:
        """Stroke amplitude (rad) whose steady mean lift is ``lift`` (linear interpolation)."""
        return float(np.interp(lift, self.lifts, self.amplitudes))

    def affine_wrench(self) -> tuple[Array, Array, float]:
        """Least-squares affine fit unit_wrench ≈ w0 + w1·lift over the sweep, and its largest
        residual relative to the largest mean force (forces) or moment (moments) of the sweep (–)."""
        lifts = self.lifts
        design = np.stack([np.ones_like(lifts), lifts], axis=1)
        coef, *_ = np.linalg.lstsq(design, self.unit_wrench, rcond=None)
        resid = np.abs(self.unit_wrench - design @ coef)
        force_scale = np.abs(self.unit_wrench[:, :3]).max()
        moment_scale = max(np.abs(self.unit_wrench[:, 3:]).max(), 1e-30)
        return coef[0], coef[1], float(max(resid[:, :3].max() / force_scale, resid[:, 3:].max() / moment_scale))


def _sweep_vehicle(wing: WingUnitParams, flap_hz: float, bw_k: float, n: int,
                   rig: bench_air.BenchAirConfig) -> VehicleParams:
    mounts = tuple(Mount(f"grid-{i}", (0.0, 0.0, 0.0), unit_axes(0.0)) for i in range(n))
    return VehicleParams(name="sweep", mass=1.0, inertia=(1.0, 1.0, 1.0), rate_damping=(0.0, 0.0, 0.0),
                         flap_hz=flap_hz, bw_k=bw_k, wings=(wing,) * n, mounts=mounts, rig=rig)


@functools.lru_cache(maxsize=16)
def characterize(
    wing: WingUnitParams,
    flap_hz: float,
    bw_k: float,
    ranges: TrainingRanges,
    rig: bench_air.BenchAirConfig | None = None,
    n_grid: int = 17,
    beats: int = 6,
    steps_per_beat: int = 240,
) -> WingCharacter:
    """Sweep ``n_grid`` amplitudes over ``ranges.stroke_amplitude`` (see the module docstring).

    Raises :class:`FlapinvError` if ``flap_hz``/``bw_k`` lie outside the training ranges or the
    mean lift does not grow with the amplitude (then lift → amplitude is not a function).
    """
    rig = rig or bench_air.BenchAirConfig()
    f_lo, f_hi = ranges.freq_hz
    k_lo, k_hi = ranges.bw_k
    if not (f_lo <= flap_hz <= f_hi and k_lo <= bw_k <= k_hi):
        raise FlapinvError(
            f"vehicle flapping at {flap_hz} Hz with K={bw_k} lies outside the training data "
            f"(f {f_lo}–{f_hi} Hz, K {k_lo}–{k_hi}); the inverse model has never seen it"
        )
    amps = np.linspace(*ranges.stroke_amplitude, n_grid)
    plant = Plant(_sweep_vehicle(wing, flap_hz, bw_k, n_grid, rig), steps_per_beat, compile=False)
    command = np.stack([amps, np.full(n_grid, bw_k), np.zeros(n_grid)], axis=1)
    strokes = stroke_input(command, command)
    ctx = make_context(0.0, clamp=True, ramp_start=0.0, ramp_duration=1.0 / flap_hz)
    roll = plant.rollout(plant.initial_state(), strokes, ctx, beats)
    last = slice(-steps_per_beat, None)
    unit = roll.unit_wrench[last].mean(axis=0)
    if np.any(np.diff(unit[:, 2]) <= 0):
        raise FlapinvError(
            f"nominal wing at {flap_hz} Hz: mean lift does not grow with stroke amplitude "
            f"({np.round(unit[:, 2] * 1e3, 3).tolist()} mN); choose another flapping frequency"
        )
    cells = np.moveaxis(roll.cells[last], 0, 1)
    return WingCharacter(
        flap_hz=float(flap_hz),
        bw_k=float(bw_k),
        amplitudes=amps,
        unit_wrench=unit,
        mean_cells=cells.mean(axis=1),
        cell_waveforms=cells,
        angle_waveforms=np.moveaxis(roll.angles[last], 0, 1),
    )


def vehicle_character(vehicle: VehicleParams, ranges: TrainingRanges,
                      nominal: WingUnitParams | None = None) -> WingCharacter:
    """The sweep of the nominal wing at the vehicle's frequency and K (one for all units: every
    unit carries the same wing in its own unit frame)."""
    return characterize(nominal or WingUnitParams(), float(vehicle.flap_hz), float(vehicle.bw_k), ranges,
                        vehicle.rig)


def hover_check(vehicle: VehicleParams, character: WingCharacter) -> None:
    """Raise if the vehicle cannot hover inside the envelope (mean lift per wing for the weight)."""
    lo, hi = character.lift_range
    need = vehicle.weight / vehicle.n_wings / max(
        1e-9, float(np.mean([m.matrix[2, 2] for m in vehicle.mounts]))
    )
    if not lo < need < hi:
        raise FlapinvError(
            f"vehicle {vehicle.name!r}: hover needs {need * 1e3:.2f} mN per wing but the wings reach "
            f"{lo * 1e3:.2f}–{hi * 1e3:.2f} mN at {vehicle.flap_hz} Hz; change the mass or frequency"
        )


def envelope_summary(character: WingCharacter) -> dict[str, object]:
    """JSON-able summary of the envelope (for the metrics file)."""
    w0, w1, resid = character.affine_wrench()
    return {
        "flap_hz": character.flap_hz,
        "bw_k": character.bw_k,
        "amplitude_deg": [math.degrees(float(a)) for a in (character.amplitudes[0], character.amplitudes[-1])],
        "lift_mN": [1e3 * x for x in character.lift_range],
        "affine_fit_max_relative_residual": resid,
    }
