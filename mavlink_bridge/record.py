"""``flapinv hil record``: fly a scenario in lockstep and write it as a HIL fixture.

The simulated autopilot (plant in the loop) and a bridge with the given model run on one
simulated clock (:func:`~flapinv.mavlink_bridge.session.record`); the fixture folder gets the
session tlog, the golden outputs, a copy of the model and ``fixture.json``
(:mod:`~flapinv.mavlink_bridge.fixture`). Built in a temporary folder and renamed into place, so
a failed recording leaves the old fixture untouched. Same inputs → byte-identical files.
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
from pathlib import Path
from typing import Any

from flapinv.mavlink_bridge.autopilot import AutopilotConfig, AutopilotSim
from flapinv.mavlink_bridge.core import BridgeConfig
from flapinv.mavlink_bridge.fixture import (
    FLOAT_ABS_TOL,
    FLOAT_REL_TOL,
    GOLDEN,
    SESSION,
    decode_packets,
    sha256,
    write_golden,
    write_meta,
)
from flapinv.mavlink_bridge.replay import build_bridge
from flapinv.mavlink_bridge.session import record
from flapinv.mavlink_bridge.tlog import TlogWriter
from tqdm import tqdm

from flapinv.errors import FlapinvError

MODEL_FILE = "model.onnx"


def record_fixture(out: Path, model: Path, autopilot: AutopilotConfig, bridge: BridgeConfig | None = None,
                   command: str = "", progress: bool = True) -> dict[str, Any]:
    """Record one fixture into ``out`` (replaced atomically); returns its ``fixture.json`` content."""
    model = Path(model)
    if model.is_dir():
        model = model / "model_fp32.onnx"
    if model.suffix != ".onnx" or not model.is_file():
        raise FlapinvError(f"{model}: a fixture needs an ONNX model file or export folder (flapinv-export)")
    bridge_cfg = dataclasses.replace(bridge or BridgeConfig(), lockstep=True,
                                     autopilot_system=autopilot.system, autopilot_component=autopilot.component,
                                     system=autopilot.bridge_system, component=autopilot.bridge_component,
                                     setpoint_hz=autopilot.setpoint_hz)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    tmp.chmod(0o755)
    try:
        shutil.copy(model, tmp / MODEL_FILE)
        sim = AutopilotSim(autopilot)
        core = build_bridge(tmp / MODEL_FILE, autopilot.vehicle, bridge_cfg)
        tlog = TlogWriter(tmp / SESSION)
        bar = tqdm(total=100, desc=f"record {out.name}", unit="%", disable=not progress, leave=False)

        def step(frac: float) -> None:
            bar.update(int(frac * 100) - bar.n)

        try:
            outputs = record(sim, core, tlog, progress=step)
        except BaseException:
            tlog.abort()
            raise
        finally:
            bar.close()
        tlog.close()
        write_golden(tmp / GOLDEN, decode_packets(outputs))
        meta = {
            "scenario": autopilot.scenario,
            "mode": autopilot.mode,
            "autopilot": dataclasses.asdict(autopilot),
            "bridge": {k: v for k, v in dataclasses.asdict(bridge_cfg).items() if k != "lockstep"},
            "end_us": max(t & ~3 for t in sim.tick_times()),
            "model": MODEL_FILE,
            "model_sha256": sha256(tmp / MODEL_FILE),
            "tolerance": {"abs": FLOAT_ABS_TOL, "rel": FLOAT_REL_TOL},
            "ignore_fields": [],
            "outputs": len(outputs),
            "records": tlog.records,
            "autopilot_summary": _stable(sim.summary()),
            "bridge_stats": {k: v for k, v in core.stats.as_dict().items() if k != "by_type"},
            "command": command,
        }
        write_meta(tmp, meta)
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return meta


def _stable(summary: dict[str, Any]) -> dict[str, Any]:
    """The autopilot summary rounded (so fixture.json does not depend on the last float bit)."""
    def r(v: Any) -> Any:
        if isinstance(v, float):
            return float(f"{v:.6g}")
        if isinstance(v, dict):
            return {k: r(x) for k, x in v.items()}
        return v
    return r(summary)
