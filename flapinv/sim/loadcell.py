"""Load cells under the motor plate: rigid-plate statics, plate dynamics, anti-aliasing, errors.

Statics (docs/physics.md §3.2): N equal vertical springs at (x_i, y_i) in the plane z = 0 carry the
wrench (F_z up, M_x, M_y about the plate centre) applied from above. Compressions R_i (positive
when pressed) satisfy ΣR_i = −F_z, Σy_iR_i = −M_x, Σx_iR_i = M_y; with equal stiffness the cells
share the load by the minimum-norm solution R = Gᵀ(GGᵀ)⁻¹b. Dynamics (§3.3): the plate and motor
(mass M_p, rocking inertia I_p) on the cells form three decoupled modes for a symmetric layout
(Σx = Σy = Σxy = 0): bounce ω_b = √(N k/M_p) and rocking ω_r = √(k Σy²/I_p), each passing the
load through H(s) = (2ζωs + ω²)/(s² + 2ζωs + ω²) (spring plus damper force over applied load).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Array = np.ndarray


@dataclass(frozen=True)
class CellLayout:
    """Positions (x, y) in metres of the vertical load cells, in channel order F1, F2, …"""

    positions: tuple[tuple[float, float], ...]

    @classmethod
    def square(cls, half_side: float = 0.03) -> CellLayout:
        """Cells at the corners of a 2·half_side square, ordered as in the rig's torque formula
        τ_x = (r/2)[(F1+F2) − (F3+F4)], τ_y = (r/2)[(F2+F3) − (F1+F4)] (r = 2·half_side)."""
        s = half_side
        return cls(((-s, s), (s, s), (s, -s), (-s, -s)))

    @classmethod
    def cross(cls, arm: float = 0.03 * np.sqrt(2.0)) -> CellLayout:
        """Cells on a "+" at (a, 0), (0, a), (−a, 0), (0, −a)."""
        a = arm
        return cls(((a, 0.0), (0.0, a), (-a, 0.0), (0.0, -a)))

    @property
    def xy(self) -> Array:
        """[N, 2] array of positions (m)."""
        return np.asarray(self.positions, dtype=np.float64)

    def is_symmetric(self, tol: float = 1e-9) -> bool:
        """True when Σx = Σy = Σxy = 0, so bounce and the two rocking modes decouple."""
        x, y = self.xy.T
        r2 = max(float(np.sum(x * x + y * y)), 1e-30)
        r = np.sqrt(r2)
        return bool(abs(x.sum()) <= tol * r and abs(y.sum()) <= tol * r and abs(np.sum(x * y)) <= tol * r2)

    def statics_matrix(self) -> Array:
        """[N, 3] matrix mapping b = (−F_z, −M_x, M_y) to the cell compressions."""
        x, y = self.xy.T
        g = np.stack([np.ones_like(x), y, x])
        return g.T @ np.linalg.inv(g @ g.T)


def cell_forces(f_z: Array, m_x: Array, m_y: Array, layout: CellLayout) -> Array:
    """Cell compressions [..., N] (N) for the wrench applied to the plate from above
    (``f_z`` upward force, ``m_x``, ``m_y`` moments about the plate centre, N and N·m)."""
    b = np.stack([-np.asarray(f_z), -np.asarray(m_x), np.asarray(m_y)], axis=-1)
    return b @ layout.statics_matrix().T


def plate_load(force: Array, moment: Array, hinge_height: float) -> tuple[Array, Array, Array]:
    """(F_z, M_x, M_y) on the plate centre from a wrench (world [..., 3], moment about a point
    ``hinge_height`` metres above the plate centre on the stroke axis)."""
    return (
        force[..., 2],
        moment[..., 0] - hinge_height * force[..., 1],
        moment[..., 1] + hinge_height * force[..., 0],
    )


@dataclass(frozen=True)
class PlateParams:
    """Plate + motor on the cells: ``k_cell`` stiffness per cell (N/m), ``mass`` M_p (kg),
    ``inertia`` rocking inertia about both horizontal axes (kg·m²), ``zeta`` modal damping
    ratio. Scalars or per-event arrays."""

    k_cell: Array | float
    mass: Array | float
    inertia: Array | float
    zeta: Array | float

    def mode_frequencies(self, layout: CellLayout) -> tuple[Array, Array, Array]:
        """Angular frequencies (rad/s) of bounce and of rocking about x and y."""
        x, y = layout.xy.T
        k = np.asarray(self.k_cell, dtype=np.float64)
        n = len(x)
        return (
            np.sqrt(n * k / np.asarray(self.mass)),
            np.sqrt(k * np.sum(y * y) / np.asarray(self.inertia)),
            np.sqrt(k * np.sum(x * x) / np.asarray(self.inertia)),
        )


def modal_filter(omega: Array, zeta: Array, fs: float) -> tuple[Array, Array]:
    """Digital biquads (b, a), each [..., 3], of H(s) = (2ζωs + ω²)/(s² + 2ζωs + ω²) at rate
    ``fs``: bilinear transform prewarped at ω, so the resonance frequency is exact."""
    w = np.asarray(omega, dtype=np.float64)
    z = np.asarray(zeta, dtype=np.float64)
    k = w / np.tan(w / (2.0 * fs))
    b1, b0, a1, a0 = 2.0 * z * w, w * w, 2.0 * z * w, w * w
    num = np.stack([b1 * k + b0, 2.0 * b0 + 0.0 * k, b0 - b1 * k], axis=-1)
    den = np.stack([k * k + a1 * k + a0, 2.0 * a0 - 2.0 * k * k, k * k - a1 * k + a0], axis=-1)
    return num / den[..., :1], den / den[..., :1]


class PlateDynamics:
    """Streams the load vector b = (−F_z, −M_x, M_y) [T, n_events, 3] through the three plate
    modes of every event (:func:`modal_filter` at ``fs`` Hz), keeping filter state between
    calls so a long record can be processed in chunks."""

    def __init__(self, params: PlateParams, layout: CellLayout, fs: float, n_events: int) -> None:
        if not layout.is_symmetric():
            raise ValueError("plate dynamics need a symmetric cell layout (Σx = Σy = Σxy = 0)")
        omegas = np.stack([np.broadcast_to(w, (n_events,)) for w in params.mode_frequencies(layout)], axis=-1)
        zeta = np.broadcast_to(np.asarray(params.zeta, dtype=np.float64)[..., None], (n_events, 3))
        if np.any(omegas >= np.pi * fs):
            raise ValueError("plate mode above the Nyquist rate of the sensor chain; raise the rate")
        self.num, self.den = modal_filter(omegas, zeta, fs)
        self.state = np.zeros((n_events, 3, 2))

    def __call__(self, b: Array) -> Array:
        from scipy import signal  # scipy.signal takes seconds to import; only the simulation needs it

        out = np.empty_like(b)
        for i in range(b.shape[1]):
            for j in range(3):
                out[:, i, j], self.state[i, j] = signal.lfilter(
                    self.num[i, j], self.den[i, j], b[:, i, j], zi=self.state[i, j]
                )
        return out


class AntiAlias:
    """4th-order Butterworth low-pass at ``cutoff`` Hz on signals [T, ...] sampled at ``fs``,
    streamed in chunks (the data acquisition's anti-alias filter before decimation)."""

    def __init__(self, cutoff: float, fs: float, channel_shape: tuple[int, ...]) -> None:
        from scipy import signal

        self.sos = signal.butter(4, cutoff, fs=fs, output="sos")
        self.state = np.zeros((self.sos.shape[0], 2) + channel_shape)

    def __call__(self, x: Array) -> Array:
        from scipy import signal

        y, self.state = signal.sosfilt(self.sos, x, axis=0, zi=self.state)
        return y


@dataclass(frozen=True)
class SensorErrors:
    """Per-event measurement errors of the cells, each [n_events, N] or [n_events]:
    ``gain`` relative gain error (–), ``offset`` tare residual (N), ``drift`` total linear drift
    over the event (N), ``hum`` 50 Hz mains amplitude (N) with ``hum_phase`` (rad), ``noise``
    white-noise standard deviation (N)."""

    gain: Array
    offset: Array
    drift: Array
    hum: Array
    hum_phase: Array
    noise: Array
    hum_hz: float = 50.0


def apply_sensor_errors(cells: Array, t: Array, errors: SensorErrors, index: int, rng: np.random.Generator) -> Array:
    """Measured readings [T, N] of event ``index`` from its true tared readings ``cells`` [T, N]
    at times ``t`` [T] (s): gain, tare residual, linear drift, mains hum and white noise."""
    duration = max(float(t[-1]), 1e-12)
    e = errors
    hum = e.hum[index] * np.sin(2.0 * np.pi * e.hum_hz * t[:, None] + e.hum_phase[index])
    white = rng.standard_normal(cells.shape) * e.noise[index]
    return (1.0 + e.gain[index]) * cells + e.offset[index] + e.drift[index] * (t[:, None] / duration) + hum + white
