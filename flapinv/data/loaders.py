"""Loaders for the published data formats, so existing recordings train unchanged.

:func:`load_dataset` dispatches on what the path is:

(a) the ICLR 2025 paper's lists of tensors ``forces_clean.pt`` (list of [T_i, 4] load-cell
    forces F1–F4 in N) + ``kinematics_clean.pt`` (list of [T_i, 3] in the order
    **θ, φ, ψ**, rad; remapped here to the canonical φ, θ, ψ), 5 kHz;
(b) stacked tensors ``forces_prssm.pt`` [N, T, 5] (F_normal, F_chord in N; M_x, M_y, M_z
    in N·mm) + ``kinematics_prssm.pt`` [N, T, 3] (stroke, deviation, rotation = φ, θ, ψ),
    25 Hz;
(c) Bayiz & Cheng's ``.mat`` (``ds_pos`` kinematics, ``ds_y_raw`` forces, MATLAB N×T×C),
    v5 through :func:`scipy.io.loadmat`, v7.3 (HDF5) through h5py, 25 Hz;
(d) flapinv's own ``.npz`` (:mod:`flapinv.data.npz_format`).

A ``.pt`` pair is recognised by content (a list of 2-D tensors → format (a), one 3-D
tensor → format (b)); the partner of ``forces_<tag>.pt`` is ``kinematics_<tag>.pt`` in
the same folder. Tensor files are read with ``torch.load(weights_only=True)``: nothing
is ever unpickled. Every defect raises a one-line :class:`DataFormatError` naming the file.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np

from flapinv.data.dataset import Dataset, Event, check_event_shapes
from flapinv.data.npz_format import load_npz
from flapinv.digest import sha256_file
from flapinv.errors import DataFormatError, FlapinvError

AIR_FORCE_CHANNELS: list[str] = ["F1", "F2", "F3", "F4"]
AIR_FORCE_UNITS: list[str] = ["N", "N", "N", "N"]
OIL_FORCE_CHANNELS: list[str] = ["F_normal", "F_chord", "M_x", "M_y", "M_z"]
OIL_FORCE_UNITS: list[str] = ["N", "N", "N·mm", "N·mm", "N·mm"]
DEFAULT_FS: dict[str, float] = {"paper-lists": 5000.0, "stacked": 25.0, "bayiz-mat": 25.0}
# the paper's clean lists store (θ elevation, φ stroke, ψ pitch); column j of the canonical
# (φ, θ, ψ) array is column CLEAN_TO_CANONICAL[j] of the stored one
CLEAN_TO_CANONICAL: list[int] = [1, 0, 2]
MAT_KINEMATICS_KEY = "ds_pos"
MAT_FORCES_KEY = "ds_y_raw"
# Bayiz & Cheng 2021: trajectories 1–512 for training, 513–548 for testing
BAYIZ_N_EVENTS = 548
BAYIZ_N_TRAIN = 512


def _source_entry(path: Path) -> dict[str, Any]:
    return {"file": path.name, "bytes": path.stat().st_size, "sha256": sha256_file(path)}


def _first_line(exc: BaseException, limit: int = 160) -> str:
    """The exception's type and first sentence, short enough for a one-line message."""
    text = str(exc).strip()
    if not text:
        return type(exc).__name__
    text = text.splitlines()[0]
    if len(text) > limit:
        cut = text.find(". ")
        text = text[: cut + 1] if 0 < cut < limit else text[: limit - 1] + "…"
    return f"{type(exc).__name__}: {text}"


def _as_float32(where: str, what: str, array: np.ndarray) -> np.ndarray:
    """Cast a real numeric array to float32, rejecting complex/bool/object/NaN/Inf."""
    if array.dtype.kind not in "fiu":
        raise DataFormatError(f"{where}: {what} has dtype {array.dtype}; expected real numbers (float)")
    out = np.ascontiguousarray(array, dtype=np.float32)
    if not np.isfinite(out).all():
        raise DataFormatError(f"{where}: {what} contains NaN or Inf (or values beyond float32); clean or drop it")
    return out


# ---------------------------------------------------------------- torch files


