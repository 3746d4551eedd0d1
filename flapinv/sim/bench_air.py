"""The "bench-air" dataset: the air rig with four vertical load cells, simulated.

Pipeline per event (docs/physics.md §6): Berman–Wang stroke command faded in from rest → servo
(2nd order, acceleration limit) → passive elevation θ and pitch ψ (``flapinv.sim.hinge``) driven
by quasi-steady aerodynamics (``flapinv.sim.aero``), integrated with RK4 at dt = 1/(fs·substeps)
(2×10⁻⁵ s by default) for all events at once → wing Newton–Euler reaction on the shaft → plate
wrench at the cell plane → tare → plate modes → load-cell statics → lateral cross-talk →
anti-alias low-pass → decimation to ``fs`` → gain, tare residual, drift, mains hum, white noise.
The measured angles are the true ones at the output instants plus white camera noise, and the
force stream may lead the camera by 0–``max_lag`` samples.

Parameters are drawn per event: (f, K, Φ, event length) on a Latin hypercube, the rest
independently; everything follows from ``seed`` through separate random streams.

A config may also give each event a manoeuvre schedule (``segments`` > 1 or a ``stroke_offset``
range): after the fade-in the event holds a sequence of constant (Φ, φ0) segments, at least
``min_segment_cycles`` wingbeats each, blended into one another by raised-cosine transitions of
``transition_cycles`` wingbeats. :func:`control_config` is such a config: ``bench-air-control``,
the training data of the controller (long steady segments around the vehicle's 12 Hz and K 0.5,
stroke offsets, elevation bias, manoeuvres), while ``bench-air`` stays the paper-like dataset.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from flapinv.data.dataset import Dataset, Event
from flapinv.errors import FlapinvError
from flapinv.sim import SIM_VERSION
from flapinv.sim.aero import AeroParams, QuasiSteadyModel, theoretical_c_rot, wagner_effective
from flapinv.sim.frames import body_accelerations, body_rates, wing_axes
from flapinv.sim.geometry import MassProperties, Planform, wing_mass
from flapinv.sim.hinge import GRAVITY, HingeParams, PassiveWing, wing_reaction
from flapinv.sim.kinematics import ServoParams, berman_wang_angle, split_cycle_phase, start_ramp, stroke_command
from flapinv.sim.loadcell import (
    AntiAlias,
    CellLayout,
    PlateDynamics,
    PlateParams,
    SensorErrors,
    apply_sensor_errors,
    plate_load,
)
from flapinv.sim.sampling import draw_log_uniform, draw_uniform, latin_hypercube, scale_uniform

Array = np.ndarray
Range = tuple[float, float]

NAME = "bench-air"
CONTROL_NAME = "bench-air-control"
SPLIT_NAME = "bench-air-split"
FORCE_CHANNELS = ("F1", "F2", "F3", "F4")
MAX_INTERNAL_DT = 2e-5
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class BenchAirConfig:
    """Everything that determines the bench-air dataset (SI units unless stated).

    Ranges ``(lo, hi)`` are sampled per event: uniformly, or log-uniformly where noted; a range
    with lo == hi fixes the value.

    Experiment: ``n_events``; ``fs`` output rate (Hz); ``substeps`` internal RK4 steps per output
    sample (dt = 1/(fs·substeps) ≤ 2×10⁻⁵ s); ``min_length``/``max_length`` event length bounds
    (samples); ``wingbeats`` wingbeats per event; ``hit_length_bounds`` stretch the
    highest-/lowest-frequency events to exactly min_length/max_length; ``freq_hz`` flapping
    frequency; ``bw_k`` Berman–Wang K (–); ``stroke_amplitude`` peak-to-peak Φ (rad);
    ``ramp_cycles`` duration of the start-from-rest fade-in (wingbeats).
    Manoeuvres: ``segments`` number of constant-command segments per event (drawn uniformly);
    ``stroke_offset`` φ0 of each segment (rad); ``min_segment_cycles`` shortest segment and
    ``transition_cycles`` blend between segments (wingbeats). The first segment's amplitude is the
    event's Latin-hypercube Φ; later ones are drawn uniformly from ``stroke_amplitude``.
    Servo: ``servo_hz`` natural frequency (Hz); ``servo_zeta`` damping ratio; ``servo_max_accel``
    acceleration limit (rad/s²; motor torque over stroke inertia, estimate).
    Wing: ``planform``, ``span``, ``chord_max``, ``root_offset`` (m), ``pitch_axis`` (chords from
    the LE; 0 = hinge on the leading edge); ``membrane_areal_density`` (kg/m², 12.7 µm Mylar);
    ``rod_mass`` leading-edge rod (kg).
    Fluid: ``rho`` (kg/m³); ``coefficients`` family; ``c_rot_scale`` factor on π(0.75 − x̂0);
    ``c_rd`` rotational damping coefficient; ``circulation_scale`` factor on circulatory forces;
    ``wagner`` Wagner lag on/off; ``wake_amplitude`` wake-capture A_wc (–); ``wake_tau_cycles``
    its decay time (wingbeats).
    Hinges: ``k_psi`` pitch stiffness (N·m/rad, log-uniform); ``zeta_psi`` pitch damping ratio
    (c_ψ = 2ζ√(k_ψ·J_ψ), J_ψ with added inertia); ``psi0`` rest pitch (rad); ``k_theta``,
    ``zeta_theta``, ``theta0`` the same for elevation (log-uniform stiffness).
    Rig and sensors: ``hinge_height`` pivot height above the cell plane (m); ``cell_half_side``
    half side of the square of cells (m); ``k_cell`` stiffness per cell (N/m, log-uniform);
    ``plate_mass`` (kg); ``plate_gyration_radius`` rocking radius of gyration (m);
    ``plate_zeta`` modal damping ratio; ``sensor_dynamics`` plate modes on/off;
    ``antialias_hz`` low-pass cutoff before decimation (None = off); ``noise`` white-noise σ
    per cell (N); ``hum`` 50 Hz amplitude (N) at ``hum_hz``; ``drift`` linear drift magnitude
    over an event (N, random sign per cell); ``gain_error`` half-width of the uniform relative
    gain error; ``tare_error`` add a tare residual with σ = the noise σ; ``crosstalk`` magnitude of
    the coupling of lateral force and shaft torque into each cell (–, random sign);
    ``angle_noise`` camera angle noise σ (rad); ``max_lag`` force–camera misalignment bound
    (samples). ``sensor_substeps`` samples per output sample at which the sensor chain (plate
    modes, anti-alias filter) runs, a divisor of ``substeps``; ``chunk_steps`` internal steps per
    progress chunk (memory/speed only).
    """

    n_events: int = 153
    fs: float = 5000.0
    substeps: int = 10
    min_length: int = 550
    max_length: int = 3787
    wingbeats: Range = (2.0, 6.0)
    hit_length_bounds: bool = True
    freq_hz: Range = (5.0, 20.0)
    bw_k: Range = (0.01, 1.0)
    stroke_amplitude: Range = (math.pi / 6.0, math.pi / 3.0)
    ramp_cycles: float = 0.5
    segments: tuple[int, int] = (1, 1)
    stroke_offset: Range = (0.0, 0.0)
    split_cycle: Range = (0.0, 0.0)
    min_segment_cycles: float = 2.0
    transition_cycles: float = 1.0
    servo_hz: Range = (50.0, 150.0)
    servo_zeta: Range = (0.6, 0.8)
    servo_max_accel: float = 3.0e4
    planform: str = "half-ellipse"
    span: float = 0.070
    chord_max: float = 0.030
    root_offset: float = 0.005
    pitch_axis: float = 0.0
    membrane_areal_density: float = 12.7e-6 * 1390.0
    rod_mass: Range = (40e-6, 90e-6)
    rho: float = 1.20
    coefficients: str = "dickinson"
    c_rot_scale: Range = (0.7, 1.3)
    c_rd: Range = (2.0, 5.0)
    circulation_scale: Range = (0.7, 1.1)
    wagner: bool = False
    wake_amplitude: Range = (0.0, 0.5)
    wake_tau_cycles: Range = (0.05, 0.10)
    k_psi: Range = (2e-5, 5e-4)
    zeta_psi: Range = (0.02, 0.15)
    psi0: Range = (-5.0 * _DEG, 5.0 * _DEG)
    k_theta: Range = (3e-3, 5e-2)
    zeta_theta: Range = (0.02, 0.15)
    theta0: Range = (0.0, 0.0)
    hinge_height: float = 0.08
    cell_half_side: float = 0.03
    k_cell: Range = (1e5, 1e6)
    plate_mass: Range = (0.05, 0.3)
    plate_gyration_radius: Range = (0.03, 0.06)
    plate_zeta: Range = (0.02, 0.08)
    sensor_dynamics: bool = True
    antialias_hz: float | None = 1500.0
    noise: Range = (0.5e-3, 2e-3)
    hum: Range = (0.1e-3, 1e-3)
    hum_hz: float = 50.0
    drift: Range = (1e-3, 5e-3)
    gain_error: float = 0.01
    tare_error: bool = True
    crosstalk: Range = (0.01, 0.03)
    angle_noise: Range = (0.3 * _DEG, 1.0 * _DEG)
    max_lag: int = 2
    sensor_substeps: int = 5
    chunk_steps: int = 500

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple) and not (len(v) == 2 and v[0] <= v[1]):
                raise FlapinvError(f"bench-air config: {f.name}={v!r} must be a range (lo, hi) with lo <= hi")
        if self.segments[0] < 1 or self.min_segment_cycles <= 0 or self.transition_cycles <= 0:
            raise FlapinvError(
                "bench-air config: need segments >= 1 and positive min_segment_cycles, transition_cycles"
            )
        if self.n_events < 1:
            raise FlapinvError("bench-air config: n_events must be at least 1")
        if not 0 < self.min_length <= self.max_length:
            raise FlapinvError("bench-air config: need 0 < min_length <= max_length")
        if self.fs <= 0 or self.substeps < 1 or self.dt > MAX_INTERNAL_DT * (1 + 1e-9):
            raise FlapinvError(
                f"bench-air config: internal step 1/(fs·substeps) must be <= {MAX_INTERNAL_DT} s; raise substeps"
            )
        for name in ("k_psi", "k_theta", "wake_tau_cycles", "servo_hz", "k_cell", "plate_mass"):
            if getattr(self, name)[0] <= 0:
                raise FlapinvError(f"bench-air config: {name} must be positive")
        if self.freq_hz[0] <= 0 or not (0.0 <= self.bw_k[0] and self.bw_k[1] <= 1.0):
            raise FlapinvError("bench-air config: need freq_hz > 0 and bw_k within [0, 1]")
        if self.sensor_substeps < 1 or self.substeps % self.sensor_substeps:
            raise FlapinvError("bench-air config: sensor_substeps must divide substeps")
        if self.antialias_hz is not None and not 0 < self.antialias_hz < self.fs * self.sensor_substeps / 2:
            raise FlapinvError("bench-air config: antialias_hz must lie below the sensor chain's Nyquist rate")

    @property
    def manoeuvres(self) -> bool:
        """Whether events carry a manoeuvre schedule (more than one segment, or offsets)."""
        return self.segments[1] > 1 or self.stroke_offset != (0.0, 0.0) or self.split_cycle != (0.0, 0.0)

    @property
    def dt(self) -> float:
        """Internal integration step (s)."""
        return 1.0 / (self.fs * self.substeps)

    def without_sensor_errors(self) -> BenchAirConfig:
        """The same rig with ideal sensors: no noise, hum, drift, gain/tare error, cross-talk,
        angle noise or lag, rigid plate and no anti-alias filter (for checks and ablations)."""
        return dataclasses.replace(
            self,
            noise=(0.0, 0.0),
            hum=(0.0, 0.0),
            drift=(0.0, 0.0),
            gain_error=0.0,
            tare_error=False,
            crosstalk=(0.0, 0.0),
            angle_noise=(0.0, 0.0),
            max_lag=0,
            sensor_dynamics=False,
            antialias_hz=None,
        )


def _planform(cfg: BenchAirConfig) -> Planform:
    return Planform(cfg.planform, cfg.span, cfg.chord_max, cfg.root_offset, cfg.pitch_axis)


def draw_parameters(cfg: BenchAirConfig, seed: int) -> dict[str, Array]:
    """Per-event parameters (arrays of length n_events) drawn from ``seed``.

    The design (f, K, Φ, length) uses a Latin hypercube; physics, sensor and noise parameters use
    their own random streams, so changing one group's ranges leaves the others unchanged.
    """
    n = cfg.n_events
    design_rng, phys_rng, sensor_rng, _ = np.random.default_rng(seed).spawn(4)
    u = latin_hypercube(n, 4, design_rng)
    freq = scale_uniform(u[:, 0], cfg.freq_hz)
    lo = np.maximum(cfg.wingbeats[0], cfg.min_length * freq / cfg.fs)
    hi = np.minimum(cfg.wingbeats[1], cfg.max_length * freq / cfg.fs)
    hi = np.maximum(hi, lo)
    beats = lo + u[:, 3] * (hi - lo)
    length = np.clip(np.rint(beats * cfg.fs / freq), cfg.min_length, cfg.max_length)
    if cfg.hit_length_bounds and n >= 2:
        fast, slow = int(np.argmax(freq)), int(np.argmin(freq))
        if cfg.min_length * freq[fast] / cfg.fs >= cfg.wingbeats[0]:
            length[fast] = cfg.min_length
        if cfg.max_length * freq[slow] / cfg.fs <= cfg.wingbeats[1]:
            length[slow] = cfg.max_length
    p: dict[str, Array] = {
        "freq_hz": freq,
        "bw_k": scale_uniform(u[:, 1], cfg.bw_k),
        "stroke_amplitude": scale_uniform(u[:, 2], cfg.stroke_amplitude),
        "length": length.astype(np.int64),
        "n_wingbeats": length * freq / cfg.fs,
    }
    r = phys_rng
    p["servo_hz"] = draw_uniform(r, cfg.servo_hz, n)
    p["servo_zeta"] = draw_uniform(r, cfg.servo_zeta, n)
    p["rod_mass"] = draw_uniform(r, cfg.rod_mass, n)
    p["c_rot"] = theoretical_c_rot(cfg.pitch_axis) * draw_uniform(r, cfg.c_rot_scale, n)
    p["c_rd"] = draw_uniform(r, cfg.c_rd, n)
    p["circulation_scale"] = draw_uniform(r, cfg.circulation_scale, n)
    p["wake_amplitude"] = draw_uniform(r, cfg.wake_amplitude, n)
    p["wake_tau_s"] = draw_uniform(r, cfg.wake_tau_cycles, n) / freq
    p["k_psi"] = draw_log_uniform(r, cfg.k_psi, n)
    p["zeta_psi"] = draw_uniform(r, cfg.zeta_psi, n)
    p["psi0"] = draw_uniform(r, cfg.psi0, n)
    p["k_theta"] = draw_log_uniform(r, cfg.k_theta, n)
    p["zeta_theta"] = draw_uniform(r, cfg.zeta_theta, n)
    p["theta0"] = draw_uniform(r, cfg.theta0, n)
    s = sensor_rng
    p["k_cell"] = draw_log_uniform(s, cfg.k_cell, n)
    p["plate_mass"] = draw_uniform(s, cfg.plate_mass, n)
    p["plate_inertia"] = p["plate_mass"] * draw_uniform(s, cfg.plate_gyration_radius, n) ** 2
    p["plate_zeta"] = draw_uniform(s, cfg.plate_zeta, n)
    p["noise"] = draw_uniform(s, cfg.noise, n)
    p["hum"] = draw_uniform(s, cfg.hum, n)
    p["hum_phase"] = s.uniform(0.0, 2.0 * np.pi, (n, 4))
    p["drift"] = draw_uniform(s, cfg.drift, n * 4).reshape(n, 4) * s.choice([-1.0, 1.0], (n, 4))
    p["gain"] = s.uniform(-cfg.gain_error, cfg.gain_error, (n, 4))
    p["tare_offset"] = s.standard_normal((n, 4)) * p["noise"][:, None] * float(cfg.tare_error)
    crosstalk_sign = s.choice([-1.0, 1.0], (n, 3, 4))
    p["crosstalk"] = draw_uniform(s, cfg.crosstalk, n * 12).reshape(n, 3, 4) * crosstalk_sign
    p["angle_noise"] = draw_uniform(s, cfg.angle_noise, n)
    p["lag"] = s.integers(0, cfg.max_lag + 1, n)
    if cfg.manoeuvres:
        p.update(draw_schedule(cfg, p, np.random.default_rng(seed).spawn(5)[4]))
    return p


def draw_schedule(cfg: BenchAirConfig, p: dict[str, Array], rng: np.random.Generator) -> dict[str, Array]:
    """Each event's manoeuvre schedule, padded to ``cfg.segments[1]`` segments: start times
    ``segment_start_s`` [n, S] (s; the first at the end of the fade-in), ``segment_amplitude`` and
    ``segment_offset`` [n, S] (rad), and with a ``split_cycle`` range ``segment_split`` [n, S]
    (split-cycle δ, drawn last so the other draws do not move). Unused segments repeat the last
    one (no change). Segments are at least ``min_segment_cycles`` long where the event allows; a
    short event gets fewer."""
    n, s_max = len(p["freq_hz"]), int(cfg.segments[1])
    period = 1.0 / p["freq_hz"]
    duration = p["length"] / cfg.fs
    start0 = cfg.ramp_cycles * period
    wanted = rng.integers(cfg.segments[0], s_max + 1, n)
    room = np.floor((duration - start0) / (cfg.min_segment_cycles * period)).astype(np.int64)
    count = np.clip(np.minimum(wanted, room), 1, s_max)
    starts = np.empty((n, s_max))
    amps = draw_uniform(rng, cfg.stroke_amplitude, n * s_max).reshape(n, s_max)
    offsets = draw_uniform(rng, cfg.stroke_offset, n * s_max).reshape(n, s_max)
    amps[:, 0] = p["stroke_amplitude"]
    cuts = rng.dirichlet(np.ones(s_max), n)
    for i in range(n):
        c = int(count[i])
        slack = duration[i] - start0[i] - c * cfg.min_segment_cycles * period[i]
        lengths = cfg.min_segment_cycles * period[i] + slack * cuts[i, :c] / cuts[i, :c].sum()
        starts[i, :c] = start0[i] + np.concatenate([[0.0], np.cumsum(lengths[:-1])])
        starts[i, c:] = duration[i]
    out = {
        "segment_start_s": starts,
        "segment_amplitude": _hold_last(amps, count),
        "segment_offset": _hold_last(offsets, count),
        "n_segments": count,
    }
    if cfg.split_cycle != (0.0, 0.0):
        out["segment_split"] = _hold_last(draw_uniform(rng, cfg.split_cycle, n * s_max).reshape(n, s_max), count)
    return out


def _hold_last(values: Array, count: Array) -> Array:
    """``values`` [n, S] with every segment past each event's ``count`` set to its last used one."""
    idx = np.minimum(np.arange(values.shape[1])[None, :], np.asarray(count)[:, None] - 1)
    return np.take_along_axis(values, idx, axis=1)


