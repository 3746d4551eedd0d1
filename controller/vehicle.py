"""The simulated FW-MAV: N bench-air wing units rigidly mounted on one rigid body.

Each wing unit is the air rig's wing on its own stroke motor (``flapinv.sim.bench_air``): stroke
φ driven through the servo, elevation θ and pitch ψ passive. The unit frame is the rig's world
frame: z = stroke axis (up), x = span direction at φ = 0; its four virtual load cells sit on a
square ``cell_half_side`` around the stroke axis, ``hinge_height`` below the hinge, exactly as in
the rig, so the per-wing force targets live in the inverse model's own channels (F1–F4).

Body frame (FLU): x forward, y left, z up; torques about the centre of mass (CG): roll about x,
pitch about y, yaw about z. A :class:`Mount` places a unit by its hinge position in the body and
the matrix ``axes`` whose columns are the unit's x, y, z axes in body components. ``axes`` may be
improper (det −1): a mirrored unit is the mirror image of a left-handed one, so forces map as
``axes @ F`` and moments (pseudo-vectors) as ``det(axes) · axes @ M``.

Presets (all dimensions documented in :func:`pair_vehicle` and :func:`quad_vehicle`):

- ``pair`` (default): two mirrored units left and right of the CG, stroke planes horizontal.
  Symmetric zero-offset strokes — the only kind in the bench-air training data — give each wing
  one effective control, its mean lift: thrust and roll. A stroke offset (a rotation of the whole
  stroke about its axis, exact for the axisymmetric unit) moves both lift centroids fore/aft:
  pitch. Yaw is left with ~2 % of a useful authority and counts as unactuated (damped only).
- ``quad``: four units in an X with the stroke axes tilted about the span so that lift has a
  tangential part (diagonal pairs turn opposite ways): thrust, roll, pitch and yaw from lift.

The vehicle mass is notional: sized so that hover needs about 40 % of the wings' lift envelope
at the default flapping frequency (≈ 1.5 mN per wing, stroke ≈ 39°). The inertia corresponds to a
radius of gyration of ≈ 3 cm (motors at the wing roots dominate). The body-rate damping stands in
for the flapping counter-torque (:func:`flapping_counter_torque`), which the plant does not
produce itself because body motion is not fed back into the wing aerodynamics.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from flapinv.errors import FlapinvError
from flapinv.sim import bench_air
from flapinv.sim.aero import AeroParams, QuasiSteadyModel, force_coefficients, theoretical_c_rot
from flapinv.sim.geometry import MassProperties, Planform, wing_mass
from flapinv.sim.hinge import GRAVITY, HingeParams, PassiveWing
from flapinv.sim.loadcell import CellLayout

Array = np.ndarray

WRENCH_AXES: tuple[str, str, str, str] = ("thrust", "roll", "pitch", "yaw")
"""Body wrench command components: thrust along body z (N), torques about x, y, z (N·m)."""
WRENCH_UNITS: tuple[str, str, str, str] = ("N", "N·m", "N·m", "N·m")
FORCE_CHANNELS: tuple[str, ...] = bench_air.FORCE_CHANNELS
FORCE_UNITS: tuple[str, ...] = ("N",) * len(FORCE_CHANNELS)
FORCE_FS: float = bench_air.BenchAirConfig().fs


def _mid(r: tuple[float, float]) -> float:
    return 0.5 * (r[0] + r[1])


def _geo_mid(r: tuple[float, float]) -> float:
    return math.sqrt(r[0] * r[1])


@dataclass(frozen=True)
class WingUnitParams:
    """Physical parameters of one wing unit (SI units; names and meaning as in
    :class:`flapinv.sim.bench_air.BenchAirConfig`). Defaults: the middle of the bench-air training
    ranges (geometric middle for the log-uniform hinge stiffnesses), so the nominal wing is a
    typical training wing.

    ``rod_mass`` leading-edge rod (kg); ``c_rot_scale`` factor on π(0.75 − x̂0) (–); ``c_rd``
    rotational damping (–); ``circulation_scale`` (–); ``wake_amplitude`` A_wc (–) and
    ``wake_tau_cycles`` its decay (wingbeats); ``k_psi``/``k_theta`` hinge stiffness (N·m/rad),
    ``zeta_psi``/``zeta_theta`` damping ratios, ``psi0``/``theta0`` rest angles (rad);
    ``servo_hz`` (Hz), ``servo_zeta`` (–), ``servo_max_accel`` (rad/s²) the stroke servo.
    """

    rod_mass: float = _mid(bench_air.BenchAirConfig.rod_mass)
    c_rot_scale: float = 1.0
    c_rd: float = _mid(bench_air.BenchAirConfig.c_rd)
    circulation_scale: float = _mid(bench_air.BenchAirConfig.circulation_scale)
    wake_amplitude: float = _mid(bench_air.BenchAirConfig.wake_amplitude)
    wake_tau_cycles: float = _mid(bench_air.BenchAirConfig.wake_tau_cycles)
    k_psi: float = _geo_mid(bench_air.BenchAirConfig.k_psi)
    zeta_psi: float = _mid(bench_air.BenchAirConfig.zeta_psi)
    psi0: float = 0.0
    k_theta: float = _geo_mid(bench_air.BenchAirConfig.k_theta)
    zeta_theta: float = _mid(bench_air.BenchAirConfig.zeta_theta)
    theta0: float = 0.0
    servo_hz: float = _mid(bench_air.BenchAirConfig.servo_hz)
    servo_zeta: float = _mid(bench_air.BenchAirConfig.servo_zeta)
    servo_max_accel: float = bench_air.BenchAirConfig.servo_max_accel

    def perturbed(self, rng: np.random.Generator, spread: float) -> WingUnitParams:
        """A manufacturing-spread copy: every physical parameter scaled by 1 + U(−spread, spread)
        (rest angles shifted by U(−spread, spread)·5°). Why: the plant's wings should not be
        exactly the nominal wing the templates and baselines were built for."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            u = rng.uniform(-spread, spread)
            out[f.name] = v + u * math.radians(5.0) if f.name in ("psi0", "theta0") else v * (1.0 + u)
        return WingUnitParams(**out)


