"""The bridge of one model and vehicle preset, assembled for flight (the CLI's ``flapinv bridge``,
the bridge process of a real-time replay, lockstep replays and fixture recording all use it).

The wing characterization is read from its file (``characterization.json`` beside the model by
default, :func:`~flapinv.controller.characterization.default_path`); the flight code never runs
the physics plant.
"""

from __future__ import annotations

import shlex
from pathlib import Path

import numpy as np

from flapinv.controller.chain import build_chain
from flapinv.controller.characterization import default_path, read_characterization
from flapinv.controller.inverse import open_model
from flapinv.controller.vehicle import vehicle_by_name
from flapinv.errors import FlapinvError
from flapinv.mavlink_bridge.core import BridgeConfig, BridgeCore, model_id


def characterize_command(vehicle: str, model_path: Path | None, out: Path) -> str:
    """The command that writes the characterization the bridge of ``model_path`` needs at ``out``."""
    model = f" --model {shlex.quote(str(model_path))}" if model_path is not None else ""
    return f"flapinv characterize --vehicle {vehicle}{model} -o {shlex.quote(str(out))}"


def build_bridge(
    model_path: Path | None, vehicle: str, config: BridgeConfig, characterization: Path | None = None
) -> BridgeCore:
    """A bridge with the learned policy of ``model_path`` (the lookup table without one) and the wing
    ``characterization`` file (default: beside the model; required without one); the first
    inference runs here, out of the control loop."""
    vehicle_by_name(vehicle)  # an unknown preset is named before any file is read
    model = None
    if model_path is not None:
        model = open_model(Path(model_path), config.inference)
        model.load()
    if characterization is None:
        if model_path is None:
            command = characterize_command(vehicle, None, Path("FILE"))
            raise FlapinvError(
                "the lookup-table bridge (no --model) needs a wing characterization: pass "
                f"--characterization FILE; write one with: {command}"
            )
        characterization = default_path(Path(model_path))
    fix = f"write it with: {characterize_command(vehicle, model_path, characterization)}"
    wing = read_characterization(characterization, fix)
    chain = build_chain(
        vehicle,
        "learned-calibrated" if model is not None else "lookup",
        wing,
        model,
        source=f"{characterization}: wing characterization",
        fix=fix,
    )
    if model is not None:  # first inference allocates; keep it out of the control loop
        model.predict(np.zeros((1, model.info.feature_win, len(model.info.force_channels))))
    ident, name = model_id(model_path)
    return BridgeCore(chain, config, model_name=name, model_ident=ident)
