"""The closed-loop columns of ``flapinv benchmark --closed-loop``: each model as the learned policy.

A model trained on the vehicle's force channels (F1–F4 in N at 5 kHz) is flown by the learned
policy (calibrated on the steady templates, docs/learned-policy.md) in the pair vehicle's hover and
step-roll scenarios (seed 0, 5 % wing spread, as ``flapinv simulate``); a model that cannot fly —
other channels or rate, or an answer the calibration cannot invert — gets its one-line reason
instead of numbers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flapinv.errors import FlapinvError

SCENARIOS: tuple[str, ...] = ("hover", "step-roll")
VEHICLE = "pair"


def fly(run: Path) -> dict[str, Any]:
    """``{"vehicle", "scenarios": {name: {"wrench_error", "attitude_rms_deg"}}}`` or ``{"error"}``."""
    from flapinv.controller.inverse import check_channels, open_model
    from flapinv.controller.sim.simulate import SimOptions
    from flapinv.controller.sim.simulate import run as simulate
    from flapinv.controller.vehicle import FORCE_CHANNELS, FORCE_FS, FORCE_UNITS

    try:
        model = open_model(run)
        check_channels(model.info, FORCE_CHANNELS, FORCE_UNITS, FORCE_FS)
        model.load()
        out = {}
        for name in SCENARIOS:
            m = simulate(SimOptions(scenario=name, controller="learned", vehicle=VEHICLE), model).metrics
            out[name] = {
                "wrench_error": m["wrench"]["tracking_error"],
                "attitude_rms_deg": m["attitude"]["angle_rms_deg"],
            }
    except FlapinvError as exc:
        return {"error": str(exc)}
    return {"vehicle": VEHICLE, "scenarios": out}


def cells(record: dict[str, Any]) -> list[str]:
    """Table cells of one model: round-trip lift error, then wrench error / attitude RMS per scenario."""
    trip = record.get("round_trip")
    row = [f"{trip['lift_error_mN']['mean']:.3f}" if trip else "–"]
    loop = record.get("closed_loop") or {}
    for name in SCENARIOS:
        s = (loop.get("scenarios") or {}).get(name)
        row.append(f"{s['wrench_error']:.3f} / {s['attitude_rms_deg']:.2f}°" if s else "–")
    return row


HEADER: tuple[str, ...] = (
    "round-trip lift error [mN]",
    *(f"{VEHICLE} {s}: wrench error / attitude RMS" for s in SCENARIOS),
)
