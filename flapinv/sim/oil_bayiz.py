"""The "oil-bayiz" dataset: Bayiz & Cheng's 548 measured wing trajectories with simulated loads.

All three angles are prescribed by the real kinematics (``flapinv.sim.bayiz_kinematics``). They
are interpolated by a cubic spline from 25 Hz to ``upsample``×25 Hz, which also gives the rates
and accelerations analytically; the quasi-steady model (``flapinv.sim.aero``) at the dynamically
scaled rig's size (mineral oil, 0.18 m × 0.06 m rectangular wing 0.055 m from the stroke axis,
pitch axis at 15 % chord) gives the fluid loads, with added mass, Wagner lag and wake capture
stepped on the fine grid. Outputs, as in their ``ds_y_raw``: normal force, chordwise force and
three moments in the wing frame about the wing root on the pitch axis, sampled back at 25 Hz,
plus sensor noise. Gravity and buoyancy are left out (the authors calibrated them out), and so is
the wing's own inertia.

Wing output frame (right-handed): x = wing normal e_n = e_s × e_c, y = chord toward the leading
edge (−e_c), z = span root → tip (e_s); see ``flapinv.sim.frames`` for e_s, e_c.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline
from tqdm import tqdm

from flapinv.data.dataset import Dataset, Event
from flapinv.digest import sha256_file
from flapinv.errors import FlapinvError
from flapinv.sim import SIM_VERSION
from flapinv.sim import bayiz_kinematics as bk
from flapinv.sim.aero import JONES_A, JONES_B, AeroParams, BodyLoads, QuasiSteadyModel
from flapinv.sim.frames import body_accelerations, body_rates
from flapinv.sim.geometry import Planform
from flapinv.sim.sampling import draw_uniform

Array = np.ndarray
Range = tuple[float, float]

NAME = "oil-bayiz"
FORCE_CHANNELS = ("F_normal", "F_chord", "M_x", "M_y", "M_z")
FORCE_UNITS = ("N", "N", "N·mm", "N·mm", "N·mm")


@dataclass(frozen=True)
class OilBayizConfig:
    """Everything that determines the oil-bayiz dataset (SI units unless stated).

    ``n_trajectories`` use the first n of the 548 (None = all); ``kinematics_path`` alternative
    kinematics file (None = the bundled asset, sha256-checked); ``upsample`` internal steps per
    25 Hz sample. Wing: ``span`` (m), ``chord`` (m), ``root_offset`` stroke axis → wing root (m),
    ``pitch_axis`` (chords from the LE), rectangular planform. Fluid: ``rho`` (kg/m³, mineral
    oil); ``c_rot`` rotational-circulation coefficient (π(0.75 − 0.15) = 1.88); ``coefficients``
    family; ``c_rd`` rotational damping coefficient, ``circulation_scale``, ``wake_amplitude``
    A_wc and ``wake_tau_cycles`` (decay time in wingbeats of each trajectory) are unknown
    properties of the one physical rig, so they are drawn once per dataset from these ranges and
    shared by all trajectories; ``wagner`` Wagner lag on/off. Sensor: ``moment_ref`` span
    position of the moment reference point from the stroke axis (m; the wing root);
    ``noise_force`` (N) and ``noise_moment`` (N·mm) white-noise σ per 25 Hz sample;
    ``bias_force`` (N) and ``bias_moment`` (N·mm) σ of a constant per-trajectory offset
    (calibration residual).
    """

    n_trajectories: int | None = None
    kinematics_path: str | None = None
    upsample: int = 4
    span: float = 0.18
    chord: float = 0.06
    root_offset: float = 0.055
    pitch_axis: float = 0.15
    rho: float = 800.0
    c_rot: float = 1.88
    coefficients: str = "dickinson"
    c_rd: Range = (2.0, 5.0)
    circulation_scale: Range = (1.0, 1.0)
    wake_amplitude: Range = (0.0, 0.5)
    wake_tau_cycles: Range = (0.05, 0.10)
    wagner: bool = True
    moment_ref: float = 0.055
    noise_force: float = 0.004
    noise_moment: float = 0.4
    bias_force: float = 0.002
    bias_moment: float = 0.2

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple) and not (len(v) == 2 and v[0] <= v[1]):
                raise FlapinvError(f"oil-bayiz config: {f.name}={v!r} must be a range (lo, hi) with lo <= hi")
        if self.n_trajectories is not None and self.n_trajectories < 1:
            raise FlapinvError("oil-bayiz config: n_trajectories must be at least 1 (or None for all)")
        if self.upsample < 1:
            raise FlapinvError("oil-bayiz config: upsample must be at least 1")

    def planform(self) -> Planform:
        """The rectangular wing."""
        return Planform("rectangle", self.span, self.chord, self.root_offset, self.pitch_axis)

    def without_noise(self) -> OilBayizConfig:
        """The same rig with a noiseless sensor."""
        return dataclasses.replace(self, noise_force=0.0, noise_moment=0.0, bias_force=0.0, bias_moment=0.0)


def draw_rig_parameters(cfg: OilBayizConfig, seed: int) -> dict[str, float]:
    """The rig's unknown coefficients, drawn once per dataset from ``seed``."""
    rng = np.random.default_rng(seed).spawn(2)[0]
    return {
        "c_rd": float(draw_uniform(rng, cfg.c_rd, 1)[0]),
        "circulation_scale": float(draw_uniform(rng, cfg.circulation_scale, 1)[0]),
        "wake_amplitude": float(draw_uniform(rng, cfg.wake_amplitude, 1)[0]),
        "wake_tau_cycles": float(draw_uniform(rng, cfg.wake_tau_cycles, 1)[0]),
    }


