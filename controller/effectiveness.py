"""Control effectiveness: vehicle geometry and wing characterization → body wrench per wing command.

As PX4's control_allocator keeps ``ActuatorEffectiveness`` apart from the allocation method, this
module only says what the wings do to the body; :mod:`flapinv.controller.allocation` solves for
the commands. Per-wing variables u = (lift L_1…L_N in N, stroke offset φ0_1…φ0_N in rad); body
wrench w = (thrust N, roll, pitch, yaw N·m) about the CG (:data:`~flapinv.controller.vehicle.WRENCH_AXES`).

Lift: the characterization's affine mean-wrench model w(L) = w0 + w1·L (force and moment about
the hinge, unit axes; :meth:`WingCharacterization.affine_wrench`), bounded by its lift range. Offset: a
stroke offset rotates the whole wingbeat about the stroke axis, and the unit's physics is
symmetric about that axis (gravity lies along it), so the mean wrench becomes R_z(φ0)·w(L)
exactly (:func:`body_wrench`); the effectiveness linearises it at φ0 = 0 and the hover lift,
∂w/∂φ0 = ẑ × w(L_hover), bounded by ±``max_offset`` (the training data has no offsets, so the
inverse model is only asked for the amplitude; the offset is a separate stroke-bias channel, as
DelFly/Flapper use separate servos for pitch and yaw). Each unit's wrench is mapped through its
mount to the body (:func:`~flapinv.controller.vehicle.unit_wrench_to_body`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flapinv.controller.vehicle import body_wrench_command_axes, unit_wrench_to_body

if TYPE_CHECKING:
    from flapinv.controller.characterization import WingCharacterization
    from flapinv.controller.split_cycle import SplitSweep
    from flapinv.controller.vehicle import VehicleParams

Array = np.ndarray


@dataclass(frozen=True)
class Effectiveness:
    """The linearised wrench model w ≈ ``matrix`` @ u + ``offset`` of one vehicle (SI units).

    ``matrix`` B [4, 2N] (N or N·m per N of lift, per rad of offset; lift columns first),
    ``offset`` c0 [4] (the wrench at zero lift and offset), ``lower``/``upper`` [2N] the
    variables' envelope, ``trim`` [2N] the hover point the offset columns are linearised at
    (hover lift per wing, zero offset).
    """

    matrix: Array
    offset: Array
    lower: Array
    upper: Array
    trim: Array


def _hover_lift(vehicle: VehicleParams) -> float:
    """Mean lift per wing (N) that carries the weight, with the mean tilt of the stroke axes."""
    return vehicle.weight / vehicle.n_wings / _mean_tilt(vehicle)


def _mean_tilt(vehicle: VehicleParams) -> float:
    """Mean vertical component of the units' stroke axes (–; 1 = all stroke planes horizontal)."""
    return float(np.mean([m.matrix[2, 2] for m in vehicle.mounts]))


def vehicle_effectiveness(
    vehicle: VehicleParams, characterization: WingCharacterization, max_offset: float = math.radians(10.0)
) -> Effectiveness:
    """The effectiveness of ``vehicle`` with every wing as ``characterization`` (see the module docstring)."""
    w0, w1, _ = characterization.affine_wrench()
    n = vehicle.n_wings
    w_hover = w0 + w1 * vehicle.weight / n / _mean_tilt(vehicle)
    z = np.array([0.0, 0.0, 1.0])
    dw = np.concatenate([np.cross(z, w_hover[:3]), np.cross(z, w_hover[3:])])
    lift_cols, offset_cols, offset = [], [], np.zeros(4)
    for mount in vehicle.mounts:
        f0, m0 = unit_wrench_to_body(mount, w0[:3], w0[3:])
        offset += body_wrench_command_axes(f0, m0)
        lift_cols.append(body_wrench_command_axes(*unit_wrench_to_body(mount, w1[:3], w1[3:])))
        offset_cols.append(body_wrench_command_axes(*unit_wrench_to_body(mount, dw[:3], dw[3:])))
    lo, hi = characterization.lift_range
    return Effectiveness(
        matrix=np.stack(lift_cols + offset_cols, axis=1),
        offset=offset,
        lower=np.concatenate([np.full(n, lo), np.full(n, -max_offset)]),
        upper=np.concatenate([np.full(n, hi), np.full(n, max_offset)]),
        trim=np.concatenate([np.full(n, _hover_lift(vehicle)), np.zeros(n)]),
    )


def split_columns(vehicle: VehicleParams, sweep: SplitSweep) -> Array:
    """Effectiveness [4, N] of each wing's split-cycle δ (per unit of δ) at the hover lift and
    δ = 0, from the split sweep's ∂(unit wrench)/∂δ at constant lift (:mod:`flapinv.controller.split_cycle`)."""
    dw = sweep.split_derivative(_hover_lift(vehicle))
    return np.stack([body_wrench_command_axes(*unit_wrench_to_body(m, dw[:3], dw[3:])) for m in vehicle.mounts], axis=1)


def body_wrench(vehicle: VehicleParams, characterization: WingCharacterization, u: Array) -> Array:
    """The wrench model itself, not linearised: (thrust, roll, pitch, yaw) [4] of the per-wing
    variables ``u`` [2N], each unit's affine wrench w0 + w1·L_i rotated by R_z(φ0_i) about its
    stroke axis and mapped to the body."""
    w0, w1, _ = characterization.affine_wrench()
    n = vehicle.n_wings
    u = np.asarray(u, dtype=np.float64)
    total = np.zeros(4)
    for i, mount in enumerate(vehicle.mounts):
        w = w0 + w1 * u[i]
        c, s = math.cos(u[n + i]), math.sin(u[n + i])
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        total += body_wrench_command_axes(*unit_wrench_to_body(mount, rz @ w[:3], rz @ w[3:]))
    return total