@dataclass(frozen=True)
class WingModel:
    """The ``flapinv.sim`` objects of one unit: planform, mass, quasi-steady model, hinges
    (with damping from the ratios), the passive-wing dynamics and the servo constants."""

    params: WingUnitParams
    planform: Planform
    mass: MassProperties
    aero: QuasiSteadyModel
    hinge: HingeParams
    wing: PassiveWing
    servo_omega: float
    servo_zeta: float
    servo_max_accel: float
    wake_scale: float


def build_wing_model(p: WingUnitParams, rig: bench_air.BenchAirConfig | None = None) -> WingModel:
    """Assemble one unit exactly as the bench-air builder does for one event (same formulas
    for the hinge damping c = 2ζ√(k·J), with the added pitch inertia in J_ψ)."""
    rig = rig or bench_air.BenchAirConfig()
    planform = Planform(rig.planform, rig.span, rig.chord_max, rig.root_offset, rig.pitch_axis)
    mass = wing_mass(planform, rig.membrane_areal_density, p.rod_mass)
    aero_params = AeroParams(
        rho=rig.rho,
        c_rot=theoretical_c_rot(rig.pitch_axis) * p.c_rot_scale,
        c_rd=p.c_rd,
        circulation_scale=p.circulation_scale,
        coefficients=rig.coefficients,
    )
    model = QuasiSteadyModel(aero_params, planform.integrals())
    j_psi = float(mass.j_span) + float(model.am_xx)
    j_theta = float(mass.j_span) + float(mass.j_chord)
    hinge = HingeParams(
        k_theta=p.k_theta,
        c_theta=2.0 * p.zeta_theta * math.sqrt(p.k_theta * j_theta),
        k_psi=p.k_psi,
        c_psi=2.0 * p.zeta_psi * math.sqrt(p.k_psi * j_psi),
        theta0=p.theta0,
        psi0=p.psi0,
    )
    wing = PassiveWing(mass, model, hinge, GRAVITY, wagner=False)
    return WingModel(
        params=p,
        planform=planform,
        mass=mass,
        aero=model,
        hinge=hinge,
        wing=wing,
        servo_omega=2.0 * math.pi * p.servo_hz,
        servo_zeta=p.servo_zeta,
        servo_max_accel=p.servo_max_accel,
        wake_scale=float(p.wake_amplitude * np.asarray(model.wake_force_scale())),
    )