def _model(cfg: OilBayizConfig, rig: dict[str, float]) -> QuasiSteadyModel:
    params = AeroParams(
        rho=cfg.rho,
        c_rot=cfg.c_rot,
        c_rd=rig["c_rd"],
        circulation_scale=rig["circulation_scale"],
        coefficients=cfg.coefficients,
    )
    return QuasiSteadyModel(params, cfg.planform().integrals())


def wing_frame_loads(loads: BodyLoads, moment_ref: float) -> Array:
    """[..., 5] = (F_normal, F_chord, M_x, M_y, M_z) in N, N, N·mm, N·mm, N·mm in the wing output
    frame, moments about the point on the pitch axis ``moment_ref`` m from the stroke axis."""
    f_c, f_n, m_x, m_y, m_z = loads
    return np.stack(
        [
            f_n,
            -f_c,
            1e3 * (m_z - moment_ref * f_c),
            -1e3 * (m_y + moment_ref * f_n),
            1e3 * m_x,
        ],
        axis=-1,
    )


def simulate_loads(
    kinematics: Array,
    fs: float,
    cfg: OilBayizConfig,
    rig: dict[str, float],
    progress: bool = False,
) -> Array:
    """Noise-free wing-frame loads [n, T, 5] for prescribed angles ``kinematics`` [n, T, 3]
    (φ, θ, ψ in rad, sampled at ``fs`` Hz), on the same time base.

    The history states (Wagner lag, wake capture) are stepped on a grid ``upsample`` times finer;
    the loads themselves are instantaneous, so they are evaluated at the output samples only.
    """
    kin = np.asarray(kinematics, dtype=np.float64)
    n, t_len, _ = kin.shape
    up = cfg.upsample
    t = np.arange(t_len) / fs
    t_fine = np.arange((t_len - 1) * up + 1) / (fs * up)
    dt = 1.0 / (fs * up)
    spline = CubicSpline(t, kin, axis=1)
    model = _model(cfg, rig)
    ang_f = spline(t_fine)
    rate_f = spline(t_fine, 1)
    th_f, ps_f = ang_f[..., 1], ang_f[..., 2]
    omega_f = body_rates(rate_f[..., 0], th_f, rate_f[..., 1], ps_f, rate_f[..., 2])
    speed_f, g_f = model.circulatory(*omega_f)
    circulation = None
    if cfg.wagner:
        lagged = _wagner_filter(np.stack(g_f), speed_f, model.wagner_rate_per_speed, dt, progress)
        circulation = tuple(lagged[..., ::up])
    wake = _wake_capture(rate_f[..., 0], th_f, ps_f, speed_f * speed_f, t_fine, dt, model, rig)[:, ::up]
    rate, acc = rate_f[:, ::up], spline(t, 2)
    th, ps = kin[..., 1], kin[..., 2]
    omega = body_rates(rate[..., 0], th, rate[..., 1], ps, rate[..., 2])
    omega_dot = body_accelerations(
        rate[..., 0], acc[..., 0], th, rate[..., 1], acc[..., 1], ps, rate[..., 2], acc[..., 2]
    )
    loads = model.loads(omega, omega_dot, wake, circulation)
    return wing_frame_loads(loads, cfg.moment_ref)


def _wagner_filter(g: Array, speed: Array, rate_per_speed: float, dt: float, progress: bool) -> Array:
    """Lagged per-speed circulatory loads [4, n, T]: Jones states stepped exactly for a
    zero-order-hold input, started at the quasi-steady value (the window starts mid-motion)."""
    a0, a1 = JONES_A
    b = np.asarray(JONES_B)
    decay = np.exp(-b[:, None, None] * rate_per_speed * speed[None] * dt)
    z = np.repeat(g[None, :, :, 0], 2, axis=0)
    out = np.empty_like(g)
    out[..., 0] = g[..., 0]
    steps = range(1, g.shape[-1])
    bar = tqdm(steps, desc=f"{NAME}: Wagner lag", unit="step", disable=not progress, leave=False)
    for j in bar:
        d = decay[:, None, :, j]
        z = d * z + (1.0 - d) * g[None, ..., j]
        out[..., j] = (1.0 - a0 - a1) * g[..., j] + a0 * z[0] + a1 * z[1]
    return out


