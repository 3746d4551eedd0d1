"""The closed-loop columns of ``flapinv benchmark --closed-loop``: each model as the learned policy.

A model trained on the vehicle's force channels (F1–F4 in N at 5 kHz) is flown by the learned
policy on its own answer (nothing fitted on the plant's sweep, docs/learned-policy.md) in the pair
vehicle's hover and step-roll scenarios (seed 0, 5 % wing spread, as ``flapinv simulate``), and so
is its config's under-trained control (:mod:`flapinv.train.control`): the table gives the control's
hover wrench error as a multiple of the model's ("model not in the loop" below ×2). A model that
cannot fly — other channels or rate — gets its one-line reason instead of numbers.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flapinv.errors import FlapinvError

SCENARIOS: tuple[str, ...] = ("hover", "step-roll")
VEHICLE = "pair"


def fly(run: Path, control: Path | None = None) -> dict[str, Any]:
    """``{"vehicle", "scenarios": {name: {"wrench_error", "attitude_rms_deg"}}}`` or ``{"error"}``;
    with ``control`` (its control's run directory) also ``"control"``: the same for the control, and
    ``"control_ratio"``, ``"verdict"`` of the hover wrench errors."""
    from flapinv.train.control import in_the_loop

    record = _fly(run)
    if control is None or "error" in record:
        return record
    other = _fly(control)
    record["control"] = other
    if "error" not in other:
        hover = SCENARIOS[0]
        ratio, verdict = in_the_loop(
            record["scenarios"][hover]["wrench_error"], other["scenarios"][hover]["wrench_error"]
        )
        record["control_ratio"], record["verdict"] = ratio, verdict
    return record


def _fly(run: Path) -> dict[str, Any]:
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
    row.append(f"×{loop['control_ratio']:.1f} ({loop['verdict']})" if "control_ratio" in loop else "–")
    return row


HEADER: tuple[str, ...] = (
    "round-trip lift error [mN]",
    *(f"{VEHICLE} {s}: wrench error / attitude RMS" for s in SCENARIOS),
    f"control's {SCENARIOS[0]} wrench error / the model's",
)
