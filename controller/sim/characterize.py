"""The wing characterization (:class:`~flapinv.controller.characterization.WingCharacterization`),
swept through the plant's physics: offline, by ``flapinv characterize``, ``flapinv hil record``
and the closed-loop simulation; the flight code reads the file it writes.

One sweep of the plant's physics for the *nominal* wing (the controller does not know the
plant's perturbed wings): stroke amplitude Φ on a grid of 17 amplitudes over the training data's
amplitude range (1.9° apart over 30–60°; the table and the calibration interpolate linearly
between them, and with 9 their interpolation errors of ~0.1° differed enough between wings to
show in the pair's roll), at the vehicle's frequency f and Berman–Wang K (both must lie inside
the training ranges), body held fixed, integrated from rest until periodic; the last wingbeat
gives the mean unit wrench (force and moment about the hinge, unit axes), the mean and the
phase-resolved waveform of the four ideal cells.

Why the simulator and not the recorded training means: in bench-air each cell drifts by 1–5 mN
over an event (plus tare residual), as much as the mean lift itself (0.3–4 mN per wing), so the
recorded wingbeat means cannot give the envelope; the kinematic *ranges* come from the training
data's provenance.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from flapinv.controller.chain import LEARNED, ControlChain, build_chain, training_ranges
from flapinv.controller.characterization import TrainingRanges, WingCharacterization
from flapinv.controller.inverse import OnnxInverse, TorchInverse, check_channels
from flapinv.controller.sim.plant import Plant, make_context, stroke_input
from flapinv.controller.split_cycle import DEFAULT_SPLITS, SplitSweep
from flapinv.controller.vehicle import (
    FORCE_CHANNELS,
    FORCE_FS,
    FORCE_UNITS,
    Mount,
    VehicleParams,
    WingUnitParams,
    unit_axes,
    vehicle_by_name,
)
from flapinv.errors import FlapinvError
from flapinv.sim import bench_air

Array = np.ndarray


def _sweep_vehicle(
    wing: WingUnitParams, flap_hz: float, bw_k: float, n: int, rig: bench_air.BenchAirConfig
) -> VehicleParams:
    mounts = tuple(Mount(f"grid-{i}", (0.0, 0.0, 0.0), unit_axes(0.0)) for i in range(n))
    return VehicleParams(
        name="sweep",
        mass=1.0,
        inertia=(1.0, 1.0, 1.0),
        rate_damping=(0.0, 0.0, 0.0),
        flap_hz=flap_hz,
        bw_k=bw_k,
        wings=(wing,) * n,
        mounts=mounts,
        rig=rig,
    )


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
    split: float = 0.0,
) -> WingCharacterization:
    """Sweep ``n_grid`` amplitudes over ``ranges.stroke_amplitude`` (see the module docstring),
    with split-cycle ``split`` δ (0: the symmetric stroke).

    Raises :class:`FlapinvError` if ``flap_hz``/``bw_k`` lie outside the training ranges or the
    mean lift does not grow with the amplitude (then lift → amplitude is not a function).
    """
    rig = rig or bench_air.BenchAirConfig()
    ranges.check_flapping(flap_hz, bw_k)
    lo, hi = ranges.stroke_amplitude
    amps = np.linspace(lo, hi, n_grid)
    plant = Plant(_sweep_vehicle(wing, flap_hz, bw_k, n_grid, rig), steps_per_beat, compile=False)
    command = np.stack([amps, np.full(n_grid, bw_k), np.zeros(n_grid), np.full(n_grid, float(split))], axis=1)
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
    return WingCharacterization(
        wing=wing,
        flap_hz=float(flap_hz),
        bw_k=float(bw_k),
        amplitudes=amps,
        unit_wrench=unit,
        mean_cells=cells.mean(axis=1),
        cell_waveforms=cells,
    )


def vehicle_characterization(
    vehicle: VehicleParams, ranges: TrainingRanges, nominal: WingUnitParams | None = None
) -> WingCharacterization:
    """The sweep of the nominal wing at the vehicle's frequency and K (one for all units: every
    unit carries the same wing in its own unit frame)."""
    return characterize(nominal or WingUnitParams(), float(vehicle.flap_hz), float(vehicle.bw_k), ranges, vehicle.rig)


def split_sweep(
    vehicle: VehicleParams,
    ranges: TrainingRanges,
    symmetric: WingCharacterization,
    splits: tuple[float, ...] = DEFAULT_SPLITS,
) -> SplitSweep:
    """The yaw channel's templates (:mod:`flapinv.controller.split_cycle`): ``symmetric`` (the
    vehicle's δ = 0 characterization) and :func:`characterize` of the nominal wing at every other
    split-cycle δ of ``splits``; each δ must lie inside the training data's."""
    lo, hi = ranges.split_cycle
    if not all(lo <= s <= hi for s in splits):
        raise FlapinvError(f"split-cycle sweep {list(splits)} lies outside the training data's δ {lo}–{hi}")
    f, k = float(vehicle.flap_hz), float(vehicle.bw_k)
    cols = tuple(
        symmetric if s == 0.0 else characterize(WingUnitParams(), f, k, ranges, vehicle.rig, split=float(s))
        for s in splits
    )
    return SplitSweep(np.asarray(splits, dtype=np.float64), cols)


def swept_chain(
    vehicle: str,
    controller: str,
    model: TorchInverse | OnnxInverse | None = None,
    predictor: Callable[[Array], Array] | None = None,
    split_cycle: bool = True,
) -> ControlChain:
    """:func:`~flapinv.controller.chain.build_chain` with the characterization swept here (for the
    model's training ranges) instead of read from a file: the offline rig's chain. The learned
    controller gets the split-cycle yaw channel when its model was trained on split-cycle strokes
    and ``split_cycle`` is on (off: the same model flies symmetric strokes)."""
    nominal = vehicle_by_name(vehicle)
    if model is not None:
        check_channels(model.info, FORCE_CHANNELS, FORCE_UNITS, FORCE_FS)
    ranges = training_ranges(model)
    characterization = vehicle_characterization(nominal, ranges)
    use_split = split_cycle and controller in LEARNED and ranges.has_splits
    split = split_sweep(nominal, ranges, characterization) if use_split else None
    return build_chain(vehicle, controller, characterization, model, predictor, source="the sweep", split=split)