@dataclass(frozen=True)
class Mount:
    """Where a wing unit sits: ``hinge`` position of its pivot in the body frame relative to the
    CG (m) and ``axes`` [3, 3] whose columns are the unit's x, y, z axes in the body frame
    (orthogonal, det ±1; det −1 = mirrored unit). ``label`` names it in logs."""

    label: str
    hinge: tuple[float, float, float]
    axes: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        a = self.matrix
        if a.shape != (3, 3) or not np.allclose(a.T @ a, np.eye(3), atol=1e-9):
            raise FlapinvError(f"mount {self.label!r}: axes must be an orthogonal 3×3 matrix")

    @property
    def matrix(self) -> Array:
        return np.asarray(self.axes, dtype=np.float64)

    @property
    def handedness(self) -> float:
        """+1 for a proper unit, −1 for a mirrored one (moments flip with the mirror)."""
        return float(np.sign(np.linalg.det(self.matrix)))

    def mirrored(self, label: str, normal: int) -> Mount:
        """The mirror image of this unit across the body plane whose normal is axis ``normal``
        (1 = y: left ↔ right; 0 = x: front ↔ rear)."""
        s = np.ones(3)
        s[normal] = -1.0
        m = np.diag(s)
        return Mount(label, tuple(m @ np.asarray(self.hinge)), tuple(map(tuple, m @ self.matrix)))


def unit_axes(span_heading: float, tilt: float = 0.0) -> tuple[tuple[float, float, float], ...]:
    """Unit axes for a unit whose span (at φ = 0) points along body heading ``span_heading``
    (rad from +x toward +y) in the horizontal plane, with the stroke axis tilted by ``tilt`` (rad)
    about the span axis (positive tilts the lift toward the stroke direction φ > 0)."""
    c, s = math.cos(span_heading), math.sin(span_heading)
    x = np.array([c, s, 0.0])
    y0 = np.array([-s, c, 0.0])
    z0 = np.array([0.0, 0.0, 1.0])
    ct, st = math.cos(tilt), math.sin(tilt)
    y = ct * y0 - st * z0
    z = st * y0 + ct * z0
    return tuple(map(tuple, np.stack([x, y, z], axis=1)))


@dataclass(frozen=True)
class VehicleParams:
    """Everything the closed-loop simulation needs to know about the vehicle (SI units).

    ``mass`` total mass including the wings (kg); ``inertia`` principal moments about the CG in
    body axes (kg·m²); ``rate_damping`` linear body-rate damping about x, y, z (N·m·s/rad), the
    flapping counter-torque; ``flap_hz`` common flapping frequency (Hz) and ``bw_k``
    Berman–Wang shape of every stroke command; ``wings`` and ``mounts`` one entry per unit.
    """

    name: str
    mass: float
    inertia: tuple[float, float, float]
    rate_damping: tuple[float, float, float]
    flap_hz: float
    bw_k: float
    wings: tuple[WingUnitParams, ...]
    mounts: tuple[Mount, ...]
    rig: bench_air.BenchAirConfig = field(default_factory=bench_air.BenchAirConfig)

    def __post_init__(self) -> None:
        if len(self.wings) != len(self.mounts) or not self.wings:
            raise FlapinvError(f"vehicle {self.name!r}: need one mount per wing and at least one wing")
        if not (self.mass > 0 and all(i > 0 for i in self.inertia) and self.flap_hz > 0):
            raise FlapinvError(f"vehicle {self.name!r}: mass, inertia and flap_hz must be positive")
        if not 0.0 < self.bw_k <= 1.0:
            raise FlapinvError(f"vehicle {self.name!r}: bw_k={self.bw_k} must lie in (0, 1]")

    @property
    def n_wings(self) -> int:
        return len(self.wings)

    @property
    def weight(self) -> float:
        return self.mass * GRAVITY

    @property
    def cell_layout(self) -> CellLayout:
        return CellLayout.square(self.rig.cell_half_side)

    def with_wing_spread(self, seed: int, spread: float) -> VehicleParams:
        """The same vehicle with each wing perturbed by :meth:`WingUnitParams.perturbed`
        (independent stream per wing from ``seed``)."""
        rngs = np.random.default_rng(seed).spawn(self.n_wings)
        wings = tuple(w.perturbed(r, spread) for w, r in zip(self.wings, rngs))
        return dataclasses.replace(self, wings=wings)


def flapping_counter_torque(
    flap_hz: float, amplitude: float, wing: WingUnitParams | None = None, rig: bench_air.BenchAirConfig | None = None
) -> float:
    """Quasi-steady flapping counter-torque of one wing about its stroke axis (N·m·s/rad).

    A body rate Ω about the stroke axis adds to φ̇, so the drag torque ½ρC_D∫x³c dx·φ̇|φ̇| changes
    by ρC_D∫x³c dx·|φ̇|·Ω; averaged over a wingbeat ⟨|φ̇|⟩ = 2Φf (Cheng & Deng 2011, IEEE T-RO
    27(5)), with C_D at the 45° mid-stroke angle of attack and the wing's circulation scale.
    """
    rig = rig or bench_air.BenchAirConfig()
    w = wing or WingUnitParams()
    model = build_wing_model(w, rig)
    _, c_d = force_coefficients(np.asarray(math.radians(45.0)), rig.coefficients)
    return float(rig.rho * c_d * model.planform.integrals().int_x3c * 2.0 * amplitude * flap_hz * w.circulation_scale)