def _torch_load(path: Path) -> Any:
    import torch

    if not path.is_file():
        raise DataFormatError(f"{path}: file not found; check the path")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # any failure means the file is not a readable tensor file
        raise DataFormatError(
            f"{path}: cannot read as a tensor file ({_first_line(exc)}); the file is truncated, "
            "corrupt or holds something other than tensors (only tensors are loaded, never "
            "pickled objects)"
        ) from None


def _tensor_to_numpy(where: str, what: str, obj: Any) -> np.ndarray:
    import torch

    if not isinstance(obj, torch.Tensor):
        raise DataFormatError(
            f"{where}: {what} is a {type(obj).__name__}, expected a tensor; the file holds something other than tensors"
        )
    if obj.is_complex() or obj.dtype == torch.bool:
        raise DataFormatError(f"{where}: {what} has dtype {obj.dtype}; expected real numbers")
    return obj.detach().cpu().contiguous().numpy()


def _tensor_file_arrays(path: Path) -> list[np.ndarray] | np.ndarray:
    """A list of 2-D arrays (list file) or one 3-D array (stacked file)."""
    import torch

    obj = _torch_load(path)
    where = str(path)
    if isinstance(obj, (list, tuple)):
        if not obj:
            raise DataFormatError(f"{where}: empty list; expected one tensor per event")
        arrays = [_tensor_to_numpy(where, f"item {i}", t) for i, t in enumerate(obj)]
        for i, a in enumerate(arrays):
            if a.ndim != 2:
                raise DataFormatError(f"{where}: item {i} has shape {tuple(a.shape)}; expected [T_i, C]")
        return arrays
    if isinstance(obj, torch.Tensor):
        array = _tensor_to_numpy(where, "the tensor", obj)
        if array.ndim != 3:
            raise DataFormatError(
                f"{where}: tensor has shape {tuple(array.shape)}; expected a stacked [N, T, C] "
                "tensor or a list of [T_i, C] tensors"
            )
        return array
    raise DataFormatError(
        f"{where}: holds a {type(obj).__name__}; expected a list of [T_i, C] tensors or one [N, T, C] tensor"
    )


def _partner(path: Path) -> tuple[Path, Path]:
    """(forces file, kinematics file) for one file of a ``forces_*``/``kinematics_*`` pair."""
    name = path.name
    if "forces" in name:
        other = path.with_name(name.replace("forces", "kinematics", 1))
        pair = (path, other)
    elif "kinematics" in name:
        other = path.with_name(name.replace("kinematics", "forces", 1))
        pair = (other, path)
    else:
        raise DataFormatError(
            f"{path}: cannot tell which file pairs with it; name the pair forces_<tag>.pt and "
            "kinematics_<tag>.pt, or pass their folder"
        )
    if not other.is_file():
        raise DataFormatError(
            f"{path}: partner file {other.name} not found next to it; put forces_<tag>.pt and "
            "kinematics_<tag>.pt in the same folder"
        )
    return pair


