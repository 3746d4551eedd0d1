"""The plant: every wing unit's servo and passive hinges plus the rigid body, as one CasADi rollout.

Why CasADi: the closed loop must run several times faster than real time, and a Python step
loop over the wing ODE costs ~0.5 ms per step. The *same* ``flapinv.sim`` code that builds the
datasets (``PassiveWing.accelerations``, ``frames``, ``wing_reaction``, the quasi-steady load
terms) is evaluated once on CasADi symbols (numpy object arrays of ``SX``), so the plant is the
dataset's physics, not a re-derivation; only the circulatory term is restated with CasADi's
``atan2``/``sign`` (numpy's ``sign`` needs truth values). ``tests/test_controller_plant.py``
checks both against the numpy code.

Per unit, state (φ, φ̇, θ, ψ, θ̇, ψ̇, wake, peak): the servo φ̈ = ω_s²(φ_cmd − φ) − 2ζω_s φ̇
(acceleration-limited) follows the Berman–Wang command φ_cmd = φ0 + r(t)·(Φ/2)·asin(K sin 2πf(t −
t_beat))/asin K (r = raised-cosine start ramp), where Φ and φ0 move from the previous wingbeat's
values to the new ones along a raised cosine over the wingbeat — a new command never makes the
command jump (a step in amplitude at mid-stroke would jerk the wing and the body); θ and ψ obey
the passive hinges, and the wake-capture pulse is re-armed at each stroke reversal as in the
bench-air integrator. Body:
quaternion (w, x, y, z) body → world, body rates, world velocity and position (world z up),
driven by the wings' Newton–Euler reaction (wing weight excluded; the total weight acts at the
CG), a linear rate damping and an optional disturbance wrench. Fixed-step RK4, ``steps_per_beat``
steps per wingbeat (default 240: 2.9 kHz at 12 Hz, 17× coarser than the dataset integrator's
2×10⁻⁵ s; the mean lift is within 0.05 % of 4000 steps per wingbeat; at the dataset's step the
rollout reproduces the bench-air integrator to 1e-9, tested). When gcc is
available the step is generated as C, compiled once (cached under the flapinv cache folder,
keyed by the hash of the generated source) and called through ``casadi.external`` — about 8×
faster than CasADi's virtual machine, with identical results; without gcc, or if compiling
fails, the virtual machine runs it.

Simplification (documented, standard for hovering FW-MAV simulators): body motion is not fed
back into the wing aerodynamics or hinge dynamics; the flapping counter-torque it would cause is
the vehicle's ``rate_damping``. Each unit's cells are the rig's ideal cells (rigid plate, no
anti-alias filter, no sensor errors), tared at rest.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from flapinv.controller.vehicle import VehicleParams, WingModel, build_wing_model
from flapinv.data.cache import cache_dir
from flapinv.sim.aero import BodyLoads, QuasiSteadyModel
from flapinv.sim.frames import body_accelerations, body_rates, wing_axes
from flapinv.sim.hinge import GRAVITY, wing_reaction
from flapinv.sim.kinematics import split_cycle_phase
from flapinv.sim.loadcell import plate_load

Array = np.ndarray

WING_STATES = ("phi", "phi_d", "theta", "psi", "theta_d", "psi_d", "wake", "peak")
BODY_STATES = ("qw", "qx", "qy", "qz", "wx", "wy", "wz", "vx", "vy", "vz", "px", "py", "pz", "t")
N_STROKE_PARAMS = 7
"""Per-wing stroke input of a rollout: amplitude Φ (rad, peak-to-peak) at the wingbeat start and
target, Berman–Wang K (–), offset φ0 (rad) at the start and target, split-cycle δ (–) at the
start and target (:func:`stroke_input`, :func:`split_cycle_phase`)."""
N_CONTEXT = 4 + 6
"""Context of a rollout: t_beat, clamp, ramp start, ramp duration, disturbance force (world, N)
and torque (body, N·m)."""


def _num(value: object) -> float:
    return float(np.asarray(value, dtype=np.float64).reshape(-1)[0])


def _obj(e: object) -> Array:
    return np.array([e], dtype=object)


def _symbolic_circulatory(
    self: QuasiSteadyModel, wx: Array, wy: Array, wz: Array
) -> tuple[Array, tuple[Array, Array, Array, Array]]:
    """:meth:`QuasiSteadyModel.circulatory` on CasADi symbols (same formulas and constants)."""
    wx, wy, wz = wx[0], wy[0], wz[0]
    speed = ca.sqrt(wy * wy + wz * wz)
    abs_wz = ca.fabs(wz)
    alpha = ca.atan2(ca.fabs(wy), abs_wz)
    c_l = _num(self.cl_a) + _num(self.cl_b) * ca.sin(_num(self.cl_k) * alpha - _num(self.cl_o))
    c_d = _num(self.cd_a) - _num(self.cd_b) * ca.cos(_num(self.cd_k) * alpha - _num(self.cd_o))
    c_ls = c_l * ca.sign(wy * wz)
    h = _num(self.circ_half_rho_s2)
    g_c = h * (c_ls * wy - c_d * wz)
    g_n = h * (c_ls * wz + c_d * wy)
    g_mx = (_num(self.cop_slope) * alpha + _num(self.cop_offset)) * _num(self.arm_chord) * g_n
    g_rot = _num(self.rot_coef) * wx * wz / (abs_wz + _num(self.sign_eps) * speed + _num(self.tiny))
    return _obj(speed), (_obj(g_c), _obj(g_n), _obj(g_mx), _obj(g_rot))


def fluid_loads(
    model: QuasiSteadyModel, omega: tuple[Array, Array, Array], omega_dot: tuple[Array, Array, Array], wake: Array
) -> BodyLoads:
    """:meth:`QuasiSteadyModel.loads` without Wagner lag, usable on object arrays (the wake-capture
    force is not passed through ``np.asarray(..., float)``)."""
    wx, wy, wz = omega
    wxd, wyd, _ = omega_dot
    speed, g = model.circulatory(wx, wy, wz)
    circ = model.circulatory_loads(speed, *g)
    rd_n, rd_x, rd_y = model.damping_loads(wx)
    am_n, am_x, am_y = model.added_mass_loads(wx, wz, wxd, wyd)
    return BodyLoads(
        f_c=circ.f_c,
        f_n=circ.f_n + rd_n + wake + am_n,
        m_x=circ.m_x + rd_x + model.wake_arm_x * wake + am_x,
        m_y=circ.m_y + rd_y - model.arm_span * wake + am_y,
        m_z=circ.m_z,
    )


def _vec(a: Array) -> ca.SX:
    return ca.vertcat(*[a[..., i].reshape(-1)[0] for i in range(a.shape[-1])])


def _rotation(q: ca.SX) -> ca.SX:
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


@dataclass
class Rollout:
    """One rollout: ``states`` [n_steps + 1, n_x] (first row = the start state), and per step (at
    its start) ``angles`` [n, N, 3] (φ, θ, ψ rad), ``cells`` [n, N, 4] ideal tared cell readings
    (N), ``body_wrench`` [n, 6] wing force (N) and moment about the CG (N·m) in body axes,
    ``unit_wrench`` [n, N, 6] each unit's force and moment about its hinge in unit axes."""

    states: Array
    angles: Array
    cells: Array
    body_wrench: Array
    unit_wrench: Array


