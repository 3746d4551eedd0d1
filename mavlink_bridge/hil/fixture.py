"""HIL fixtures on disk: a recorded session, the bridge's golden outputs and how they were made.

One folder per fixture (format documented in ``hil_fixtures/README.md``):

- ``session.tlog``: every packet of the recorded session in both directions (autopilot → bridge
  and bridge → autopilot), 8-byte big-endian µs timestamps (:data:`EPOCH_US` + autopilot boot
  time) + raw MAVLink 2 packet; readable by ``pymavlink.mavutil`` with the flapinv dialect.
- ``golden.json.gz``: the bridge's outputs as decoded fields, ``{"outputs": [{"t_us", "type",
  "fields"}, ...]}`` in send order (gzip with a zero mtime, so regeneration is byte-identical).
- ``characterization.json``: the wing characterization the bridge read
  (:mod:`flapinv.controller.characterization`), so a replay builds the same chain without the plant.
- ``fixture.json``: scenario, setpoint mode, rates, vehicle, bridge and autopilot configs, the
  model file (``model`` relative to the fixture folder) and its sha256, the comparison
  tolerances and the command that regenerates the fixture.
"""

from __future__ import annotations

import gzip
import io
import json
import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flapinv import schema
from flapinv.atomic import atomic_path, write_text_atomic
from flapinv.digest import sha256_file
from flapinv.errors import FlapinvError
from flapinv.mavlink_bridge import dialect

EPOCH_US = 1_767_225_600_000_000  # 2026-01-01T00:00:00Z: tlog time of autopilot boot in fixtures
FORMAT = "flapinv-hil-fixture/1"
FLOAT_ABS_TOL = 1e-5
FLOAT_REL_TOL = 1e-4
SESSION, GOLDEN, META = "session.tlog", "golden.json.gz", "fixture.json"
CHARACTERIZATION = "characterization.json"  # the wing characterization the bridge flew with


def decode_fields(msg: Any) -> dict[str, Any]:
    """A message's fields as JSON-able values (floats as the float32 value on the wire)."""
    out: dict[str, Any] = {}
    for name in msg.get_fieldnames():
        v = getattr(msg, name)
        if isinstance(v, bytes):
            v = v.decode("ascii", errors="replace")
        elif isinstance(v, (list, tuple)):
            v = [float(x) if isinstance(x, float) else x for x in v]
        out[name] = v
    return out


def decode_packets(packets: Sequence[tuple[int, bytes]]) -> list[dict[str, Any]]:
    """``[{"t_us", "type", "fields"}]`` of ``(t_us, packet)`` pairs (one message per packet)."""
    mav = dialect.mavlink(255, 0)
    out = []
    for t_us, pkt in packets:
        for msg in mav.parse_buffer(pkt) or []:
            out.append({"t_us": int(t_us), "type": msg.get_type(), "fields": decode_fields(msg)})
    return out


def write_golden(path: Path, outputs: list[dict[str, Any]]) -> None:
    raw = json.dumps({"format": FORMAT, "outputs": outputs}, sort_keys=True, separators=(",", ":")).encode()
    buf = io.BytesIO()
    with gzip.GzipFile(fileobj=buf, mode="wb", mtime=0, compresslevel=9) as gz:
        gz.write(raw)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())


def read_golden(path: Path) -> list[dict[str, Any]]:
    """The golden outputs of a fixture (gzip JSON ``{"outputs": [object, …]}``); one line if damaged."""
    try:
        data = json.loads(gzip.decompress(Path(path).read_bytes()))
    except (OSError, EOFError, ValueError, zlib.error) as exc:
        raise FlapinvError(f"{path}: not a golden output file ({exc}); regenerate the fixture") from None
    return schema.check(data, {"outputs": [dict]}, str(path), FIX)["outputs"]


