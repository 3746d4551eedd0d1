"""The bridge of one model and vehicle preset, assembled for flight (the CLI's ``flapinv bridge``,
the bridge process of a real-time replay, lockstep replays and fixture recording all use it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flapinv.controller.chain import build_chain
from flapinv.controller.inverse import open_model
from flapinv.mavlink_bridge.core import BridgeConfig, BridgeCore, model_id


def build_bridge(model_path: Path | None, vehicle: str, config: BridgeConfig) -> BridgeCore:
    """A bridge with the learned policy of ``model_path`` (the lookup table without one); the
    first inference runs here, out of the control loop."""
    model = None
    if model_path is not None:
        model = open_model(Path(model_path))
        model.load()
    chain = build_chain(vehicle, "learned" if model is not None else "lookup", model)
    if model is not None:  # first inference allocates; keep it out of the control loop
        model.predict(np.zeros((1, model.info.feature_win, len(model.info.force_channels))))
    ident, name = model_id(model_path)
    return BridgeCore(chain, config, model_name=name, model_ident=ident)