def scheduled_command(t: Array, p: dict[str, Array], ramp: Array, transition_cycles: float) -> Array:
    """Commanded stroke angle (rad) at times ``t`` [T, 1] of events with a manoeuvre schedule:
    the fade-in times the Berman–Wang profile of the current amplitude, plus the current offset;
    amplitude, offset and split-cycle δ (where scheduled) move between segments along
    raised-cosine blends; a split-cycle stroke is the Berman–Wang angle at the warped phase
    (:func:`~flapinv.sim.kinematics.split_cycle_phase`)."""
    blend = transition_cycles / p["freq_hz"]
    amp = np.broadcast_to(p["segment_amplitude"][:, 0], np.broadcast_shapes(t.shape, p["freq_hz"].shape)).copy()
    offset = np.broadcast_to(p["segment_offset"][:, 0], amp.shape).copy()
    split = p.get("segment_split")
    delta = None if split is None else np.broadcast_to(split[:, 0], amp.shape).copy()
    for j in range(1, p["segment_amplitude"].shape[1]):
        w = start_ramp(t - p["segment_start_s"][:, j], blend)
        amp += w * (p["segment_amplitude"][:, j] - p["segment_amplitude"][:, j - 1])
        offset += w * (p["segment_offset"][:, j] - p["segment_offset"][:, j - 1])
        if delta is not None and split is not None:
            delta += w * (split[:, j] - split[:, j - 1])
    t_stroke = t if delta is None else split_cycle_phase(t * p["freq_hz"], delta) / p["freq_hz"]
    return start_ramp(t, ramp) * (berman_wang_angle(t_stroke, p["freq_hz"], p["bw_k"], amp) + offset)