@dataclass
class Fixture:
    """A fixture folder and its ``meta`` (``fixture.json``)."""

    root: Path
    meta: dict[str, Any]

    @property
    def session(self) -> Path:
        return self.root / SESSION

    @property
    def golden(self) -> Path:
        return self.root / GOLDEN

    @property
    def model(self) -> Path:
        return self.root / self.meta["model"]

    @property
    def characterization(self) -> Path:
        return self.root / CHARACTERIZATION

    def check_model(self) -> None:
        if sha256_file(self.model) != self.meta["model_sha256"]:
            raise FlapinvError(f"{self.model}: sha256 differs from {self.root / META}; regenerate the fixture")
        if "c_sha256" in self.meta:
            from flapinv.controller.inverse_c import kernel_digest, kernel_dir

            c_dir = kernel_dir(self.model)
            if c_dir is None or kernel_digest(c_dir) != self.meta["c_sha256"]:
                raise FlapinvError(
                    f"{self.model.parent / 'c'}: the model's C differs from {self.root / META}; regenerate the fixture"
                )


FIX = "regenerate the fixture (hil_fixtures/regenerate.sh)"
# The fields of fixture.json that replays read (flapinv.schema spec language).
META_SPEC = {
    "format": str,
    "model?": str,
    "model_sha256": str,
    "c_sha256?": str,
    "end_us": int,
    "mode?": str,
    "autopilot": {"system": int, "component": int, "vehicle": str},
    "bridge": dict,
    "tolerance": {"abs": float, "rel": float},
    "ignore_fields?": [str],
}


def open_fixture(path: Path) -> Fixture:
    """A fixture folder (or its ``fixture.json``); one-line error naming what is missing."""
    root = Path(path)
    if root.name == META:
        root = root.parent
    meta_path = root / META
    if not meta_path.is_file():
        raise FlapinvError(f"{root}: not a HIL fixture (no {META}); see hil_fixtures/README.md")
    meta = schema.read_json(meta_path, "fixture description", FIX, META_SPEC)
    if meta.get("format") != FORMAT:
        raise FlapinvError(f"{meta_path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    for name in (SESSION, GOLDEN, CHARACTERIZATION, meta.get("model", "model.onnx")):
        if not (root / name).is_file():
            raise FlapinvError(f"{root / name}: missing from the fixture; regenerate it (hil_fixtures/regenerate.sh)")
    return Fixture(root, meta)


def write_meta(root: Path, meta: dict[str, Any]) -> None:
    write_text_atomic(Path(root) / META, json.dumps(dict(meta, format=FORMAT), indent=2, sort_keys=True) + "\n")


def _close(a: Any, b: Any, abs_tol: float, rel_tol: float) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        if math.isnan(a) and math.isnan(b):
            return True
        return math.isclose(a, b, rel_tol=rel_tol, abs_tol=abs_tol)
    return a == b


def compare_outputs(
    golden: list[dict[str, Any]],
    got: list[dict[str, Any]],
    ignore: Sequence[str] = (),
    abs_tol: float = FLOAT_ABS_TOL,
    rel_tol: float = FLOAT_REL_TOL,
    compare_time: bool = True,
    limit: int = 10,
) -> list[str]:
    """Differences of two decoded output lists (empty = match): count, order, type, fields
    (floats within ``abs_tol`` + ``rel_tol``, the rest exact; fields in ``ignore`` skipped)."""
    diffs: list[str] = []
    if len(golden) != len(got):
        diffs.append(f"output count: golden {len(golden)}, replay {len(got)}")
    for i, (g, r) in enumerate(zip(golden, got)):
        if len(diffs) >= limit:
            diffs.append("… (more differences not shown)")
            break
        where = f"output {i} (t={g['t_us'] / 1e6:.3f} s, {g['type']})"
        if g["type"] != r["type"]:
            diffs.append(f"{where}: type {r['type']} in the replay")
            continue
        if compare_time and g["t_us"] != r["t_us"]:
            diffs.append(f"{where}: sent at t={r['t_us'] / 1e6:.3f} s in the replay")
        for name, gv in g["fields"].items():
            if name in ignore:
                continue
            rv = r["fields"].get(name)
            pairs = (
                list(zip(gv, rv))
                if isinstance(gv, list) and isinstance(rv, list) and len(gv) == len(rv)
                else [(gv, rv)]
            )
            if not all(_close(a, b, abs_tol, rel_tol) for a, b in pairs):
                diffs.append(f"{where}: {name} golden {gv!r}, replay {rv!r}")
                if len(diffs) >= limit:
                    break
    return diffs
