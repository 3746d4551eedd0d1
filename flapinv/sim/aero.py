"""Quasi-steady blade-element aerodynamics of a rigid flat wing that rotates about a fixed pivot.

Effects modelled (docs/physics.md §1; every coefficient is a field of :class:`AeroParams`):

1. Translational (delayed-stall) lift and drag per strip, dL, dD = ½ρV²C_{L,D}(α)c dr, with the
   Dickinson, Lehmann & Sane (1999) fits C_L = 0.225 + 1.58 sin(2.13α − 7.20°),
   C_D = 1.92 − 1.55 cos(2.04α − 9.82°) (α in degrees), or the harmonic family
   C_L = C_Lmax sin 2α, C_D = (C_Dmax + C_D0)/2 − (C_Dmax − C_D0)/2 cos 2α. Chordwise centre of
   pressure d̂_cp = 0.82|α|/π + 0.05 chords from the leading edge (Dickson et al. 2006).
2. Rotational circulation (Kramer effect; Sane & Dickinson 2002): dF = C_rot ρ V α̇ c² dr
   normal to the wing, applied at ``rotational_cop`` chords from the leading edge.
3. Rotational damping (Whitney & Wood 2010): drag of the pitching plate, normal force
   −½ρC_rd ω_x|ω_x| ∫∫ y|y| dA and moment −⅛ρC_rd ω_x|ω_x| ∫(|y_TE|y_TE³ − |y_LE|y_LE³) dr.
4. Added mass (Whitney & Wood 2010 thin-plate strip form): per unit span
   Z = −πρ(c/2)²(a_n + y_h ω̇_x), M = −πρ(c/2)² y_h a_n − πρ((c/2)² y_h² + (c/2)⁴/8) ω̇_x, with
   a_n the normal acceleration of the pitch-axis point and y_h the pitch axis → mid-chord offset.
   It is linear in ω̇, so the passive-hinge solver moves it into the mass matrix.
5. Optional Wagner lag of the circulatory terms (1–2) with R. T. Jones' approximation
   Φ(s) = 1 − 0.165 e^(−0.0455 s) − 0.335 e^(−0.3 s), s = 2∫V dt / c̄ at the radius of the
   second moment; applied to circulation (force / speed), so the force still vanishes at zero speed.
6. Optional wake-capture pulse after each stroke reversal, a normal force A_wc·½ρΩ²_prev∫x²c dr
   decaying with time constant τ_wc (heuristic, docs/physics.md §1.8); its state is kept by the caller.

Frames and signs (see ``flapinv.sim.frames``): body x = span (root → tip), y = chord (leading →
trailing edge), z = normal = x × y; the pivot O lies on the stroke axis and on the pitch axis.
Since the pitch axis passes through O, the pitch-axis point at span x moves with velocity
x·(0, ω_z, −ω_y): every strip has the same angle of attack α = atan2(|ω_y|, |ω_z|) ∈ [0, π/2] and
speed x·Ω with Ω = √(ω_y² + ω_z²), so the strip sums reduce to planform integrals
(``flapinv.sim.geometry``). Drag opposes the motion; lift is perpendicular to the motion and the
span, with its normal component opposing the normal velocity (so the translational normal force
always opposes the normal motion). The rotational force acts on the same side as the translational
normal force when the pitch rotation increases α. All loads are on the wing, in body axes, with
moments about O; units N and N·m.

Not modelled: spanwise flow and tip losses, Reynolds-number effects, leading-edge suction,
wing flexibility (only via ``circulation_scale``), wing–wake interaction beyond the pulse above.
The Dickinson fit is not exactly zero at α = 0 (C_L = 0.027) and α = 90° (C_L = 0.10), so the lift
direction flips there with a jump of that size, as in every implementation using the fit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from flapinv.sim.geometry import PlanformIntegrals

Array = np.ndarray

COEFFICIENT_FAMILIES: tuple[str, ...] = ("dickinson", "harmonic")

JONES_A: tuple[float, float] = (0.165, 0.335)
"""Amplitudes of R. T. Jones' (1940) two-exponential approximation of Wagner's function."""
JONES_B: tuple[float, float] = (0.0455, 0.3)
"""Rates (per semichord travelled) of Jones' approximation."""

_DEG = np.pi / 180.0