@dataclass
class BenchAirResult:
    """Raw output of :func:`simulate`, event axis second: ``cells`` [T, n, 4] measured (N; zero
    after each event's length + lag), ``kinematics`` [T, n, 3] measured (φ, θ, ψ rad; noise-free
    after each event's length), ``params`` per-event parameters, ``mass``
    the wings' mass properties. With ``record_truth``: ``true_kinematics`` [T, n, 3], ``cells_clean``
    [T, n, 4] (tared, before sensor errors), ``fluid_force`` [T, n, 3] world (N) and
    ``plate_wrench`` [T, n, 3] tared (F_z, M_x, M_y) at the plate centre (N, N·m), on the force
    time base (before the lag shift)."""

    params: dict[str, Array]
    cells: Array
    kinematics: Array
    mass: MassProperties
    truth: dict[str, Array] = field(default_factory=dict)


class _Rig:
    """Everything about the batch of events that the integrator and the sensor chain need."""

    def __init__(self, cfg: BenchAirConfig, p: dict[str, Array]) -> None:
        n = int(len(p["freq_hz"]))
        self.cfg = cfg
        self.planform = _planform(cfg)
        self.integrals = self.planform.integrals()
        self.mass = wing_mass(self.planform, cfg.membrane_areal_density, p["rod_mass"])
        self.aero = AeroParams(
            rho=cfg.rho,
            c_rot=p["c_rot"],
            c_rd=p["c_rd"],
            circulation_scale=p["circulation_scale"],
            coefficients=cfg.coefficients,
        )
        self.model = QuasiSteadyModel(self.aero, self.integrals)
        j_psi = self.mass.j_span + self.model.am_xx
        j_theta = self.mass.j_span + self.mass.j_chord
        self.hinge = HingeParams(
            k_theta=p["k_theta"],
            c_theta=2.0 * p["zeta_theta"] * np.sqrt(p["k_theta"] * j_theta),
            k_psi=p["k_psi"],
            c_psi=2.0 * p["zeta_psi"] * np.sqrt(p["k_psi"] * j_psi),
            theta0=p["theta0"],
            psi0=p["psi0"],
        )
        self.wing = PassiveWing(self.mass, self.model, self.hinge, GRAVITY, wagner=cfg.wagner)
        self.servo = ServoParams(2.0 * np.pi * p["servo_hz"], p["servo_zeta"], cfg.servo_max_accel)
        self.layout = CellLayout.square(cfg.cell_half_side)
        self.statics = self.layout.statics_matrix()
        self.plate = PlateParams(p["k_cell"], p["plate_mass"], p["plate_inertia"], p["plate_zeta"])
        self.crosstalk_arm = float(np.mean(np.hypot(*self.layout.xy.T)))
        self.n = n


