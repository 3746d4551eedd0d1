"""``flapinv hil record``: fly a scenario in lockstep and write it as a HIL fixture.

The simulated autopilot (plant in the loop) and a bridge with the given model run on one
simulated clock (:func:`~flapinv.mavlink_bridge.hil.session.record`); the fixture folder gets the
session tlog, the golden outputs, a copy of the model (and the fp32 files of its exported C when
they lie beside it, ``c/``: the bridge's ``auto`` inference runs an MCU-sized model through
them), the wing characterization the bridge
read (swept here, through the plant) and ``fixture.json``
(:mod:`~flapinv.mavlink_bridge.hil.fixture`). Built with :func:`~flapinv.atomic.atomic_dir` (renamed into place), so
a failed recording leaves the old fixture untouched. Same inputs → byte-identical files. The
output is checked before anything is written (:func:`check_out`): only a new path, an empty
folder or an existing fixture is replaced, never a user's file or other folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import shutil
from pathlib import Path
from typing import Any

from tqdm import tqdm

from flapinv.atomic import atomic_dir, check_output_path
from flapinv.controller.chain import training_ranges
from flapinv.controller.characterization import write_characterization
from flapinv.controller.inverse import open_model
from flapinv.controller.inverse_c import F32_FILES, kernel_digest, kernel_dir
from flapinv.controller.sim.characterize import vehicle_characterization
from flapinv.controller.vehicle import vehicle_by_name
from flapinv.digest import sha256_file
from flapinv.errors import FlapinvError
from flapinv.mavlink_bridge.assemble import build_bridge
from flapinv.mavlink_bridge.core import BridgeConfig
from flapinv.mavlink_bridge.hil.autopilot import AutopilotConfig, AutopilotSim
from flapinv.mavlink_bridge.hil.fixture import (
    CHARACTERIZATION,
    FLOAT_ABS_TOL,
    FLOAT_REL_TOL,
    GOLDEN,
    META,
    SESSION,
    decode_packets,
    write_golden,
    write_meta,
)
from flapinv.mavlink_bridge.hil.session import record
from flapinv.mavlink_bridge.hil.tlog import TlogWriter

MODEL_FILE = "model.onnx"
KERNEL_DIR = "c"


def check_out(out: Path) -> None:
    """Refuse an ``--out`` that is not a new path, an empty folder or a fixture folder (a file, a
    link, a folder of something else, a path below a file, a read-only place), before anything is touched."""
    out = Path(out)
    if out.is_symlink():
        raise FlapinvError(f"--out {out}: is a symbolic link; give the fixture folder itself")
    if out.exists() and not out.is_dir():
        raise FlapinvError(f"--out {out}: is a file, not a fixture folder; choose a new folder (it is left as it is)")
    if out.is_dir() and any(out.iterdir()) and not (out / META).is_file():
        raise FlapinvError(
            f"--out {out}: folder exists and is not a HIL fixture (no {META}); choose a new "
            "folder or an existing fixture to replace"
        )
    check_output_path(out, "dir", "--out")


def record_fixture(
    out: Path,
    model: Path,
    autopilot: AutopilotConfig,
    bridge: BridgeConfig | None = None,
    command: str = "",
    progress: bool = True,
) -> dict[str, Any]:
    """Record one fixture into ``out`` (checked by :func:`check_out`, replaced atomically); returns
    its ``fixture.json`` content."""
    out = Path(out)
    check_out(out)
    model = Path(model)
    if model.is_dir():
        model = model / "model_fp32.onnx"
    if model.suffix != ".onnx" or not model.is_file():
        raise FlapinvError(f"{model}: a fixture needs an ONNX model file or export folder (flapinv-export)")
    loaded = open_model(model)
    loaded.load()  # a corrupt or foreign model: refused naming the user's file, nothing made yet
    wing = vehicle_characterization(vehicle_by_name(autopilot.vehicle), training_ranges(loaded))
    bridge_cfg = dataclasses.replace(
        bridge or BridgeConfig(),
        lockstep=True,
        autopilot_system=autopilot.system,
        autopilot_component=autopilot.component,
        system=autopilot.bridge_system,
        component=autopilot.bridge_component,
        setpoint_hz=autopilot.setpoint_hz,
    )
    sim = AutopilotSim(autopilot)
    with contextlib.ExitStack() as stack:
        try:
            tmp = stack.enter_context(atomic_dir(out))  # built aside, swapped onto ``out`` when complete
        except OSError as exc:
            raise FlapinvError(
                f"--out {out}: cannot create the fixture folder ({exc.strerror}); choose a writable folder"
            ) from None
        shutil.copy(model, tmp / MODEL_FILE)
        c_dir = kernel_dir(model)
        if c_dir is not None:  # the exported C beside the model: the fixture carries its fp32 path
            (tmp / KERNEL_DIR).mkdir()
            for name in F32_FILES:
                shutil.copy(c_dir / name, tmp / KERNEL_DIR / name)
        write_characterization(tmp / CHARACTERIZATION, wing)
        core = build_bridge(tmp / MODEL_FILE, autopilot.vehicle, bridge_cfg, tmp / CHARACTERIZATION)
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
            "model_sha256": sha256_file(tmp / MODEL_FILE),
            **({"c_sha256": kernel_digest(tmp / KERNEL_DIR)} if c_dir is not None else {}),
            "tolerance": {"abs": FLOAT_ABS_TOL, "rel": FLOAT_REL_TOL},
            "ignore_fields": [],
            "outputs": len(outputs),
            "records": tlog.records,
            "autopilot_summary": _stable(sim.summary()),
            "bridge_stats": {k: v for k, v in core.stats.as_dict().items() if k != "by_type"},
            "command": command,
        }
        write_meta(tmp, meta)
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