def coefficient_constants(
    family: str = "dickinson", c_l_max: float = 1.8, c_d0: float = 0.4, c_d_max: float = 3.4
) -> tuple[float, float, float, float, float, float, float, float]:
    """(a, b, k, o, a', b', k', o') with C_L = a + b sin(kα − o), C_D = a' − b' cos(k'α − o').

    Both families share this form: Dickinson, Lehmann & Sane (1999) with α in degrees
    C_L = 0.225 + 1.58 sin(2.13α − 7.20°), C_D = 1.92 − 1.55 cos(2.04α − 9.82°); harmonic
    (Whitney & Wood 2010) C_L = C_Lmax sin 2α, C_D = (C_Dmax + C_D0)/2 − (C_Dmax − C_D0)/2 cos 2α.
    """
    if family == "dickinson":
        return 0.225, 1.58, 2.13, 7.20 * _DEG, 1.92, 1.55, 2.04, 9.82 * _DEG
    if family == "harmonic":
        return 0.0, c_l_max, 2.0, 0.0, 0.5 * (c_d_max + c_d0), 0.5 * (c_d_max - c_d0), 2.0, 0.0
    raise ValueError(f"coefficient family {family!r} unknown; choose one of {COEFFICIENT_FAMILIES}")


def force_coefficients(
    alpha: Array,
    family: str = "dickinson",
    c_l_max: float = 1.8,
    c_d0: float = 0.4,
    c_d_max: float = 3.4,
) -> tuple[Array, Array]:
    """Translational lift and drag coefficients at angle of attack ``alpha`` (rad, in [0, π/2]).

    ``family`` "dickinson" uses the robofly fits of Dickinson, Lehmann & Sane (1999); "harmonic"
    uses C_Lmax sin 2α and the cosine drag law with ``c_d0``, ``c_d_max`` (Whitney & Wood 2010).
    """
    a, b, k, o, ad, bd, kd, od = coefficient_constants(family, c_l_max, c_d0, c_d_max)
    return a + b * np.sin(k * alpha - o), ad - bd * np.cos(kd * alpha - od)


COP_SLOPE = 0.82 / np.pi
COP_OFFSET = 0.05


def center_of_pressure(alpha: Array) -> Array:
    """Chordwise centre of pressure, chords from the leading edge: 0.82|α|/π + 0.05."""
    return COP_SLOPE * np.abs(alpha) + COP_OFFSET


@dataclass(frozen=True)
class AeroParams:
    """Fluid and coefficient parameters. Scalars or arrays broadcastable against the kinematics
    (one value per event on the last axis).

    ``rho`` fluid density (kg/m³); ``c_rot`` rotational-circulation coefficient (–; theory
    π(0.75 − x̂0)); ``c_rd`` rotational-damping coefficient (–); ``circulation_scale`` factor on
    the translational and rotational circulatory forces (–; < 1 mimics camber loss of a flexible
    membrane); ``coefficients`` family of :func:`force_coefficients` with ``c_l_max``, ``c_d0``,
    ``c_d_max`` for the harmonic family; ``rotational_cop`` point of the rotational force, chords
    from the leading edge (thin-aerofoil quarter chord); ``sign_smoothing`` ε in the smoothed
    sign ω_z/(|ω_z| + εΩ) of the chordwise velocity that orients the rotational force, so that it
    fades out continuously at α → 90° (keeps the hinge ODE right-hand side continuous).
    """

    rho: Array | float
    c_rot: Array | float
    c_rd: Array | float = 3.4
    circulation_scale: Array | float = 1.0
    coefficients: str = "dickinson"
    c_l_max: float = 1.8
    c_d0: float = 0.4
    c_d_max: float = 3.4
    rotational_cop: float = 0.25
    sign_smoothing: float = 0.1

    def __post_init__(self) -> None:
        if self.coefficients not in COEFFICIENT_FAMILIES:
            raise ValueError(f"coefficient family {self.coefficients!r} unknown; choose one of {COEFFICIENT_FAMILIES}")


def theoretical_c_rot(pitch_axis: float) -> float:
    """Rotational-circulation coefficient π(0.75 − x̂0) for a pitch axis x̂0 chords from the LE."""
    return float(np.pi * (0.75 - pitch_axis))


class BodyLoads(NamedTuple):
    """Loads on the wing in body axes, moments about the pivot (N, N·m). No spanwise force."""

    f_c: Array
    f_n: Array
    m_x: Array
    m_y: Array
    m_z: Array