class Plant:
    """Rollouts of a :class:`VehicleParams` (see the module docstring).

    ``rollout(x0, strokes, context, n_beats)`` integrates ``n_beats × steps_per_beat`` RK4 steps
    with the per-wing stroke input ``strokes`` [N, 7] and the context held constant.
    """

    def __init__(self, vehicle: VehicleParams, steps_per_beat: int = 240, compile: bool = True) -> None:
        self.vehicle = vehicle
        self.steps_per_beat = int(steps_per_beat)
        self.dt = 1.0 / (vehicle.flap_hz * self.steps_per_beat)
        self.wings: list[WingModel] = [build_wing_model(w, vehicle.rig) for w in vehicle.wings]
        for wm in self.wings:
            wm.wing.model.circulatory = types.MethodType(_symbolic_circulatory, wm.wing.model)
        self.n_wings = vehicle.n_wings
        self.n_x = len(WING_STATES) * self.n_wings + len(BODY_STATES)
        self._tare = self._rest_cells()
        self._step = self._build_step()
        self.compiled = False
        if compile and shutil.which("gcc"):
            try:
                self._step, self.compiled = compiled(self._step), True
            except (subprocess.CalledProcessError, OSError, RuntimeError):
                self.compiled = False
        self._rollouts: dict[int, ca.Function] = {}

    @property
    def body_offset(self) -> int:
        return len(WING_STATES) * self.n_wings

    def initial_state(self) -> Array:
        """Wings at rest in their static equilibrium, body level at the origin, t = 0."""
        x = np.zeros(self.n_x)
        for i, wm in enumerate(self.wings):
            th, ps = wm.wing.static_equilibrium()
            x[8 * i + 2], x[8 * i + 3] = float(np.ravel(th)[0]), float(np.ravel(ps)[0])
        x[self.body_offset] = 1.0
        return x

    def _rest_cells(self) -> list[Array]:
        """Cell readings of each unit at rest (the tare), from the numpy physics."""
        layout = self.vehicle.cell_layout.statics_matrix()
        out = []
        for wm in self.wings:
            th, ps = (float(np.ravel(a)[0]) for a in wm.wing.static_equilibrium())
            z = np.zeros(1)
            axes = wing_axes(z, np.array([th]), np.array([ps]))
            omega = body_rates(z, np.array([th]), z, np.array([ps]), z)
            fluid = BodyLoads(z, z, z, z, z)
            force, moment = wing_reaction(axes, omega, (z, z, z), fluid, wm.mass, GRAVITY)
            f_z, m_x, m_y = plate_load(force, moment, self.vehicle.rig.hinge_height)
            out.append(layout @ np.array([-f_z[0], -m_x[0], m_y[0]]))
        return out

    def _wing_terms(
        self, i: int, xw: ca.SX, acc: ca.SX
    ) -> tuple[ca.SX, ca.SX, ca.SX, tuple[ca.SX, ca.SX], tuple[Array, Array]]:
        """θ̈, ψ̈, Ω² and the unit's reaction (without / with wing weight) for wing ``i``."""
        wm = self.wings[i]
        phi, phi_d, th, ps, th_d, ps_d, wake = (_obj(xw[k]) for k in range(7))
        th_dd, ps_dd, speed2, _ = wm.wing.accelerations(
            phi_d, _obj(acc), np.stack([th, ps]), np.stack([th_d, ps_d]), wake
        )
        omega = body_rates(phi_d, th, th_d, ps, ps_d)
        omega_dot = body_accelerations(phi_d, _obj(acc), th, th_d, th_dd, ps, ps_d, ps_dd)
        fluid = fluid_loads(wm.wing.model, omega, omega_dot, wake)
        axes = wing_axes(phi, th, ps)
        f0, m0 = wing_reaction(axes, omega, omega_dot, fluid, wm.mass, 0.0)
        fg, mg = wing_reaction(axes, omega, omega_dot, fluid, wm.mass, GRAVITY)
        return th_dd[0], ps_dd[0], speed2[0], (_vec(f0), _vec(m0)), (fg, mg)

    def _build_step(self) -> ca.Function:
        v = self.vehicle
        n, nw = self.n_wings, len(WING_STATES)
        b0 = self.body_offset
        x = ca.SX.sym("x", self.n_x)
        u = ca.SX.sym("u", N_STROKE_PARAMS * n)
        c = ca.SX.sym("c", N_CONTEXT)
        t_beat, clamp, ramp0, ramp_len = c[0], c[1], c[2], c[3]
        f_dist, m_dist = c[4:7], c[7:10]
        omega_f = 2.0 * math.pi * v.flap_hz
        inertia = np.asarray(v.inertia)
        damping = np.asarray(v.rate_damping)
        mounts = [(m.matrix, m.handedness, np.asarray(m.hinge)) for m in v.mounts]
        statics = v.cell_layout.statics_matrix()
        h = v.rig.hinge_height

        def deriv(xs: ca.SX, with_outputs: bool) -> tuple[ca.SX, list[Any], ca.SX]:
            t = xs[-1]
            ramp_u = ca.fmin(ca.fmax((t - ramp0) / ca.fmax(ramp_len, 1e-9), 0.0), 1.0)
            ramp = 0.5 * (1.0 - ca.cos(math.pi * ramp_u))
            dx = []
            force_b = ca.SX.zeros(3)
            moment_b = ca.SX.zeros(3)
            outs: list[Any] = []  # per wing: (angles, cells, unit wrench, Ω²) or Ω² alone
            for i, wm in enumerate(self.wings):
                xw = xs[nw * i : nw * (i + 1)]
                a0, a1, k_bw, o0, o1, s0, s1 = (u[N_STROKE_PARAMS * i + j] for j in range(N_STROKE_PARAMS))
                k_bw = ca.fmin(ca.fmax(k_bw, 1e-3), 1.0)
                blend = ca.fmin(ca.fmax((t - t_beat) * v.flap_hz, 0.0), 1.0)
                blend = 0.5 * (1.0 - ca.cos(math.pi * blend))
                split = s0 + blend * (s1 - s0)
                warped = split_cycle_phase((t - t_beat) * v.flap_hz, split, ca)
                symmetric = ca.asin(k_bw * ca.sin(omega_f * (t - t_beat))) / ca.asin(k_bw)
                shape = ca.if_else(
                    split == 0.0, symmetric, ca.asin(k_bw * ca.sin(2.0 * math.pi * warped)) / ca.asin(k_bw)
                )
                cmd = o0 + blend * (o1 - o0) + ramp * 0.5 * (a0 + blend * (a1 - a0)) * shape
                w_s = wm.servo_omega
                acc = w_s * w_s * (cmd - xw[0]) - 2.0 * wm.servo_zeta * w_s * xw[1]
                acc = ca.fmin(ca.fmax(acc, -wm.servo_max_accel), wm.servo_max_accel)
                th_dd, ps_dd, speed2, (f_u, m_u), (fg, mg) = self._wing_terms(i, xw, acc)
                dx += [xw[1], acc, xw[4], xw[5], th_dd, ps_dd, 0.0, 0.0]
                a, hand, hinge = mounts[i]
                f_i = ca.mtimes(ca.DM(a), f_u)
                m_i = hand * ca.mtimes(ca.DM(a), m_u) + ca.cross(ca.DM(hinge), f_i)
                force_b += f_i
                moment_b += m_i
                if with_outputs:
                    f_z, m_x, m_y = plate_load(fg, mg, h)
                    load = ca.vertcat(-f_z[0], -m_x[0], m_y[0])
                    cells = ca.mtimes(ca.DM(statics), load) - ca.DM(self._tare[i])
                    outs.append((ca.vertcat(xw[0], xw[2], xw[3]), cells, ca.vertcat(f_u, m_u), speed2))
                else:
                    outs.append(speed2)
            q = xs[b0 : b0 + 4]
            w = xs[b0 + 4 : b0 + 7]
            vel = xs[b0 + 7 : b0 + 10]
            iw = ca.DM(inertia) * w
            w_dot = (moment_b + m_dist - ca.DM(damping) * w - ca.cross(w, iw)) / ca.DM(inertia)
            rot = _rotation(q)
            v_dot = ca.mtimes(rot, force_b) / v.mass + f_dist / v.mass - ca.DM([0.0, 0.0, GRAVITY])
            qw, qx, qy, qz = q[0], q[1], q[2], q[3]
            q_dot = 0.5 * ca.vertcat(
                -qx * w[0] - qy * w[1] - qz * w[2],
                qw * w[0] + qy * w[2] - qz * w[1],
                qw * w[1] - qx * w[2] + qz * w[0],
                qw * w[2] + qx * w[1] - qy * w[0],
            )
            free = 1.0 - clamp
            body = ca.vertcat(q_dot, w_dot, v_dot, vel) * free
            return ca.vertcat(*dx, body, 1.0), outs, ca.vertcat(force_b, moment_b)

        dt = self.dt
        k1, outs, wrench = deriv(x, True)
        k2, _, _ = deriv(x + 0.5 * dt * k1, False)
        k3, _, _ = deriv(x + 0.5 * dt * k2, False)
        k4, _, _ = deriv(x + dt * k3, False)
        x_new = x + dt / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
        parts = []
        for i, wm in enumerate(self.wings):
            o = nw * i
            speed2 = outs[i][3]
            peak = ca.fmax(x[o + 7], speed2)
            rev = x_new[o + 1] * x[o + 1] < 0.0
            sign = -ca.sign(x_new[o + 1] * ca.cos(x_new[o + 2]) * ca.cos(x_new[o + 3]))
            tau = wm.params.wake_tau_cycles / v.flap_hz
            wake = ca.if_else(rev, sign * wm.wake_scale * peak, x[o + 6] * math.exp(-dt / tau))
            parts.append(ca.vertcat(x_new[o : o + 6], wake, ca.if_else(rev, 0.0, peak)))
        q_new = x_new[b0 : b0 + 4]
        q_new = q_new / ca.norm_2(q_new)
        x_next = ca.vertcat(*parts, q_new, x_new[b0 + 4 :])
        y = ca.vertcat(*[o[0] for o in outs], *[o[1] for o in outs], wrench, *[o[2] for o in outs])
        return ca.Function("plant_step", [x, u, c], [x_next, y], {"cse": True})

    def prepare(self, n_beats: float = 1.0) -> None:
        """Build the rollout function of ``n_beats`` wingbeats now (CasADi's ``mapaccum`` of the
        step, ~0.3 s), so that the first :meth:`rollout` of a run does not pay for it."""
        self._rollout_function(int(round(self.steps_per_beat * n_beats)))

    def _rollout_function(self, n_steps: int) -> ca.Function:
        if n_steps not in self._rollouts:
            self._rollouts[n_steps] = self._step.mapaccum("plant_rollout", n_steps)
        return self._rollouts[n_steps]

    def rollout(self, x0: Array, strokes: Array, context: Array, n_beats: float = 1.0) -> Rollout:
        """Integrate ``n_beats`` wingbeats (a whole number of steps) from ``x0`` with per-wing
        ``strokes`` [N, 7] (:func:`stroke_input`) and ``context`` (see :data:`N_CONTEXT`; build it
        with :func:`make_context`)."""
        n = self.n_wings
        n_steps = int(round(self.steps_per_beat * n_beats))
        if n_steps < 1 or abs(n_steps - self.steps_per_beat * n_beats) > 1e-9:
            raise ValueError(f"{n_beats} wingbeats is not a whole number of {self.steps_per_beat}-step beats")
        fn = self._rollout_function(n_steps)
        xs, ys = fn(x0, np.asarray(strokes, dtype=np.float64).reshape(-1), np.asarray(context, dtype=np.float64))
        xs = np.asarray(xs).T
        ys = np.asarray(ys).T
        states = np.vstack([np.asarray(x0, dtype=np.float64)[None, :], xs])
        a, b = 3 * n, 7 * n
        return Rollout(
            states=states,
            angles=ys[:, :a].reshape(-1, n, 3),
            cells=ys[:, a:b].reshape(-1, n, 4),
            body_wrench=ys[:, b : b + 6],
            unit_wrench=ys[:, b + 6 :].reshape(-1, n, 6),
        )


