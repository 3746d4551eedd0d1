"""The controller chain of one vehicle, assembled once: envelope, allocation, stroke policy.

Shared by the offline closed-loop simulation (:mod:`flapinv.controller.sim.simulate`) and the MAVLink
bridge (:mod:`flapinv.mavlink_bridge`), so both fly exactly the same allocation QP, force-window
templates and policy for a given vehicle preset, model and wing characterization. The chain is
given the characterization: the bridge reads it from its file
(:func:`~flapinv.controller.characterization.read_characterization`), the offline rig sweeps it
(:func:`flapinv.controller.sim.characterize.swept_chain`).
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
from flapinv.controller.characterization import (
    TrainingRanges,
    WingCharacterization,
    check_matches,
    hover_check,
)
from flapinv.controller.commands import StrokeCommand, StrokePolicy
from flapinv.controller.force_windows import ForceWindows
from flapinv.controller.inverse import (
    LearnedInverse,
    OnnxInverse,
    TorchInverse,
    check_channels,
)
from flapinv.controller.split_cycle import SplitSweep
from flapinv.controller.vehicle import (
    FORCE_CHANNELS,
    FORCE_FS,
    FORCE_UNITS,
    VehicleParams,
    vehicle_by_name,
)
from flapinv.errors import FlapinvError

Array = np.ndarray
CONTROLLERS: tuple[str, ...] = ("learned", "learned-calibrated", "qs-inversion", "lookup")
LEARNED: tuple[str, ...] = ("learned", "learned-calibrated")
"""The policies that fly a model: its own answer, and the answer calibrated on the plant's sweep."""


@dataclass
class ControlChain:
    """The nominal ``vehicle``, its wing ``characterization``, the allocation ``problem`` and
    ``allocator``, the ``table`` and ``qs`` baselines, the model's force ``windows`` and the
    chosen stroke ``policy``; with a ``split`` sweep the allocation also has each wing's
    split-cycle δ (the yaw channel, :mod:`flapinv.controller.split_cycle`)."""

    vehicle: VehicleParams
    characterization: WingCharacterization
    problem: AllocationProblem
    allocator: Allocator
    table: LookupTable
    qs: QuasiSteadyInversion
    windows: ForceWindows
    policy: StrokePolicy
    split: SplitSweep | None = None

    def targets(self, u: Array) -> tuple[Array, Array, Array | None]:
        """Per-wing lift [N], stroke offset [N] and split-cycle δ [N] (None without the yaw
        channel) of the allocation's variables ``u``."""
        n = self.vehicle.n_wings
        return u[:n], u[n : 2 * n], (u[2 * n :] if self.split is not None else None)

    def allocate_and_command(
        self, wrench: Array, t_beat: float, trim: Array | None = None
    ) -> tuple[AllocationResult, StrokeCommand]:
        """Allocate the wrench command (thrust N, roll, pitch, yaw N·m) and turn the per-wing
        targets (lift × ``trim``, offsets) into the stroke command of the wingbeat at ``t_beat``."""
        alloc = self.allocator.solve(np.asarray(wrench, dtype=np.float64))
        lifts, offsets, splits = self.targets(alloc.u)
        lifts = lifts if trim is None else lifts * trim
        return alloc, self.policy.command(lifts, offsets, t_beat, splits)


def make_policy(
    name: str,
    model: TorchInverse | OnnxInverse | None,
    windows: ForceWindows,
    table: LookupTable,
    qs: QuasiSteadyInversion,
    predictor: Callable[[Array], Array] | None = None,
    split: SplitSweep | None = None,
) -> StrokePolicy:
    """The stroke policy ``name`` (the learned one needs ``model``; ``predictor`` replaces its
    prediction function, e.g. by one that fails; ``split`` its split-cycle templates). "learned" flies
    the model's own answer, "learned-calibrated" the answer calibrated on the templates
    (:class:`LearnedInverse`'s ``calibration``)."""
    if name in LEARNED:
        if model is None:
            raise FlapinvError(f"the {name} controller needs a model: pass --model RUN_DIR|EXPORT_DIR")
        calibration = "templates" if name == "learned-calibrated" else "none"
        return LearnedInverse(model, windows, table, predictor=predictor, calibration=calibration, split=split)
    if name == "qs-inversion":
        return qs
    if name == "lookup":
        return table
    raise FlapinvError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")


def training_ranges(model: TorchInverse | OnnxInverse | None) -> TrainingRanges:
    """The kinematic ranges the chain is built for: the model's training data, or the bench-air
    defaults without a model."""
    return model.info.ranges if model is not None else TrainingRanges.from_provenance(None)


def build_chain(
    vehicle: str,
    controller: str,
    characterization: WingCharacterization,
    model: TorchInverse | OnnxInverse | None = None,
    predictor: Callable[[Array], Array] | None = None,
    source: str = "wing characterization",
    fix: str = "regenerate it with flapinv characterize",
    split: SplitSweep | None = None,
) -> ControlChain:
    """The chain of the vehicle preset ``vehicle`` with the policy ``controller``; ``model`` (loaded)
    must have the vehicle's force channels, units and rate, and sets the training envelope, which
    ``characterization`` (read from ``source``; ``fix`` says how to make a matching one) must have
    been swept for; ``split`` the split-cycle sweep of the yaw channel (learned policies only; its δ = 0
    column must be
    ``characterization``)."""
    nominal = vehicle_by_name(vehicle)
    if model is not None:
        check_channels(model.info, FORCE_CHANNELS, FORCE_UNITS, FORCE_FS)
    check_matches(characterization, nominal, training_ranges(model), source, fix)
    hover_check(nominal, characterization)
    if split is not None and (controller not in LEARNED or split.symmetric is not characterization):
        raise FlapinvError("the split-cycle yaw channel needs the learned controller and its own sweep's δ = 0 column")
    problem = vehicle_problem(nominal, characterization, split=split)
    table = LookupTable(characterization)
    qs = QuasiSteadyInversion(nominal, table.bounds)
    windows = ForceWindows(characterization, FORCE_FS, model.info.feature_win if model is not None else 512)
    policy = make_policy(controller, model, windows, table, qs, predictor, split)
    return ControlChain(nominal, characterization, problem, Allocator(problem), table, qs, windows, policy, split)