class QuasiSteadyModel:
    """The quasi-steady model of one planform with given :class:`AeroParams`.

    Precomputes the load arms from the planform integrals so that each evaluation costs a
    fixed, small number of array operations (it runs inside the air-rig ODE).
    """

    def __init__(self, params: AeroParams, integrals: PlanformIntegrals) -> None:
        p, g = params, integrals
        x0 = g.pitch_axis
        rho = np.asarray(p.rho, dtype=np.float64)
        k = np.asarray(p.circulation_scale, dtype=np.float64)
        self.params = params
        self.integrals = integrals
        self.half_rho_s2 = 0.5 * rho * g.int_x2c
        self.circ_half_rho_s2 = k * self.half_rho_s2
        self.arm_span = g.int_x3c / g.int_x2c
        self.arm_chord = g.int_x2c2 / g.int_x2c
        self.pitch_axis = x0
        (self.cl_a, self.cl_b, self.cl_k, self.cl_o, self.cd_a, self.cd_b, self.cd_k, self.cd_o) = (
            coefficient_constants(p.coefficients, p.c_l_max, p.c_d0, p.c_d_max)
        )
        self.cop_slope = COP_SLOPE
        self.cop_offset = COP_OFFSET - x0
        self.tiny = 1e-300
        self.rot_coef = k * np.asarray(p.c_rot) * rho * g.int_xc2
        self.arm_rot_span = g.int_x2c2 / g.int_xc2
        self.arm_rot_chord = (p.rotational_cop - x0) * g.int_xc3 / g.int_xc2
        self.sign_eps = p.sign_smoothing
        c_rd = np.asarray(p.c_rd, dtype=np.float64)
        k3 = ((1.0 - x0) ** 3 - x0**3) / 3.0
        k4 = (1.0 - x0) ** 4 + x0**4
        self.rd_force = 0.5 * rho * c_rd * k3 * g.int_c3
        self.rd_moment = 0.125 * rho * c_rd * k4 * g.int_c4
        self.rd_moment_y = 0.5 * rho * c_rd * k3 * g.int_xc3
        self.wake_arm_x = (0.5 - x0) * self.arm_chord
        qr = 0.25 * np.pi * rho
        self.am_n = qr * g.int_xc2
        self.am_nx = qr * (0.5 - x0) * g.int_c3
        self.am_yy = qr * g.int_x2c2
        self.am_xy = -qr * (0.5 - x0) * g.int_xc3
        self.am_xx = np.pi * rho * ((0.5 - x0) ** 2 / 4.0 + 1.0 / 128.0) * g.int_c4
        self.wagner_rate_per_speed = 2.0 * g.radius_2 / g.mean_chord

    def for_events(self, n: int) -> QuasiSteadyModel:
        """A copy whose constants are contiguous float arrays of shape (n,) (one per event).

        Why: inside the air-rig ODE the arrays are small and the cost is per operation; array ×
        array products are several times cheaper than products with Python scalars.
        """
        out = object.__new__(QuasiSteadyModel)
        for key, value in vars(self).items():
            if isinstance(value, (float, int, np.floating, np.ndarray)) and not isinstance(value, bool):
                value = np.ascontiguousarray(np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)))
            setattr(out, key, value)
        return out

    def circulatory(self, wx: Array, wy: Array, wz: Array) -> tuple[Array, tuple[Array, Array, Array, Array]]:
        """Speed Ω = √(ω_y² + ω_z²) (rad/s) and the quasi-steady circulatory loads per unit Ω:
        chordwise force g_c, translational normal force g_n, its pitch moment g_mx and the
        rotational normal force g_rot (N·s, N·m·s). Loads = Ω·g (see :meth:`circulatory_loads`).
        """
        speed2 = wy * wy + wz * wz
        speed = np.sqrt(speed2)
        abs_wz = np.abs(wz)
        alpha = np.arctan2(np.abs(wy), abs_wz)
        c_l = self.cl_a + self.cl_b * np.sin(self.cl_k * alpha - self.cl_o)
        c_d = self.cd_a - self.cd_b * np.cos(self.cd_k * alpha - self.cd_o)
        c_ls = c_l * np.sign(wy * wz)
        h = self.circ_half_rho_s2
        g_c = h * (c_ls * wy - c_d * wz)
        g_n = h * (c_ls * wz + c_d * wy)
        g_mx = (self.cop_slope * alpha + self.cop_offset) * self.arm_chord * g_n
        g_rot = self.rot_coef * wx * wz / (abs_wz + self.sign_eps * speed + self.tiny)
        return speed, (g_c, g_n, g_mx, g_rot)

    def circulatory_loads(self, speed: Array, g_c: Array, g_n: Array, g_mx: Array, g_rot: Array) -> BodyLoads:
        """Body loads of the circulatory terms from the speed and the per-speed loads."""
        return BodyLoads(
            f_c=speed * g_c,
            f_n=speed * (g_n + g_rot),
            m_x=speed * (g_mx + self.arm_rot_chord * g_rot),
            m_y=-speed * (self.arm_span * g_n + self.arm_rot_span * g_rot),
            m_z=speed * self.arm_span * g_c,
        )

    def damping_loads(self, wx: Array) -> tuple[Array, Array, Array]:
        """Rotational damping: normal force, pitch moment m_x and moment m_y (N, N·m)."""
        q = wx * np.abs(wx)
        return -self.rd_force * q, -self.rd_moment * q, self.rd_moment_y * q

    def wake_loads(self, wake: Array) -> tuple[Array, Array, Array]:
        """Wake-capture normal force ``wake`` (N, signed) with its moments m_x, m_y (N·m)."""
        return wake, self.wake_arm_x * wake, -self.arm_span * wake

    def wake_force_scale(self) -> Array:
        """½ρ∫x²c dr (kg): wake force per unit amplitude and per (rad/s)² of the previous speed."""
        return self.half_rho_s2

    def added_mass_loads(self, wx: Array, wz: Array, wxd: Array, wyd: Array) -> tuple[Array, Array, Array]:
        """Added-mass normal force and moments m_x, m_y (N, N·m) from ω and ω̇ (body)."""
        e = wyd - wx * wz
        f_n = self.am_n * e - self.am_nx * wxd
        m_x = -self.am_xx * wxd - self.am_xy * e
        m_y = -self.am_yy * e - self.am_xy * wxd
        return f_n, m_x, m_y

    def loads(
        self,
        omega: tuple[Array, Array, Array],
        omega_dot: tuple[Array, Array, Array],
        wake: Array | float = 0.0,
        circulation: tuple[Array, Array, Array, Array] | None = None,
    ) -> BodyLoads:
        """Total fluid loads on the wing (body axes, about the pivot).

        ``circulation`` replaces the quasi-steady per-speed circulatory loads by lagged ones
        (Wagner states); ``wake`` is the signed wake-capture normal force (N).
        """
        wx, wy, wz = omega
        wxd, wyd, _ = omega_dot
        speed, g = self.circulatory(wx, wy, wz)
        circ = self.circulatory_loads(speed, *(g if circulation is None else circulation))
        rd_n, rd_x, rd_y = self.damping_loads(wx)
        wk_n, wk_x, wk_y = self.wake_loads(np.asarray(wake, dtype=np.float64))
        am_n, am_x, am_y = self.added_mass_loads(wx, wz, wxd, wyd)
        return BodyLoads(
            f_c=circ.f_c,
            f_n=circ.f_n + rd_n + wk_n + am_n,
            m_x=circ.m_x + rd_x + wk_x + am_x,
            m_y=circ.m_y + rd_y + wk_y + am_y,
            m_z=circ.m_z,
        )


def wagner_effective(g: Array, z: Array) -> Array:
    """Lagged per-speed circulatory loads from their quasi-steady values ``g`` [4, ...] and the
    Jones filter states ``z`` [2, 4, ...]: Φ(0)·g + Σ a_i z_i, with Φ(0) = 1 − Σ a_i = 0.5."""
    a0, a1 = JONES_A
    return (1.0 - a0 - a1) * g + a0 * z[0] + a1 * z[1]


def wagner_state_derivative(g: Array, z: Array, speed: Array, rate_per_speed: float) -> Array:
    """dz/dt of the Jones filter states: z_i' = b_i·ṡ·(g − z_i), ṡ = rate_per_speed·Ω."""
    sdot = rate_per_speed * speed
    b = np.asarray(JONES_B).reshape((2,) + (1,) * g.ndim)
    return b * sdot * (g - z)