def stroke_input(previous: Array, new: Array) -> Array:
    """Rollout input [N, 7] from the previous and the new stroke commands [N, 3] (Φ, K, φ0) or
    [N, 4] (Φ, K, φ0, split-cycle δ; δ = 0 without the column): amplitude, offset and δ blend from
    ``previous`` to ``new`` over the wingbeat, K is ``new``'s."""
    p, q = (_with_split(np.asarray(a, dtype=np.float64)) for a in (previous, new))
    return np.stack([p[:, 0], q[:, 0], q[:, 1], p[:, 2], q[:, 2], p[:, 3], q[:, 3]], axis=1)


def _with_split(strokes: Array) -> Array:
    if strokes.shape[1] == 4:
        return strokes
    return np.concatenate([strokes[:, :3], np.zeros((len(strokes), 1))], axis=1)


def make_context(
    t_beat: float,
    clamp: bool = False,
    ramp_start: float = 0.0,
    ramp_duration: float = 0.0,
    disturbance_force: Array | None = None,
    disturbance_torque: Array | None = None,
) -> Array:
    """Context vector of a rollout: phase reference ``t_beat`` (s), ``clamp`` the body in place,
    start ramp over [ramp_start, ramp_start + ramp_duration] (s), disturbance force (world, N)
    and torque (body, N·m) held over the rollout."""
    f = np.zeros(3) if disturbance_force is None else np.asarray(disturbance_force, dtype=np.float64)
    m = np.zeros(3) if disturbance_torque is None else np.asarray(disturbance_torque, dtype=np.float64)
    return np.concatenate([[t_beat, float(clamp), ramp_start, ramp_duration], f, m])


def quaternion_to_euler(q: Array) -> Array:
    """(roll, pitch, yaw) [..., 3] in rad (ZYX convention) from quaternions (w, x, y, z) [..., 4]."""
    w, x, y, z = (q[..., i] for i in range(4))
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def compiled(fn: ca.Function, cc: str = "gcc") -> ca.Function:
    """``fn`` generated as C, compiled with ``cc -O2`` into the cache folder (reused when the
    generated source is unchanged) and loaded with ``casadi.external``."""
    folder = cache_dir() / "controller"
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / f"{fn.name()}.c"
        gen = ca.CodeGenerator(src.name, {"with_header": False})
        gen.add(fn)
        gen.generate(tmp + "/")
        digest = hashlib.sha256(src.read_bytes()).hexdigest()[:16]
        lib = folder / f"{fn.name()}-{digest}.so"
        if not lib.exists():
            part = folder / f".{lib.name}.{os.getpid()}.tmp"
            subprocess.run(
                [cc, "-O2", "-shared", "-fPIC", "-o", str(part), str(src), "-lm"], check=True, capture_output=True
            )
            part.replace(lib)
    return ca.external(fn.name(), str(lib))