def simulate(
    cfg: BenchAirConfig,
    seed: int = 3407,
    progress: bool = False,
    params: dict[str, Array] | None = None,
    record_truth: bool = False,
    name: str = NAME,
) -> BenchAirResult:
    """Simulate all events of ``cfg``; ``params`` overrides :func:`draw_parameters`.

    Deterministic in (cfg, seed, params). Returns arrays on a common time base long enough for
    the longest event (:func:`build` cuts each event to its length).
    """
    p = draw_parameters(cfg, seed) if params is None else {k: np.asarray(v) for k, v in params.items()}
    n = int(len(p["freq_hz"]))
    if n != cfg.n_events:
        raise FlapinvError(f"bench-air: params hold {n} events but the config has n_events={cfg.n_events}")
    n_out = int(np.max(p["length"] + p["lag"]))
    raw = _integrate(cfg, p, n_out, progress, record_truth, name)
    noise_rng = np.random.default_rng(seed).spawn(4)[3]
    mass = wing_mass(_planform(cfg), cfg.membrane_areal_density, p["rod_mass"])
    return _finish(cfg, p, raw, mass, noise_rng, record_truth)


def _integrate(
    cfg: BenchAirConfig, p: dict[str, Array], n_out: int, progress: bool, record_truth: bool, name: str = NAME
) -> dict[str, Array]:
    """RK4 integration of all events at once plus the noise-free sensor chain.

    Returns the tared readings ``cells`` and true angles ``kin`` [n_out, n, ·] at the output
    rate (and, with ``record_truth``, the clean cells, fluid force and plate wrench).
    """
    rig = _Rig(cfg, p)
    n, dt = rig.n, cfg.dt
    n_grid = (n_out - 1) * cfg.substeps + 1
    n_states = 6 + (8 if cfg.wagner else 0)
    freq, k_bw, amp = p["freq_hz"], p["bw_k"], p["stroke_amplitude"]
    ramp = cfg.ramp_cycles / freq
    wing = rig.wing
    wn = rig.servo.omega_n
    ws2, tzw, amax = wn * wn, 2.0 * rig.servo.zeta * wn, float(rig.servo.max_accel)
    wake_amp = p["wake_amplitude"] * rig.model.wake_force_scale()
    wake_decay = np.exp(-dt / p["wake_tau_s"])

    def deriv(y: Array, cmd: Array, wake: Array) -> tuple[Array, Array]:
        phi_d = y[1]
        acc = ws2 * (cmd - y[0]) - tzw * phi_d
        acc = np.minimum(np.maximum(acc, -amax), amax)
        z = y[6:].reshape(2, 4, n) if cfg.wagner else None
        th_dd, ps_dd, speed2, dz = wing.accelerations(phi_d, acc, y[2:4], y[4:6], wake, z)
        dy = np.empty_like(y)
        dy[0] = phi_d
        dy[1] = acc
        dy[2:4] = y[4:6]
        dy[4] = th_dd
        dy[5] = ps_dd
        if dz is not None:
            dy[6:] = dz.reshape(8, n)
        return dy, speed2

    y = np.zeros((n_states, n))
    y[2], y[3] = wing.static_equilibrium()
    wake = np.zeros(n)
    peak = np.zeros(n)
    sensor = _SensorChain(cfg, rig, n_out, p["crosstalk"], record_truth)
    h, h2, h6 = dt, 0.5 * dt, dt / 6.0
    stride = cfg.substeps // cfg.sensor_substeps
    chunk = stride * max(1, cfg.chunk_steps // stride)
    starts = range(0, n_grid, chunk)
    for n0 in tqdm(starts, desc=f"{name}: integrating", unit="chunk", disable=not progress, leave=False):
        m = min(chunk, n_grid - n0)
        t_half = (n0 + 0.5 * np.arange(2 * m + 1)) * dt
        if "segment_start_s" in p:
            cmd = scheduled_command(t_half[:, None], p, ramp, cfg.transition_cycles)
        else:
            cmd = stroke_command(t_half[:, None], freq, k_bw, amp, ramp)
        m_s = (m + stride - 1) // stride
        ys = np.empty((m_s, n_states, n))
        k1s = np.empty((m_s, n_states, n))
        wakes = np.empty((m_s, n))
        for j in range(m):
            c1 = cmd[2 * j + 1]
            k1, speed2 = deriv(y, cmd[2 * j], wake)
            k2, _ = deriv(y + h2 * k1, c1, wake)
            k3, _ = deriv(y + h2 * k2, c1, wake)
            k4, _ = deriv(y + h * k3, cmd[2 * j + 2], wake)
            if j % stride == 0:
                js = j // stride
                ys[js] = y
                k1s[js] = k1
                wakes[js] = wake
            y_new = y + h6 * (k1 + 2.0 * (k2 + k3) + k4)
            np.maximum(peak, speed2, out=peak)
            rev = y_new[1] * y[1] < 0.0
            if rev.any():
                sign = -np.sign(y_new[1] * np.cos(y_new[2]) * np.cos(y_new[3]))
                wake = np.where(rev, sign * wake_amp * peak, wake * wake_decay)
                peak = np.where(rev, 0.0, peak)
            else:
                wake = wake * wake_decay
            y = y_new
        sensor.process(n0, stride, ys, k1s, wakes)
    return sensor.outputs


class _SensorChain:
    """Turns the integrated states into tared, noise-free cell readings chunk by chunk at the
    fine rate (plate modes, statics, cross-talk, anti-alias), then decimates."""

    def __init__(self, cfg: BenchAirConfig, rig: _Rig, n_out: int, crosstalk: Array, record_truth: bool) -> None:
        self.cfg, self.rig = cfg, rig
        self.crosstalk = np.asarray(crosstalk, dtype=np.float64)
        n = rig.n
        fs_fine = cfg.fs * cfg.sensor_substeps
        self.plate = PlateDynamics(rig.plate, rig.layout, fs_fine, n) if cfg.sensor_dynamics else None
        self.aa = AntiAlias(cfg.antialias_hz, fs_fine, (n, 4)) if cfg.antialias_hz else None
        self.record_truth = record_truth
        self.outputs: dict[str, Array] = {"cells": np.zeros((n_out, n, 4)), "kin": np.zeros((n_out, n, 3))}
        if record_truth:
            for key, width in (("cells_clean", 4), ("fluid_force", 3), ("plate_wrench", 3)):
                self.outputs[key] = np.zeros((n_out, n, width))
        self.tare: Array | None = None

    def process(self, n0: int, stride: int, ys: Array, k1s: Array, wakes: Array) -> None:
        cfg, rig = self.cfg, self.rig
        phi, phi_d, th, ps, th_d, ps_d = (ys[:, i] for i in range(6))
        phi_dd, th_dd, ps_dd = k1s[:, 1], k1s[:, 4], k1s[:, 5]
        omega = body_rates(phi_d, th, th_d, ps, ps_d)
        omega_dot = body_accelerations(phi_d, phi_dd, th, th_d, th_dd, ps, ps_d, ps_dd)
        circulation = None
        if cfg.wagner:
            _, g = rig.model.circulatory(*omega)
            z = np.moveaxis(ys[:, 6:].reshape(ys.shape[0], 2, 4, rig.n), 0, 2)
            circulation = tuple(wagner_effective(np.stack(g), z))
        fluid = rig.model.loads(omega, omega_dot, wakes, circulation)
        axes = wing_axes(phi, th, ps)
        force, moment = wing_reaction(axes, omega, omega_dot, fluid, rig.mass, GRAVITY)
        f_z, m_x, m_y = plate_load(force, moment, cfg.hinge_height)
        loads = np.stack([-f_z, -m_x, m_y, force[..., 0], force[..., 1], moment[..., 2]], axis=-1)
        if self.tare is None:
            self.tare = loads[0].copy()
        loads -= self.tare
        b = loads[..., :3]
        dyn = self.plate(b) if self.plate is not None else b
        cells = np.einsum("tnk,ck->tnc", dyn, rig.statics)
        lateral = loads[..., 3:] * np.array([1.0, 1.0, 1.0 / rig.crosstalk_arm])
        cells += np.einsum("tnk,nkc->tnc", lateral, self.crosstalk)
        if self.aa is not None:
            cells = self.aa(cells)
        idx = n0 + stride * np.arange(ys.shape[0])
        keep = idx % cfg.substeps == 0
        out = idx[keep] // cfg.substeps
        o = self.outputs
        o["cells"][out] = cells[keep]
        o["kin"][out] = np.stack([phi[keep], th[keep], ps[keep]], axis=-1)
        if self.record_truth:
            o["cells_clean"][out] = np.einsum("tnk,ck->tnc", b[keep], rig.statics)
            o["fluid_force"][out] = _fluid_world(axes, fluid)[keep]
            o["plate_wrench"][out] = np.stack([-b[..., 0], -b[..., 1], b[..., 2]], axis=-1)[keep]


def _finish(
    cfg: BenchAirConfig,
    p: dict[str, Array],
    raw: dict[str, Array],
    mass: MassProperties,
    rng: np.random.Generator,
    record_truth: bool,
) -> BenchAirResult:
    """Apply the per-event measurement errors over each event's own samples (event by event, in
    order, from ``rng``); the drift reaches its full value at the event's last sample."""
    cells, kin_true = raw["cells"], raw["kin"]
    n_out, n = cells.shape[:2]
    errors = SensorErrors(
        gain=p["gain"],
        offset=p["tare_offset"],
        drift=p["drift"],
        hum=p["hum"],
        hum_phase=p["hum_phase"],
        noise=p["noise"],
        hum_hz=cfg.hum_hz,
    )
    measured = np.zeros_like(cells)
    kin = kin_true.copy()
    t = np.arange(n_out) / cfg.fs
    for i in range(n):
        length = int(p["length"][i])
        span = length + int(p["lag"][i])
        measured[:span, i] = apply_sensor_errors(cells[:span, i], t[:span], errors, i, rng)
        kin[:length, i] += rng.standard_normal((length, 3)) * p["angle_noise"][i]
    truth: dict[str, Array] = {}
    if record_truth:
        truth = {"true_kinematics": kin_true}
        truth.update({k: raw[k] for k in ("cells_clean", "fluid_force", "plate_wrench")})
    return BenchAirResult(params=p, cells=measured, kinematics=kin, mass=mass, truth=truth)


def _fluid_world(axes: tuple[Array, Array, Array], fluid: Any) -> Array:
    _, e_c, e_n = axes
    return e_c * fluid.f_c[..., None] + e_n * fluid.f_n[..., None]


def _event_params(p: dict[str, Array], i: int) -> dict[str, Any]:
    out: dict[str, Any] = {"event_index": i}
    for key, value in p.items():
        v = np.asarray(value)[i]
        out[key] = v.tolist() if v.ndim else (int(v) if np.issubdtype(v.dtype, np.integer) else float(v))
    return out


def config_dict(cfg: BenchAirConfig) -> dict[str, Any]:
    """JSON-able dict of the config (tuples as lists)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()}


def control_config() -> BenchAirConfig:
    """The ``bench-air-control`` rig: the controller's training data.

    The pair/quad vehicles flap at 12 Hz with K 0.5 and command amplitudes of 30–60° and offsets
    within ±10° (the allocation's bound); bench-air's events are 2–6 wingbeats from rest over
    5–20 Hz and K 0.01–1, so few windows are steady flapping near the vehicle's point. Here every
    event is 10–20 wingbeats at 10–14 Hz, K 0.3–0.7, in 2–4 manoeuvre segments of (Φ, φ0), with an
    elevation rest bias of ±5°; the sensor chain (noise, drift, hum, cross-talk, lag) is
    bench-air's. 120 events."""
    deg = _DEG
    return BenchAirConfig(
        n_events=120,
        min_length=3500,
        max_length=10000,
        wingbeats=(10.0, 20.0),
        hit_length_bounds=False,
        freq_hz=(10.0, 14.0),
        bw_k=(0.3, 0.7),
        segments=(2, 4),
        stroke_offset=(-10.0 * deg, 10.0 * deg),
        theta0=(-5.0 * deg, 5.0 * deg),
    )


def split_config() -> BenchAirConfig:
    """The ``bench-air-split`` rig: :func:`control_config` whose manoeuvre segments also draw a
    split-cycle δ ∈ [−0.35, 0.35] (the half-stroke from the upper to the lower reversal takes
    (1 + δ)/2 of the wingbeat), the training data of the yaw channel (docs/learned-policy.md §8)."""
    return dataclasses.replace(control_config(), split_cycle=(-0.35, 0.35))


def build(cfg: BenchAirConfig | None = None, seed: int = 3407, progress: bool = False, name: str = NAME) -> Dataset:
    """Build the bench-air :class:`Dataset` ``name`` (forces F1–F4 in N at ``cfg.fs``, angles in rad)."""
    cfg = cfg or BenchAirConfig()
    res = simulate(cfg, seed, progress, name=name)
    p = res.params
    events = []
    for i in range(cfg.n_events):
        length, lag = int(p["length"][i]), int(p["lag"][i])
        events.append(
            Event(
                forces=res.cells[lag : lag + length, i],
                kinematics=res.kinematics[:length, i],
                params=_event_params(p, i),
            )
        )
    provenance = {
        "source": "simulated",
        "simulator": "flapinv.sim.bench_air",
        "simulator_version": SIM_VERSION,
        "seed": int(seed),
        "description": (
            "air rig: Berman-Wang stroke through a servo, passive elevation/pitch hinges, "
            "quasi-steady aerodynamics, four vertical load cells under the motor plate"
        ),
        "config": config_dict(cfg),
    }
    return Dataset(
        name=name,
        fs=float(cfg.fs),
        force_channels=list(FORCE_CHANNELS),
        force_units=["N"] * 4,
        events=events,
        provenance=provenance,
    )
