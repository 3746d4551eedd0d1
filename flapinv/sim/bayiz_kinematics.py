"""The bundled real wing kinematics of Bayiz & Cheng (2021): load and verify.

``flapinv/assets/bayiz2021_kinematics.pt`` is the ``ds_pos`` variable of their
``flapping_wing_aerodynamics.mat`` (548 trajectories × 470 samples at 25 Hz × stroke, deviation,
rotation in rad), as redistributed by the ICLR 2025 paper's repository; see the README next to it.
The sha256 is checked on every load so a corrupt or replaced file never silently changes data.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np

from flapinv.errors import DataFormatError

ASSET_PATH = Path(__file__).resolve().parent.parent / "assets" / "bayiz2021_kinematics.pt"
SHA256 = "ab298181cc3bef176a9967f34642a05b1e31b28647a63ffff3bcb28d5bdbae27"
SHAPE = (548, 470, 3)
FS_HZ = 25.0
CHANNELS = ("stroke", "deviation", "rotation")
CITATION = (
    "Bayiz, Y. E. & Cheng, B. (2021) State-space aerodynamic model reveals high force control "
    "authority and predictability in flapping flight. J. R. Soc. Interface 18: 20210222"
)
DOI = "10.1098/rsif.2021.0222"
DATA_DOI = "10.17632/cjj6y9ryms.1"
DATA_DOI_ALT = "10.5061/dryad.zgmsbccbs"
N_TRAIN = 512

_FIX = "reinstall flapinv or restore flapinv/assets/bayiz2021_kinematics.pt from the repository"


def load_bayiz_kinematics(path: str | Path | None = None, expected_sha256: str | None = SHA256) -> np.ndarray:
    """The trajectories as a C-contiguous float32 array [n, T, 3] (stroke, deviation, rotation, rad).

    Raises :class:`DataFormatError` naming the file when it is missing, its sha256 differs from
    ``expected_sha256`` (None skips the check), it is truncated/unreadable, it does not hold a
    tensor, or the tensor is not [n, T, 3] finite floats.
    """
    p = Path(path) if path is not None else ASSET_PATH
    if not p.is_file():
        raise DataFormatError(f"{p}: kinematics file not found; {_FIX}")
    import torch  # here, not at import: the registry and the controller import this module without reading the file

    data = p.read_bytes()
    actual = hashlib.sha256(data).hexdigest()
    if expected_sha256 is not None and actual != expected_sha256:
        raise DataFormatError(
            f"{p}: sha256 {actual} does not match the expected {expected_sha256} (file corrupt or replaced); {_FIX}"
        )
    try:
        obj = torch.load(io.BytesIO(data), weights_only=True)
    except Exception as exc:
        raise DataFormatError(
            f"{p}: cannot be read by torch.load ({type(exc).__name__}); the file is truncated or "
            f"not a torch tensor file; {_FIX}"
        ) from None
    if not isinstance(obj, torch.Tensor):
        raise DataFormatError(f"{p}: holds a {type(obj).__name__}, not a tensor; {_FIX}")
    if obj.ndim != 3 or obj.shape[2] != 3 or not obj.is_floating_point():
        raise DataFormatError(
            f"{p}: tensor has shape {tuple(obj.shape)} and dtype {obj.dtype}, expected float [n, T, 3] "
            f"(stroke, deviation, rotation); {_FIX}"
        )
    arr = obj.contiguous().numpy().astype(np.float32, copy=False)
    if not np.isfinite(arr).all():
        raise DataFormatError(f"{p}: kinematics contain NaN or Inf; {_FIX}")
    return np.ascontiguousarray(arr)
