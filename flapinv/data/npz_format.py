"""flapinv's own dataset file: one deterministic, pickle-free ``.npz``.

Layout (all members are ``.npy`` arrays inside a zip):

- ``forces``      [ΣT_i, M_F] float32 — all events concatenated in time;
- ``kinematics``  [ΣT_i, 3]  float32 — φ, θ, ψ in rad, same rows as ``forces``;
- ``offsets``     [N+1] int64 — event i is rows ``offsets[i]:offsets[i+1]``;
- ``metadata``    0-d numpy unicode array holding JSON text: ``Dataset.metadata()``
  plus ``event_params`` (one dict per event), ``format`` and ``format_version``.

Why write the zip by hand: ``numpy.savez`` stamps the current time into every zip
entry, so saving the same dataset twice gives different bytes. Here the timestamp is
fixed and the JSON is written with sorted keys, so identical content gives
byte-identical files (hashable artifacts, reproducible runs). The file is still a
standard ``.npz``: ``numpy.load(path, allow_pickle=False)`` reads it.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from flapinv.atomic import atomic_path
from flapinv.data.dataset import Dataset, Event, check_event_shapes
from flapinv.errors import DataFormatError

FORMAT_NAME = "flapinv.dataset"
FORMAT_VERSION = 1
ARRAY_KEYS: tuple[str, ...] = ("forces", "kinematics", "offsets", "metadata")
METADATA_KEYS: tuple[str, ...] = (
    "name",
    "fs",
    "force_channels",
    "force_units",
    "kinematic_channels",
    "kinematic_units",
    "provenance",
    "event_params",
    "format",
    "format_version",
)
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_FIX = "re-create it with flapinv.data.save_dataset"


def _json_default(obj: Any) -> Any:
    """Convert numpy scalars/arrays in metadata to plain JSON types."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


def metadata_json(ds: Dataset) -> str:
    """The deterministic JSON text stored in the ``metadata`` member."""
    meta = ds.metadata()
    meta["event_params"] = [ev.params for ev in ds.events]
    meta["format"] = FORMAT_NAME
    meta["format_version"] = FORMAT_VERSION
    try:
        return json.dumps(meta, sort_keys=True, ensure_ascii=False, allow_nan=False, default=_json_default)
    except (TypeError, ValueError) as exc:
        raise DataFormatError(
            f"dataset '{ds.name}': metadata or event params cannot be stored as JSON ({exc}); "
            "use numbers, strings, lists and dicts without NaN/Inf"
        ) from None


def _npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, array, version=(1, 0), allow_pickle=False)
    return buf.getvalue()


