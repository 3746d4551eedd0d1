"""Prescribed-kinematics replay: the wing loads the bench-air physics gives for given angle series.

Why: an inverse model is judged by the forces its answer would make, not only by its angle error
(a 2° error at mid-stroke costs lift; the same error at reversal costs little). The replay takes
an angle series (φ, θ, ψ) — measured, or predicted by a model — and computes, with one event's
drawn physics (:mod:`flapinv.sim.bench_air` per-event parameters: wing mass, rotational
coefficients, circulation scale), the quasi-steady aerodynamic loads and the wing's reaction on
the shaft (force and moment about the hinge, world axes; :func:`flapinv.sim.hinge.wing_reaction`).

The angles are prescribed, so hinges, servo and sensor chain play no part; rates and
accelerations come from central differences of the series after a zero-phase low-pass
(``cutoff_hz``, 4th-order Butterworth, forward-backward), applied identically to every series so
that camera noise does not dominate the accelerations and a series equal to the reference gives
exactly the reference's loads. Wake capture is left out (it depends on the history of reversals
of the free hinge motion); it is left out of every series alike.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import butter, sosfiltfilt

from flapinv.errors import FlapinvError
from flapinv.sim.aero import AeroParams, QuasiSteadyModel
from flapinv.sim.bench_air import BenchAirConfig, _fluid_world, _planform
from flapinv.sim.frames import body_accelerations, body_rates, wing_axes
from flapinv.sim.geometry import wing_mass
from flapinv.sim.hinge import GRAVITY, wing_reaction

Array = np.ndarray

PHYSICS_KEYS = ("rod_mass", "c_rot", "c_rd", "circulation_scale")
"""The per-event parameters the replay needs (drawn by :func:`flapinv.sim.bench_air.draw_parameters`)."""


@dataclass(frozen=True)
class WingLoads:
    """Replayed loads [T, 3] (world axes): the wing's ``force`` (N) and ``moment`` (N·m, about the
    hinge) on the shaft, and the ``fluid`` force alone (N; quasi-steady, no wake capture)."""

    force: Array
    moment: Array
    fluid: Array


def rig_config(config: dict[str, Any] | None) -> BenchAirConfig:
    """The :class:`BenchAirConfig` of a dataset's provenance ``config`` (lists back to tuples)."""
    if not isinstance(config, dict):
        raise FlapinvError(
            "round trip: the dataset has no bench-air simulator config in its provenance; "
            "the force replay needs a simulated bench-air dataset"
        )
    names = {f.name for f in dataclasses.fields(BenchAirConfig)}
    kwargs: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v) for k, v in config.items() if k in names}
    return BenchAirConfig(**kwargs)


def smooth(angles: Array, fs: float, cutoff_hz: float) -> Array:
    """Zero-phase 4th-order Butterworth low-pass of ``angles`` [T, ...] along time."""
    sos = butter(4, cutoff_hz, btype="low", fs=fs, output="sos")
    return sosfiltfilt(sos, angles, axis=0)


def replay(
    angles: Array, fs: float, params: dict[str, Any], cfg: BenchAirConfig, cutoff_hz: float = 150.0
) -> WingLoads:
    """Loads of the angle series ``angles`` [T, 3] (φ, θ, ψ rad at ``fs`` Hz) for one event's
    physics ``params`` on rig ``cfg`` (see the module docstring)."""
    angles = np.asarray(angles, dtype=np.float64)
    if angles.ndim != 2 or angles.shape[1] != 3 or len(angles) < 16:
        raise FlapinvError(f"round trip: angle series of shape {angles.shape} must be [T >= 16, 3]")
    missing = [k for k in PHYSICS_KEYS if k not in params]
    if missing:
        raise FlapinvError(
            f"round trip: event parameters lack {', '.join(missing)}; the force replay needs "
            "a simulated bench-air dataset"
        )
    p = {k: np.asarray([float(params[k])]) for k in PHYSICS_KEYS}
    a = smooth(angles, fs, cutoff_hz)[:, :, None]
    rate = np.gradient(a, 1.0 / fs, axis=0)
    acc = np.gradient(rate, 1.0 / fs, axis=0)
    (phi, th, ps), (phi_d, th_d, ps_d), (phi_dd, th_dd, ps_dd) = (
        tuple(x[:, i] for i in range(3)) for x in (a, rate, acc)
    )
    planform = _planform(cfg)
    model = QuasiSteadyModel(
        AeroParams(
            rho=cfg.rho,
            c_rot=p["c_rot"],
            c_rd=p["c_rd"],
            circulation_scale=p["circulation_scale"],
            coefficients=cfg.coefficients,
        ),
        planform.integrals(),
    )
    mass = wing_mass(planform, cfg.membrane_areal_density, p["rod_mass"])
    omega = body_rates(phi_d, th, th_d, ps, ps_d)
    omega_dot = body_accelerations(phi_d, phi_dd, th, th_d, th_dd, ps, ps_d, ps_dd)
    fluid = model.loads(omega, omega_dot, 0.0, None)
    axes = wing_axes(phi, th, ps)
    force, moment = wing_reaction(axes, omega, omega_dot, fluid, mass, GRAVITY)
    return WingLoads(force=force[:, 0], moment=moment[:, 0], fluid=_fluid_world(axes, fluid)[:, 0])


def wingbeat_means(loads: WingLoads, fs: float, flap_hz: float) -> tuple[Array, Array]:
    """Means over each whole wingbeat from the series start: force [B, 3] and moment [B, 3]."""
    per_beat = fs / flap_hz
    n_beats = int(len(loads.force) // per_beat)
    edges = np.rint(np.arange(n_beats + 1) * per_beat).astype(np.int64)
    f = np.array([loads.force[a:b].mean(axis=0) for a, b in zip(edges[:-1], edges[1:])]).reshape(-1, 3)
    m = np.array([loads.moment[a:b].mean(axis=0) for a, b in zip(edges[:-1], edges[1:])]).reshape(-1, 3)
    return f, m