def _wake_capture(
    phi_d: Array,
    th: Array,
    ps: Array,
    speed2: Array,
    t: Array,
    dt: float,
    model: QuasiSteadyModel,
    rig: dict[str, float],
) -> Array:
    """Signed wake-capture normal force [n, T] (N): after each stroke reversal a pulse
    A_wc·½ρ∫x²c·Ω²_max(previous half-stroke), opposing the new motion, decaying with
    τ = wake_tau_cycles × the trajectory's mean wingbeat period."""
    n, t_len = phi_d.shape
    rev = np.zeros((n, t_len), dtype=bool)
    rev[:, 1:] = phi_d[:, 1:] * phi_d[:, :-1] < 0.0
    counts = rev.sum(axis=1)
    period = np.full(n, t[-1] - t[0])
    for i in range(n):
        times = t[rev[i]]
        if len(times) >= 2:
            period[i] = 2.0 * float(np.mean(np.diff(times)))
    decay = np.exp(-dt / (rig["wake_tau_cycles"] * period))
    scale = rig["wake_amplitude"] * model.wake_force_scale()
    sign = -np.sign(phi_d * np.cos(th) * np.cos(ps))
    wake = np.zeros((n, t_len))
    w = np.zeros(n)
    peak = np.zeros(n)
    if scale == 0.0 or not counts.any():
        return wake
    for j in range(t_len):
        r = rev[:, j]
        w = np.where(r, sign[:, j] * scale * peak, w * decay)
        peak = np.where(r, speed2[:, j], np.maximum(peak, speed2[:, j]))
        wake[:, j] = w
    return wake


def config_dict(cfg: OilBayizConfig) -> dict[str, Any]:
    """JSON-able dict of the config (tuples as lists)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()}


def build(cfg: OilBayizConfig | None = None, seed: int = 3407, progress: bool = False) -> Dataset:
    """Build the oil-bayiz :class:`Dataset` (5 load channels, 25 Hz, 470 samples per trajectory)."""
    cfg = cfg or OilBayizConfig()
    if cfg.kinematics_path is None:
        kin = bk.load_bayiz_kinematics()
        sha = bk.SHA256
    else:
        kin = bk.load_bayiz_kinematics(cfg.kinematics_path, expected_sha256=None)
        sha = sha256_file(cfg.kinematics_path)
    if cfg.n_trajectories is not None:
        kin = kin[: cfg.n_trajectories]
    n = kin.shape[0]
    rig = draw_rig_parameters(cfg, seed)
    clean = simulate_loads(kin, bk.FS_HZ, cfg, rig, progress)
    noise_rng = np.random.default_rng(seed).spawn(2)[1]
    sigma = np.array([cfg.noise_force] * 2 + [cfg.noise_moment] * 3)
    bias_sigma = np.array([cfg.bias_force] * 2 + [cfg.bias_moment] * 3)
    bias = noise_rng.standard_normal((n, 1, 5)) * bias_sigma
    measured = clean + bias + noise_rng.standard_normal(clean.shape) * sigma
    events = [
        Event(
            forces=measured[i],
            kinematics=kin[i],
            params={"trajectory": i, **rig, "bias": bias[i, 0].tolist()},
        )
        for i in range(n)
    ]
    provenance = {
        "source": f"{bk.CITATION}; kinematics measured, loads simulated",
        "kinematics_source": "Bayiz & Cheng 2021 ds_pos (flapping_wing_aerodynamics.mat)",
        "doi": bk.DOI,
        "data_doi": bk.DATA_DOI,
        "data_doi_alt": bk.DATA_DOI_ALT,
        "kinematics_sha256": sha,
        "forces": (
            "simulated by flapinv.sim.oil_bayiz (quasi-steady blade element with added mass, "
            "Wagner lag and wake capture, plus sensor noise); the measured ds_y_raw are not used"
        ),
        "kinematic_mapping": "stroke -> phi, deviation -> theta, rotation -> psi (same order and signs)",
        "force_frame": (
            "x = wing normal, y = chord toward the leading edge, z = span; "
            "moments about the wing root on the pitch axis"
        ),
        "published_split": {
            "train": list(range(min(bk.N_TRAIN, n))),
            "test": list(range(bk.N_TRAIN, n)),
        },
        "simulator": "flapinv.sim.oil_bayiz",
        "simulator_version": SIM_VERSION,
        "seed": int(seed),
        "rig_parameters": rig,
        "config": config_dict(cfg),
    }
    return Dataset(
        name=NAME,
        fs=bk.FS_HZ,
        force_channels=list(FORCE_CHANNELS),
        force_units=list(FORCE_UNITS),
        events=events,
        provenance=provenance,
    )
