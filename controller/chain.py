"""The controller chain of one vehicle, assembled once: envelope, allocation, stroke policy.

Shared by the offline closed-loop simulation (:mod:`flapinv.controller.sim.simulate`) and the MAVLink
bridge (:mod:`flapinv.mavlink_bridge`), so both fly exactly the same allocation QP, force-window
templates and policy for a given vehicle preset and model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flapinv.controller.allocation import (
    AllocationProblem,
    AllocationResult,
    Allocator,
    vehicle_problem,
)
from flapinv.controller.baselines import LookupTable, QuasiSteadyInversion
from flapinv.controller.characterize import (
    TrainingRanges,
    WingCharacter,
    hover_check,
    vehicle_character,
)
from flapinv.controller.commands import StrokeCommand, StrokePolicy
from flapinv.controller.force_windows import ForceWindows
from flapinv.controller.inverse import (
    LearnedInverse,
    OnnxInverse,
    TorchInverse,
    check_channels,
)
from flapinv.controller.vehicle import (
    FORCE_CHANNELS,
    FORCE_FS,
    FORCE_UNITS,
    VehicleParams,
    vehicle_by_name,
)
from flapinv.errors import FlapinvError

Array = np.ndarray
CONTROLLERS: tuple[str, ...] = ("learned", "qs-inversion", "lookup")


@dataclass
class Chain:
    """The nominal ``vehicle``, its wing envelope ``character``, the allocation ``problem`` and
    ``allocator``, the ``table`` and ``qs`` baselines, the model's force ``windows`` and the
    chosen stroke ``policy``."""

    vehicle: VehicleParams
    character: WingCharacter
    problem: AllocationProblem
    allocator: Allocator
    table: LookupTable
    qs: QuasiSteadyInversion
    windows: ForceWindows
    policy: StrokePolicy

    def allocate_and_command(self, wrench: Array, t_beat: float,
                             trim: Array | None = None) -> tuple[AllocationResult, StrokeCommand]:
        """Allocate the wrench command (thrust N, roll, pitch, yaw N·m) and turn the per-wing
        targets (lift × ``trim``, offsets) into the stroke command of the wingbeat at ``t_beat``."""
        alloc = self.allocator.solve(np.asarray(wrench, dtype=np.float64))
        n = self.vehicle.n_wings
        lifts = alloc.u[:n] if trim is None else alloc.u[:n] * trim
        return alloc, self.policy.command(lifts, alloc.u[n:], t_beat)


def make_policy(name: str, model: TorchInverse | OnnxInverse | None, windows: ForceWindows,
                table: LookupTable, qs: QuasiSteadyInversion,
                predictor: Callable[[Array], Array] | None = None,
                calibration: str = "templates") -> StrokePolicy:
    """The stroke policy ``name`` (the learned one needs ``model``; ``predictor`` replaces its
    prediction function, e.g. by one that fails; ``calibration`` see :class:`LearnedInverse`)."""
    if name == "learned":
        if model is None:
            raise FlapinvError("the learned controller needs a model: pass --model RUN_DIR|EXPORT_DIR")
        return LearnedInverse(model, windows, table, predictor=predictor, calibration=calibration)
    if name == "qs-inversion":
        return qs
    if name == "lookup":
        return table
    raise FlapinvError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")


def build_chain(vehicle: str, controller: str, model: TorchInverse | OnnxInverse | None = None,
                predictor: Callable[[Array], Array] | None = None, calibration: str = "templates") -> Chain:
    """The chain of the vehicle preset ``vehicle`` with the policy ``controller``; ``model`` (loaded)
    must have the vehicle's force channels, units and rate, and sets the training envelope;
    ``calibration`` of the learned policy ("templates" or "none")."""
    nominal = vehicle_by_name(vehicle)
    if model is not None:
        check_channels(model.info, FORCE_CHANNELS, FORCE_UNITS, FORCE_FS)
        ranges = model.info.ranges
    else:
        ranges = TrainingRanges.from_provenance(None)
    character = vehicle_character(nominal, ranges)
    hover_check(nominal, character)
    problem = vehicle_problem(nominal, character)
    table = LookupTable(character)
    qs = QuasiSteadyInversion(nominal, table.bounds)
    windows = ForceWindows(character, FORCE_FS, model.info.feature_win if model is not None else 512)
    policy = make_policy(controller, model, windows, table, qs, predictor, calibration)
    return Chain(nominal, character, problem, Allocator(problem), table, qs, windows, policy)