def _check_list_pair(
    fpath: Path, kpath: Path, forces: list[np.ndarray], kin: list[np.ndarray]
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    if len(forces) != len(kin):
        raise DataFormatError(
            f"{fpath}: {len(forces)} force events but {kpath.name} has {len(kin)}; both files "
            "must hold the same events in the same order"
        )
    fo, ko = [], []
    for i, (f, k) in enumerate(zip(forces, kin)):
        check_event_shapes(
            f,
            k,
            len(AIR_FORCE_CHANNELS),
            str(fpath),
            kin_where=str(kpath),
            what=f"event {i}",
            rows="T_i",
            force_note="(load cells F1..F4 in N)",
            kin_note="(θ, φ, ψ in rad)",
        )
        fo.append(_as_float32(str(fpath), f"event {i}", f))
        ko.append(_as_float32(str(kpath), f"event {i}", k)[:, CLEAN_TO_CANONICAL])
    return fo, ko


def _check_stacked(
    fwhere: str, kwhere: str, forces: np.ndarray, kin: np.ndarray, m: int, channels: str
) -> tuple[np.ndarray, np.ndarray]:
    """Validate stacked [N, T, C] arrays (stacked .pt or .mat) and cast to float32."""
    if forces.ndim != 3 or forces.shape[2] != m:
        raise DataFormatError(f"{fwhere}: forces have shape {tuple(forces.shape)}; expected [N, T, {m}] ({channels})")
    if kin.ndim != 3 or kin.shape[2] != 3:
        raise DataFormatError(
            f"{kwhere}: kinematics have shape {tuple(kin.shape)}; expected [N, T, 3] "
            "(stroke, deviation, rotation in rad)"
        )
    if forces.shape[0] != kin.shape[0]:
        raise DataFormatError(
            f"{fwhere}: {forces.shape[0]} force events but {kin.shape[0]} kinematic events "
            f"({kwhere}); both must hold the same events"
        )
    if forces.shape[1] != kin.shape[1]:
        raise DataFormatError(
            f"{fwhere}: events have {forces.shape[1]} force samples but {kin.shape[1]} "
            f"kinematic samples ({kwhere}); both streams must have the same length"
        )
    if forces.shape[0] == 0 or forces.shape[1] == 0:
        raise DataFormatError(f"{fwhere}: no samples (shape {tuple(forces.shape)})")
    for where, what, a in ((fwhere, "forces", forces), (kwhere, "kinematics", kin)):
        if a.dtype.kind not in "fiu":
            raise DataFormatError(f"{where}: {what} have dtype {a.dtype}; expected real numbers")
    f32 = np.ascontiguousarray(forces, dtype=np.float32)
    k32 = np.ascontiguousarray(kin, dtype=np.float32)
    for where, what, a in ((fwhere, "forces", f32), (kwhere, "kinematics", k32)):
        bad = np.flatnonzero(~np.isfinite(a).reshape(a.shape[0], -1).all(axis=1))
        if bad.size:
            raise DataFormatError(
                f"{where}: {what} of event {int(bad[0])} contain NaN or Inf (or values beyond "
                "float32); clean or drop that event"
            )
    return f32, k32


def _published_split(n: int) -> dict[str, dict[str, Any]]:
    """Bayiz & Cheng's own split, recorded when the dataset has their 548 trajectories."""
    if n != BAYIZ_N_EVENTS:
        return {}
    return {
        "published_split": {
            "train": list(range(BAYIZ_N_TRAIN)),
            "test": list(range(BAYIZ_N_TRAIN, BAYIZ_N_EVENTS)),
            "source": "Bayiz & Cheng 2021: trajectories 1-512 train, 513-548 test",
        }
    }


def _stacked_events(forces: np.ndarray, kin: np.ndarray) -> list[Event]:
    return [Event(forces[i], kin[i]) for i in range(forces.shape[0])]


def _make_dataset(where: str, **kwargs: Any) -> Dataset:
    try:
        return Dataset(**kwargs)
    except DataFormatError as exc:
        raise DataFormatError(f"{where}: {exc}") from None


def _tag(fpath: Path) -> str:
    stem = fpath.stem
    tag = stem.replace("forces", "", 1).strip("_-. ")
    return tag or stem


def load_tensor_pair(path: str | os.PathLike, fs: float | None = None, name: str | None = None) -> Dataset:
    """Load a ``forces_<tag>.pt`` / ``kinematics_<tag>.pt`` pair (formats (a) and (b))."""
    fpath, kpath = _partner(Path(path))
    forces = _tensor_file_arrays(fpath)
    kin = _tensor_file_arrays(kpath)
    sources = [_source_entry(fpath), _source_entry(kpath)]
    if isinstance(forces, list) and isinstance(kin, list):
        f, k = _check_list_pair(fpath, kpath, forces, kin)
        fs_used = DEFAULT_FS["paper-lists"] if fs is None else fs
        return _make_dataset(
            str(fpath),
            name=name or _tag(fpath),
            fs=float(fs_used),
            force_channels=list(AIR_FORCE_CHANNELS),
            force_units=list(AIR_FORCE_UNITS),
            events=[Event(fi, ki) for fi, ki in zip(f, k)],
            provenance={
                "format": "paper-lists",
                "source_files": sources,
                "source_kinematic_order": ["elevation", "stroke", "pitch"],
                "note": "ICLR 2025 lists of tensors; kinematics remapped θ,φ,ψ → φ,θ,ψ",
            },
        )
    if isinstance(forces, np.ndarray) and isinstance(kin, np.ndarray):
        f3, k3 = _check_stacked(
            str(fpath),
            str(kpath),
            forces,
            kin,
            len(OIL_FORCE_CHANNELS),
            "F_normal, F_chord, M_x, M_y, M_z",
        )
        fs_used = DEFAULT_FS["stacked"] if fs is None else fs
        return _make_dataset(
            str(fpath),
            name=name or _tag(fpath),
            fs=float(fs_used),
            force_channels=list(OIL_FORCE_CHANNELS),
            force_units=list(OIL_FORCE_UNITS),
            events=_stacked_events(f3, k3),
            provenance={
                "format": "stacked",
                "source_files": sources,
                "source_kinematic_order": ["stroke", "elevation", "pitch"],
                **_published_split(f3.shape[0]),
            },
        )
    kinds = {True: "a list of tensors", False: "a stacked tensor"}
    raise DataFormatError(
        f"{fpath}: holds {kinds[isinstance(forces, list)]} but {kpath.name} holds "
        f"{kinds[isinstance(kin, list)]}; both files must use the same layout"
    )


# ---------------------------------------------------------------- MATLAB files

_MAT73_HEADER = b"MATLAB 7.3"


def _read_mat_v73(path: Path) -> tuple[dict[str, np.ndarray], list[str]]:
    import h5py

    out: dict[str, np.ndarray] = {}
    with open(path, "rb") as fh:
        matlab_header = fh.read(len(_MAT73_HEADER)) == _MAT73_HEADER
    try:
        with h5py.File(path, "r") as hf:
            found = sorted(hf.keys())
            for key in (MAT_KINEMATICS_KEY, MAT_FORCES_KEY):
                if key not in hf:
                    continue
                node = hf[key]
                if not isinstance(node, h5py.Dataset):
                    raise DataFormatError(
                        f"{path}: variable '{key}' is a {type(node).__name__} (struct or cell); "
                        "expected a numeric array"
                    )
                if node.dtype.kind not in "fiu":
                    raise DataFormatError(f"{path}: variable '{key}' has dtype {node.dtype}; expected real numbers")
                array = node[()]
                # MATLAB writes column-major arrays, so h5py sees the axes reversed
                if matlab_header or "MATLAB_class" in node.attrs:
                    array = array.transpose()
                out[key] = np.asarray(array)
    except DataFormatError:
        raise
    except Exception as exc:  # truncated/corrupt HDF5
        raise DataFormatError(
            f"{path}: cannot read MATLAB v7.3/HDF5 file ({_first_line(exc)}); the file is truncated or corrupt"
        ) from None
    return out, found


def _read_mat_v5(path: Path) -> tuple[dict[str, np.ndarray], list[str]]:
    import scipy.io

    try:
        found = sorted(name for name, _shape, _cls in scipy.io.whosmat(path))
        mat = scipy.io.loadmat(path, variable_names=[MAT_KINEMATICS_KEY, MAT_FORCES_KEY])
    except Exception as exc:  # truncated, corrupt or not a MAT-file
        raise DataFormatError(
            f"{path}: cannot read as a MATLAB file ({_first_line(exc)}); the file is truncated, "
            "corrupt or not a .mat file"
        ) from None
    out: dict[str, np.ndarray] = {}
    for key in (MAT_KINEMATICS_KEY, MAT_FORCES_KEY):
        if key in mat:
            value = mat[key]
            if not isinstance(value, np.ndarray) or value.dtype.kind not in "fiu":
                raise DataFormatError(
                    f"{path}: variable '{key}' is not a real numeric array (dtype "
                    f"{getattr(value, 'dtype', type(value).__name__)})"
                )
            out[key] = value
    return out, found


def load_mat(path: str | os.PathLike, fs: float | None = None, name: str | None = None) -> Dataset:
    """Load Bayiz & Cheng's ``.mat`` (``ds_pos`` [N,T,3] rad, ``ds_y_raw`` [N,T,5]), v5 or v7.3."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise DataFormatError(f"{path}: file not found; check the path")
    is_hdf5 = h5py.is_hdf5(path)
    arrays, found = _read_mat_v73(path) if is_hdf5 else _read_mat_v5(path)
    missing = [k for k in (MAT_KINEMATICS_KEY, MAT_FORCES_KEY) if k not in arrays]
    if missing:
        raise DataFormatError(
            f"{path}: missing variable(s) {', '.join(missing)} (found: {', '.join(found) or 'none'}); "
            f"expected Bayiz & Cheng's {MAT_KINEMATICS_KEY} (kinematics) and {MAT_FORCES_KEY} (forces)"
        )
    kin, forces = arrays[MAT_KINEMATICS_KEY], arrays[MAT_FORCES_KEY]
    # a single trajectory saved as a T×C matrix is one event
    kin = kin[None] if kin.ndim == 2 else kin
    forces = forces[None] if forces.ndim == 2 else forces
    where = str(path)
    f3, k3 = _check_stacked(
        f"{where} ({MAT_FORCES_KEY})",
        f"{where} ({MAT_KINEMATICS_KEY})",
        forces,
        kin,
        len(OIL_FORCE_CHANNELS),
        "F_normal, F_chord, M_x, M_y, M_z",
    )
    fs_used = DEFAULT_FS["bayiz-mat"] if fs is None else fs
    return _make_dataset(
        where,
        name=name or path.stem,
        fs=float(fs_used),
        force_channels=list(OIL_FORCE_CHANNELS),
        force_units=list(OIL_FORCE_UNITS),
        events=_stacked_events(f3, k3),
        provenance={
            "format": "bayiz-mat-v7.3" if is_hdf5 else "bayiz-mat-v5",
            "source_files": [_source_entry(path)],
            "variables": {"kinematics": MAT_KINEMATICS_KEY, "forces": MAT_FORCES_KEY},
            "source_kinematic_order": ["stroke", "elevation", "pitch"],
            **_published_split(f3.shape[0]),
        },
    )


# ---------------------------------------------------------------- dispatch


def _dataset_in_folder(folder: Path) -> Path:
    """The one dataset file in ``folder`` (a .pt pair counts once, as its forces file)."""
    files = sorted(p for p in folder.iterdir() if p.is_file())
    candidates: list[Path] = []
    unpaired: list[Path] = []
    for p in files:
        if p.suffix == ".pt" and p.name.startswith("forces"):
            partner = p.with_name(p.name.replace("forces", "kinematics", 1))
            (candidates if partner.is_file() else unpaired).append(p)
        elif p.suffix == ".pt" and p.name.startswith("kinematics"):
            if not p.with_name(p.name.replace("kinematics", "forces", 1)).is_file():
                unpaired.append(p)
        elif p.suffix in (".mat", ".npz"):
            candidates.append(p)
    if len(candidates) == 1:
        return candidates[0]
    if len(candidates) > 1:
        names = ", ".join(p.name for p in candidates)
        raise DataFormatError(f"{folder}: holds several datasets ({names}); pass one file instead")
    if unpaired:
        p = unpaired[0]
        _partner(p)  # raises the missing-partner error
    raise DataFormatError(
        f"{folder}: no dataset found; expected forces_<tag>.pt + kinematics_<tag>.pt, a Bayiz & "
        "Cheng .mat or a flapinv .npz"
    )


def load_dataset(path: str | os.PathLike, fs: float | None = None, name: str | None = None) -> Dataset:
    """Load any supported dataset (file or folder); ``fs``/``name`` override the defaults.

    Default fs: 5000 Hz for the paper's lists, 25 Hz for stacked ``.pt`` and ``.mat``, the
    stored value for ``.npz``.
    """
    if fs is not None and (
        isinstance(fs, bool) or not isinstance(fs, (int, float)) or not (np.isfinite(fs) and fs > 0)
    ):
        raise FlapinvError(f"fs={fs!r} must be a positive sampling rate in Hz")
    p = Path(path)
    if p.is_dir():
        p = _dataset_in_folder(p)
    elif not p.exists():
        raise DataFormatError(f"{p}: no such file or folder; check the path")
    suffix = p.suffix.lower()
    if suffix == ".npz":
        ds = load_npz(p)
        changes: dict[str, Any] = {}
        if fs is not None:
            changes["fs"] = float(fs)
        if name is not None:
            changes["name"] = name
        return dataclasses.replace(ds, **changes) if changes else ds
    if suffix == ".mat":
        return load_mat(p, fs=fs, name=name)
    if suffix == ".pt":
        return load_tensor_pair(p, fs=fs, name=name)
    raise DataFormatError(
        f"{p}: unknown dataset file type '{p.suffix}'; expected a .pt pair, a .mat, a .npz or their folder"
    )
