"""MAVLink's frames ↔ the controller's frames.

MAVLink attitude and position messages use a local NED world frame and a FRD body frame; the
controller layer uses a world frame with z up and x along the release heading (NWU: north,
west, up) and a FLU body frame. Both pairs differ by a rotation of π about x, so a quaternion
(w, x, y, z) maps to (w, x, −y, −z) and a vector (x, y, z) to (x, −y, −z), in both directions.
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray
_FLIP = np.array([1.0, -1.0, -1.0])
_FLIP_Q = np.array([1.0, 1.0, -1.0, -1.0])


def flip_vector(v: Array) -> Array:
    """A vector between NED/FRD and NWU/FLU (the map is its own inverse)."""
    return np.asarray(v, dtype=np.float64) * _FLIP


def flip_quaternion(q: Array) -> Array:
    """An attitude quaternion (w, x, y, z) between NED→FRD and NWU→FLU (its own inverse)."""
    return np.asarray(q, dtype=np.float64) * _FLIP_Q


def flip_xyz(x: float, y: float, z: float) -> tuple[float, float, float]:
    """:func:`flip_vector` of one vector in Python floats (the same values, for the bridge's
    per-message checks, where an array's per-call cost dominates)."""
    return (float(x), -float(y), -float(z))


def flip_wxyz(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """:func:`flip_quaternion` of one quaternion in Python floats."""
    return (float(w), float(x), -float(y), -float(z))