def _zip_info(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.create_system = 3  # fixed, so the bytes do not depend on the writing OS
    info.external_attr = 0o644 << 16
    return info


def save_dataset(ds: Dataset, path: str | os.PathLike) -> Path:
    """Write ``ds`` to ``path`` as a flapinv ``.npz``, atomically and deterministically."""
    ds.validate()
    m = ds.n_force_channels
    forces = np.concatenate([ev.forces for ev in ds.events], axis=0).astype(np.float32, copy=False)
    kinematics = np.concatenate([ev.kinematics for ev in ds.events], axis=0).astype(np.float32, copy=False)
    forces = np.ascontiguousarray(forces.reshape(-1, m))
    kinematics = np.ascontiguousarray(kinematics.reshape(-1, 3))
    offsets = np.zeros(len(ds.events) + 1, dtype=np.int64)
    np.cumsum(ds.lengths, out=offsets[1:])
    members: dict[str, np.ndarray] = {
        "forces": forces,
        "kinematics": kinematics,
        "offsets": offsets,
        "metadata": np.array(metadata_json(ds), dtype=np.str_),
    }
    target = Path(path)
    with atomic_path(target, suffix=".npz") as tmp:
        with zipfile.ZipFile(tmp, mode="w", allowZip64=True) as zf:
            for key in ARRAY_KEYS:
                zf.writestr(_zip_info(f"{key}.npy"), _npy_bytes(members[key]))
    return target


def _read_members(path: Path) -> dict[str, np.ndarray]:
    where = str(path)
    if not path.exists():
        raise DataFormatError(f"{where}: file not found; check the path")
    if not path.is_file():
        raise DataFormatError(f"{where}: not a file; give the path of a flapinv .npz dataset")
    if not zipfile.is_zipfile(path):
        raise DataFormatError(f"{where}: not a zip/.npz file (truncated or a different format); {_FIX}")
    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            missing = [k for k in ARRAY_KEYS if f"{k}.npy" not in names]
            if missing:
                raise DataFormatError(
                    f"{where}: missing arrays {', '.join(missing)} (found: "
                    f"{', '.join(sorted(names)) or 'none'}); not a flapinv dataset, {_FIX}"
                )
            for key in ARRAY_KEYS:
                with zf.open(f"{key}.npy") as fh:
                    arrays[key] = np.lib.format.read_array(fh, allow_pickle=False)
    except DataFormatError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DataFormatError(f"{where}: corrupt or truncated file ({msg}); {_FIX}") from None
    return arrays


def _parse_metadata(where: str, array: np.ndarray) -> dict[str, Any]:
    if array.dtype.kind != "U" or array.ndim != 0:
        raise DataFormatError(
            f"{where}: 'metadata' must be a 0-d unicode array of JSON text, got dtype "
            f"{array.dtype} shape {tuple(array.shape)}; {_FIX}"
        )
    try:
        meta = json.loads(str(array[()]))
    except json.JSONDecodeError as exc:
        raise DataFormatError(f"{where}: 'metadata' is not valid JSON ({exc}); {_FIX}") from None
    if not isinstance(meta, dict):
        raise DataFormatError(f"{where}: 'metadata' JSON must be an object; {_FIX}")
    missing = [k for k in METADATA_KEYS if k not in meta]
    if missing:
        raise DataFormatError(f"{where}: metadata lacks {', '.join(missing)}; {_FIX}")
    if meta["format"] != FORMAT_NAME:
        raise DataFormatError(f"{where}: metadata format is {meta['format']!r}, expected {FORMAT_NAME!r}; {_FIX}")
    version = meta["format_version"]
    if not isinstance(version, int) or version < 1:
        raise DataFormatError(f"{where}: invalid format_version {version!r}; {_FIX}")
    if version > FORMAT_VERSION:
        raise DataFormatError(
            f"{where}: format_version {version} is newer than this flapinv supports ({FORMAT_VERSION}); upgrade flapinv"
        )
    for key in ("force_channels", "force_units", "kinematic_channels", "kinematic_units"):
        if not isinstance(meta[key], list) or not all(isinstance(s, str) for s in meta[key]):
            raise DataFormatError(f"{where}: metadata '{key}' must be a list of strings; {_FIX}")
    if not isinstance(meta["event_params"], list) or not all(isinstance(p, dict) for p in meta["event_params"]):
        raise DataFormatError(f"{where}: metadata 'event_params' must be a list of dicts; {_FIX}")
    if not isinstance(meta["provenance"], dict):
        raise DataFormatError(f"{where}: metadata 'provenance' must be a dict; {_FIX}")
    fs = meta["fs"]
    if isinstance(fs, bool) or not isinstance(fs, (int, float)) or not (np.isfinite(fs) and fs > 0):
        raise DataFormatError(f"{where}: metadata fs={fs!r} must be a positive number of Hz; {_FIX}")
    return meta


def _first_bad_event(offsets: np.ndarray, array: np.ndarray) -> int:
    bad_rows = np.flatnonzero(~np.isfinite(array).all(axis=1))
    return int(np.searchsorted(offsets, bad_rows[0], side="right") - 1)


def load_npz(path: str | os.PathLike) -> Dataset:
    """Read and validate a flapinv ``.npz``; any defect raises a one-line :class:`DataFormatError`."""
    path = Path(path)
    where = str(path)
    arrays = _read_members(path)
    meta = _parse_metadata(where, arrays["metadata"])
    forces, kinematics, offsets = arrays["forces"], arrays["kinematics"], arrays["offsets"]
    m = len(meta["force_channels"])
    for key, array in (("forces", forces), ("kinematics", kinematics)):
        if array.dtype != np.float32:
            raise DataFormatError(f"{where}: '{key}' is {array.dtype}, expected float32; {_FIX}")
    check_event_shapes(
        forces,
        kinematics,
        m,
        where,
        rows="ΣT",
        force_note=f"for channels {meta['force_channels']}",
        kin_note="",
        hint=_FIX,
    )
    if offsets.dtype != np.int64 or offsets.ndim != 1 or offsets.shape[0] < 2:
        raise DataFormatError(
            f"{where}: 'offsets' is {offsets.dtype} {tuple(offsets.shape)}, expected int64 [N+1] with N ≥ 1; {_FIX}"
        )
    if offsets[0] != 0 or not (np.diff(offsets) > 0).all():
        raise DataFormatError(f"{where}: 'offsets' must start at 0 and increase strictly (no empty events); {_FIX}")
    if offsets[-1] != forces.shape[0]:
        raise DataFormatError(
            f"{where}: 'offsets' end at {int(offsets[-1])} but the arrays have {forces.shape[0]} rows; {_FIX}"
        )
    n = offsets.shape[0] - 1
    if len(meta["event_params"]) != n:
        raise DataFormatError(f"{where}: {len(meta['event_params'])} event_params entries for {n} events; {_FIX}")
    for key, array in (("forces", forces), ("kinematics", kinematics)):
        if not np.isfinite(array).all():
            raise DataFormatError(
                f"{where}: '{key}' of event {_first_bad_event(offsets, array)} contain NaN or Inf; "
                "clean or drop that event"
            )
    bounds = offsets.tolist()
    events = [
        Event(forces[a:b], kinematics[a:b], params=meta["event_params"][i])
        for i, (a, b) in enumerate(zip(bounds[:-1], bounds[1:]))
    ]
    try:
        return Dataset(
            name=str(meta["name"]),
            fs=float(meta["fs"]),
            force_channels=list(meta["force_channels"]),
            force_units=list(meta["force_units"]),
            events=events,
            provenance=meta["provenance"],
            kinematic_channels=list(meta["kinematic_channels"]),
            kinematic_units=list(meta["kinematic_units"]),
        )
    except DataFormatError as exc:
        raise DataFormatError(f"{where}: {exc}") from None