def _damping(n_wings: int, flap_hz: float, tilt_share: float = 0.5) -> tuple[float, float, float]:
    """Body-rate damping: N wings' counter-torque about yaw, ``tilt_share`` of it about roll and
    pitch (an approximation; the same order in Cheng & Deng 2011). Hover amplitude ≈ 45°."""
    c = n_wings * flapping_counter_torque(flap_hz, math.radians(45.0))
    return (tilt_share * c, tilt_share * c, c)


def pair_vehicle(flap_hz: float = 12.0, bw_k: float = 0.5) -> VehicleParams:
    """Two mirrored units: left hinge at (0, +12 mm, +10 mm) from the CG with the span pointing
    left (+y), right unit its mirror image. Both wings sweep backward together as φ grows.
    Mass 0.31 g (hover ≈ 1.52 mN per wing, Φ ≈ 39°: the quick bench-air models cannot command
    strokes much above 44°, see the README of the results), inertia diag(3.0, 3.0, 4.0)×10⁻⁷
    kg·m², rate damping from :func:`_damping` (≈ 5.8, 5.8, 11.5 ×10⁻⁶ N·m·s/rad at 12 Hz)."""
    left = Mount("left", (0.0, 0.012, 0.010), unit_axes(math.pi / 2.0))
    right = left.mirrored("right", normal=1)
    return VehicleParams(
        name="pair",
        mass=0.31e-3,
        inertia=(3.0e-7, 3.0e-7, 4.0e-7),
        rate_damping=_damping(2, flap_hz),
        flap_hz=flap_hz,
        bw_k=bw_k,
        wings=(WingUnitParams(), WingUnitParams()),
        mounts=(left, right),
    )


def quad_vehicle(flap_hz: float = 12.0, bw_k: float = 0.5, tilt_deg: float = 15.0) -> VehicleParams:
    """Four units in an X: front-left hinge at (+15 mm, +15 mm, +10 mm), span pointing out along
    the diagonal (45°), stroke axis tilted ``tilt_deg`` about the span; front-right, rear-left and
    rear-right are its mirror images, so diagonal pairs tilt their lift in opposite yaw senses.
    Mass 0.62 g (hover ≈ 1.57 mN per wing), inertia diag(6.0, 6.0, 9.0)×10⁻⁷ kg·m², rate
    damping from :func:`_damping`."""
    fl = Mount("front-left", (0.015, 0.015, 0.010), unit_axes(math.pi / 4.0, math.radians(tilt_deg)))
    fr = fl.mirrored("front-right", normal=1)
    rl = fl.mirrored("rear-left", normal=0)
    rr = fr.mirrored("rear-right", normal=0)
    return VehicleParams(
        name="quad",
        mass=0.62e-3,
        inertia=(6.0e-7, 6.0e-7, 9.0e-7),
        rate_damping=_damping(4, flap_hz),
        flap_hz=flap_hz,
        bw_k=bw_k,
        wings=tuple(WingUnitParams() for _ in range(4)),
        mounts=(fl, fr, rl, rr),
    )


VEHICLES = {"pair": pair_vehicle, "quad": quad_vehicle}


def vehicle_by_name(name: str) -> VehicleParams:
    """A preset by name (``pair`` or ``quad``)."""
    if name not in VEHICLES:
        raise FlapinvError(f"unknown vehicle {name!r}; choose one of {', '.join(VEHICLES)}")
    return VEHICLES[name]()


def unit_wrench_to_body(mount: Mount, force: Array, moment_about_hinge: Array) -> tuple[Array, Array]:
    """Body force and moment about the CG [..., 3] from a unit's force and moment about its
    hinge in unit axes [..., 3]."""
    a = mount.matrix
    f_b = force @ a.T
    m_b = mount.handedness * (moment_about_hinge @ a.T) + np.cross(np.asarray(mount.hinge), f_b)
    return f_b, m_b


def body_wrench_command_axes(force: Array, moment: Array) -> Array:
    """(thrust, roll, pitch, yaw) [..., 4] from body force and moment [..., 3]."""
    return np.concatenate([force[..., 2:3], moment], axis=-1)
