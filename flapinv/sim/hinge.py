"""Passive elevation and pitch hinges of a wing on a driven stroke shaft, and the wing's reaction.

The wing is a rigid flat plate rotating about a fixed pivot O on the stroke axis, with stroke φ
prescribed (the servo) and elevation θ, pitch ψ free behind damped torsional springs
τ_θ = −k_θ(θ − θ0) − c_θθ̇, τ_ψ = −k_ψ(ψ − ψ0) − c_ψψ̇ (docs/physics.md §2.1–2.2, full 3-DOF form).
Kane's equations with partial angular velocities J_θ, J_ψ (body axes) give
M(q)·q̈ = J_qᵀ[M_fluid + M_gravity − ω × I_O ω − J_tot(J_φ φ̈ + J̇ q̇)] + τ,
where J_tot = I_O + I_added: the added-mass moment is linear in ω̇, so it is moved to the left
(added pitch inertia, docs/physics.md §1.5) and the explicit integrator stays stable. Inertial
coupling to stroke acceleration, the centrifugal "propeller" moment, gravity and centrifugal
stiffening of the elevation hinge all come out of these terms, not from hand expansions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flapinv.sim.aero import JONES_A, JONES_B, QuasiSteadyModel
from flapinv.sim.geometry import MassProperties

Array = np.ndarray

GRAVITY = 9.81
"""Standard gravity (m/s²)."""


@dataclass(frozen=True)
class HingeParams:
    """Torsional springs of the elevation (θ) and pitch (ψ) hinges. ``k_*`` stiffness
    (N·m/rad), ``c_*`` damping (N·m·s/rad), ``*0`` rest angle (rad). Scalars or per-event arrays."""

    k_theta: Array | float
    c_theta: Array | float
    k_psi: Array | float
    c_psi: Array | float
    theta0: Array | float = 0.0
    psi0: Array | float = 0.0


class PassiveWing:
    """Right-hand side of the passive θ, ψ dynamics for a batch of wings (last axis = event).

    ``wagner`` adds the Jones lag states of the circulatory loads (8 per wing).
    """

    def __init__(
        self,
        mass: MassProperties,
        model: QuasiSteadyModel,
        hinge: HingeParams,
        gravity: float = GRAVITY,
        wagner: bool = False,
    ) -> None:
        n = int(np.broadcast(mass.mass, hinge.k_theta, hinge.k_psi, np.asarray(model.rot_coef)).size)

        def ev(value: Array | float) -> Array:
            return np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)))

        self.n = n
        self.model = model.for_events(n)
        self.hinge = HingeParams(*(ev(getattr(hinge, f)) for f in HingeParams.__dataclass_fields__))
        self.wagner = wagner
        m = self.model
        self.a_span = ev(mass.j_span)
        self.b_chord = ev(mass.j_chord)
        self.p_xy = ev(mass.p_xy)
        self.a_plus_b = self.a_span + self.b_chord
        self.jxx = self.a_span + m.am_xx
        self.jxy = -self.p_xy + m.am_xy
        self.jyy = self.b_chord + m.am_yy
        self.jzz = self.a_plus_b
        self.g_mx = ev(gravity * np.asarray(mass.mx))
        self.g_my = ev(gravity * np.asarray(mass.my))
        self._jones_a0, self._jones_a1 = ev(JONES_A[0]), ev(JONES_A[1])
        self._jones_b = np.asarray(JONES_B).reshape(2, 1, 1) * np.ones((2, 1, n))
        self._half = ev(0.5)

    def accelerations(
        self,
        phi_d: Array,
        phi_dd: Array,
        q: Array,
        qd: Array,
        wake: Array,
        z: Array | None = None,
    ) -> tuple[Array, Array, Array, Array | None]:
        """θ̈, ψ̈ (rad/s²) for stroke rate/acceleration ``phi_d``, ``phi_dd`` [n], angles ``q`` =
        [θ, ψ] and rates ``qd`` [2, n], signed wake-capture force ``wake`` (N) and, with Wagner,
        the lag states ``z`` [2, 4, n]. Also returns Ω² (squared speed per unit span, for the
        wake-capture bookkeeping) and dz/dt (None without Wagner).
        """
        m = self.model
        h = self.hinge
        s = np.sin(q)
        c = np.cos(q)
        sth = s[0]
        sps = s[1]
        cth = c[0]
        cps = c[1]
        thd = qd[0]
        psd = qd[1]
        pc = phi_d * cth
        wx = phi_d * sth - psd
        wy = thd * sps - pc * cps
        wz = -(pc * sps + thd * cps)
        speed, g = m.circulatory(wx, wy, wz)
        dz = None
        if z is not None:
            gs = np.stack(g)
            dz = self._jones_b * (m.wagner_rate_per_speed * speed) * (gs - z)
            g = self._half * gs + self._jones_a0 * z[0] + self._jones_a1 * z[1]
        g_c, g_n, g_mx, g_rot = g[0], g[1], g[2], g[3]
        wxa = wx * np.abs(wx)
        wxz = wx * wz
        cs = cth * sps
        cc = cth * cps
        mx = (
            speed * (g_mx + m.arm_rot_chord * g_rot)
            - m.rd_moment * wxa
            + m.wake_arm_x * wake
            + m.am_xy * wxz
            + self.g_my * cs
        )
        my = (
            m.rd_moment_y * wxa
            - speed * (m.arm_span * g_n + m.arm_rot_span * g_rot)
            - m.arm_span * wake
            + m.am_yy * wxz
            - self.g_mx * cs
        )
        mz = speed * m.arm_span * g_c + self.g_mx * cc + self.g_my * sth
        p = self.a_span * wx - self.p_xy * wy
        qq = self.b_chord * wy - self.p_xy * wx
        r = self.a_plus_b * wz
        mx -= wy * r - wz * qq
        my -= wz * p - wx * r
        mz -= wx * qq - wy * p
        ux = sth * phi_dd + pc * thd
        tp = psd * thd
        uy = phi_d * (sth * cps * thd + cs * psd) + cps * tp - cc * phi_dd
        uz = phi_d * (sth * sps * thd - cc * psd) + sps * tp - cs * phi_dd
        vx = mx - self.jxx * ux - self.jxy * uy
        vy = my - self.jxy * ux - self.jyy * uy
        vz = mz - self.jzz * uz
        q_th = sps * vy - cps * vz - h.k_theta * (q[0] - h.theta0) - h.c_theta * thd
        q_ps = -vx - h.k_psi * (q[1] - h.psi0) - h.c_psi * psd
        m_tt = sps * sps * self.jyy + cps * cps * self.jzz
        m_tp = -sps * self.jxy
        inv_det = 1.0 / (m_tt * self.jxx - m_tp * m_tp)
        th_dd = (self.jxx * q_th - m_tp * q_ps) * inv_det
        ps_dd = (m_tt * q_ps - m_tp * q_th) * inv_det
        return th_dd, ps_dd, speed * speed, dz

    def static_equilibrium(self, n_iter: int = 60) -> tuple[Array, Array]:
        """Rest angles (θ, ψ) under gravity and the springs with the stroke at rest.

        Why: events start from rest, so the integrator starts exactly at equilibrium and the
        tare (initial reading) is the static load.
        """
        h = self.hinge
        shape = np.broadcast(self.g_mx, h.k_theta, h.k_psi).shape
        th = np.broadcast_to(np.asarray(h.theta0, dtype=np.float64), shape).copy()
        ps = np.broadcast_to(np.asarray(h.psi0, dtype=np.float64), shape).copy()
        for _ in range(n_iter):
            th = h.theta0 - (self.g_mx * np.cos(th) + self.g_my * np.sin(th) * np.cos(ps)) / h.k_theta
            ps = h.psi0 - self.g_my * np.cos(th) * np.sin(ps) / h.k_psi
        return th, ps


def wing_reaction(
    axes: tuple[Array, Array, Array],
    omega: tuple[Array, Array, Array],
    omega_dot: tuple[Array, Array, Array],
    fluid: tuple[Array, Array, Array, Array, Array],
    mass: MassProperties,
    gravity: float = GRAVITY,
) -> tuple[Array, Array]:
    """Force and moment (about the pivot) that the wing applies to its shaft, world axes [..., 3].

    Newton–Euler for a rigid body about a fixed point: F = F_fluid + m g − m a_cg and
    M = M_fluid + m r_cg × g − (I_O ω̇ + ω × I_O ω). ``fluid`` = (f_c, f_n, m_x, m_y, m_z) in
    body axes (:class:`flapinv.sim.aero.BodyLoads`); ``axes`` = (e_s, e_c, e_n) world [..., 3].
    """
    e_s, e_c, e_n = axes
    wx, wy, wz = omega
    wxd, wyd, wzd = omega_dot
    f_c, f_n, m_x, m_y, m_z = fluid
    mx, my = mass.mx, mass.my
    a, b, p = mass.j_span, mass.j_chord, mass.p_xy
    gx, gy, gz = -gravity * e_s[..., 2], -gravity * e_c[..., 2], -gravity * e_n[..., 2]
    dot = wx * mx + wy * my
    w2 = wx * wx + wy * wy + wz * wz
    acc_x = -wzd * my + wx * dot - mx * w2
    acc_y = wzd * mx + wy * dot - my * w2
    acc_z = wxd * my - wyd * mx + wz * dot
    fs = mass.mass * gx - acc_x
    fc = f_c + mass.mass * gy - acc_y
    fn = f_n + mass.mass * gz - acc_z
    lx = a * wxd - p * wyd
    ly = b * wyd - p * wxd
    lz = (a + b) * wzd
    hx, hy, hz = a * wx - p * wy, b * wy - p * wx, (a + b) * wz
    ms = m_x + my * gz - (lx + wy * hz - wz * hy)
    mc = m_y - mx * gz - (ly + wz * hx - wx * hz)
    mn = m_z + mx * gy - my * gx - (lz + wx * hy - wy * hx)
    force = e_s * fs[..., None] + e_c * fc[..., None] + e_n * fn[..., None]
    moment = e_s * ms[..., None] + e_c * mc[..., None] + e_n * mn[..., None]
    return force, moment
