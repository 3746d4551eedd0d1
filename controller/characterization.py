"""What one wing unit can do at the vehicle's flapping frequency, as the flight code reads it.

The allocation needs each wing's achievable envelope, the force-window generator needs waveform
templates, the lookup-table baseline needs lift → amplitude and the learned policy's calibration
needs templates of known amplitude. All come from one :class:`WingCharacterization`: the steady
wingbeat of the *nominal* wing per stroke amplitude, swept once through the plant's physics by
:mod:`flapinv.controller.sim.characterize` (offline; ``flapinv characterize`` and ``flapinv hil
record`` write it) and read here from ``characterization.json`` (:func:`read_characterization`),
so the flight code never runs the physics plant.

File format ``flapinv-wing-characterization/1`` (JSON; floats written with Python's shortest
round-trip repr, so reading gives the swept float64 values bit for bit): ``flap_hz`` (Hz),
``bw_k`` (–), ``wing`` (the nominal :class:`~flapinv.controller.vehicle.WingUnitParams`),
``amplitudes`` [G] (rad), ``unit_wrench`` [G][6] (N, N·m about the hinge, unit axes),
``mean_cells`` [G][4] (N), ``cell_waveforms`` [G][P][4] (N) at phases k/P of the wingbeat.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flapinv import schema
from flapinv.atomic import write_text_atomic
from flapinv.controller.vehicle import VehicleParams, WingUnitParams
from flapinv.errors import FlapinvError
from flapinv.sim import bench_air

Array = np.ndarray
FORMAT = "flapinv-wing-characterization/1"
FILE_NAME = "characterization.json"
WING_FIELDS = tuple(f.name for f in dataclasses.fields(WingUnitParams))
SPEC = {
    "format": str,
    "flap_hz": float,
    "bw_k": float,
    "wing": {name: float for name in WING_FIELDS},
    "amplitudes": [float],
    "unit_wrench": [[float]],
    "mean_cells": [[float]],
    "cell_waveforms": [[[float]]],
}


def grid_bracket(grid: np.ndarray, x: float) -> tuple[int, float]:
    """Interval ``j`` of the increasing ``grid`` and weight λ ∈ [0, 1] with
    x = (1 − λ)·grid[j] + λ·grid[j+1], ``x`` clipped to the grid."""
    x = float(np.clip(x, grid[0], grid[-1]))
    j = int(np.clip(np.searchsorted(grid, x) - 1, 0, len(grid) - 2))
    lam = (x - grid[j]) / (grid[j + 1] - grid[j])
    return j, float(np.clip(lam, 0.0, 1.0))


@dataclass(frozen=True)
class TrainingRanges:
    """Kinematic ranges of the training data (rad, Hz, –): stroke amplitude Φ (peak-to-peak),
    flapping frequency, Berman–Wang K, stroke offset φ0 and split-cycle δ ((0, 0): never varied)."""

    stroke_amplitude: tuple[float, float]
    freq_hz: tuple[float, float]
    bw_k: tuple[float, float]
    stroke_offset: tuple[float, float] = (0.0, 0.0)
    split_cycle: tuple[float, float] = (0.0, 0.0)

    @property
    def has_offsets(self) -> bool:
        """Whether the training data varied the stroke offset (so the model learned it)."""
        return self.stroke_offset[1] > self.stroke_offset[0]

    @property
    def has_splits(self) -> bool:
        """Whether the training data had split-cycle strokes (so the model can be asked for them)."""
        return self.split_cycle[1] > self.split_cycle[0]

    @classmethod
    def from_provenance(cls, config: dict[str, Any] | None) -> TrainingRanges:
        """From a bench-air provenance config (``data.json`` of a run); defaults when absent."""
        d = bench_air.BenchAirConfig()
        c = config or {}

        def pair(key: str, default: tuple[float, float]) -> tuple[float, float]:
            lo, hi = c.get(key, default)
            return lo, hi

        return cls(
            stroke_amplitude=pair("stroke_amplitude", d.stroke_amplitude),
            freq_hz=pair("freq_hz", d.freq_hz),
            bw_k=pair("bw_k", d.bw_k),
            stroke_offset=pair("stroke_offset", (0.0, 0.0)),
            split_cycle=pair("split_cycle", (0.0, 0.0)),
        )

    def check_flapping(self, flap_hz: float, bw_k: float) -> None:
        """Raise unless ``flap_hz`` and ``bw_k`` lie inside the training ranges."""
        f_lo, f_hi = self.freq_hz
        k_lo, k_hi = self.bw_k
        if not (f_lo <= flap_hz <= f_hi and k_lo <= bw_k <= k_hi):
            raise FlapinvError(
                f"vehicle flapping at {flap_hz} Hz with K={bw_k} lies outside the training data "
                f"(f {f_lo}–{f_hi} Hz, K {k_lo}–{k_hi}); the inverse model has never seen it"
            )


@dataclass(frozen=True)
class WingCharacterization:
    """The steady sweep of one wing: per amplitude ``amplitudes`` [G] (rad), ``unit_wrench``
    [G, 6] mean force (N) and moment about the hinge (N·m) in unit axes, ``mean_cells`` [G, 4]
    (N) and ``cell_waveforms`` [G, P, 4] (N) over one wingbeat at phases k/P, all at ``flap_hz``,
    ``bw_k``, of the nominal ``wing``."""

    flap_hz: float
    bw_k: float
    amplitudes: Array
    unit_wrench: Array
    mean_cells: Array
    cell_waveforms: Array
    wing: WingUnitParams = WingUnitParams()

    @property
    def lifts(self) -> Array:
        """Mean lift (unit z force, N) per amplitude, strictly increasing."""
        return self.unit_wrench[:, 2]

    @property
    def lift_range(self) -> tuple[float, float]:
        return float(self.lifts[0]), float(self.lifts[-1])

    def bracket(self, lift: float) -> tuple[int, float]:
        """Grid interval ``j`` and weight λ ∈ [0, 1] with lift = (1 − λ)L_j + λL_{j+1} (clipped)."""
        return grid_bracket(self.lifts, lift)

    def amplitude_for_lift(self, lift: float) -> float:
        """Stroke amplitude (rad) whose steady mean lift is ``lift`` (linear interpolation)."""
        return float(np.interp(lift, self.lifts, self.amplitudes))

    def affine_wrench(self) -> tuple[Array, Array, float]:
        """Least-squares affine fit unit_wrench ≈ w0 + w1·lift over the sweep, and its largest
        residual relative to the largest mean force (forces) or moment (moments) of the sweep (–)."""
        lifts = self.lifts
        design = np.stack([np.ones_like(lifts), lifts], axis=1)
        coef, *_ = np.linalg.lstsq(design, self.unit_wrench, rcond=None)
        resid = np.abs(self.unit_wrench - design @ coef)
        force_scale = np.abs(self.unit_wrench[:, :3]).max()
        moment_scale = max(np.abs(self.unit_wrench[:, 3:]).max(), 1e-30)
        return coef[0], coef[1], float(max(resid[:, :3].max() / force_scale, resid[:, 3:].max() / moment_scale))

    def to_json(self) -> str:
        """The ``flapinv-wing-characterization/1`` document (see the module docstring)."""
        doc = {
            "format": FORMAT,
            "flap_hz": self.flap_hz,
            "bw_k": self.bw_k,
            "wing": dataclasses.asdict(self.wing),
            **{name: getattr(self, name).tolist() for name in ARRAYS},
        }
        return json.dumps(doc, separators=(",", ":")) + "\n"


ARRAYS = ("amplitudes", "unit_wrench", "mean_cells", "cell_waveforms")


def default_path(model: Path) -> Path:
    """Where the characterization of ``model`` lives: ``characterization.json`` in the model's
    folder (an export or run folder) or beside the model file (an ``.onnx``)."""
    model = Path(model)
    return (model if model.is_dir() else model.parent) / FILE_NAME


def write_characterization(path: Path, characterization: WingCharacterization) -> None:
    """Write ``characterization`` to ``path`` atomically."""
    write_text_atomic(path, characterization.to_json())


def read_characterization(path: Path, fix: str) -> WingCharacterization:
    """The characterization in ``path``; a missing, damaged or inconsistent file is one line
    naming the file, the field and ``fix``."""
    path = Path(path)
    doc = schema.read_json(path, "wing characterization", fix, SPEC)
    where = f"{path}: wing characterization"
    if doc["format"] != FORMAT:
        raise FlapinvError(f"{where}: format {doc['format']!r}, expected {FORMAT!r}; {fix}")
    arrays = {}
    for name in ARRAYS:
        try:
            arrays[name] = np.asarray(doc[name], dtype=np.float64)
        except ValueError:
            raise FlapinvError(f"{where}: field '{name}' is ragged (rows of different lengths); {fix}") from None
    g = arrays["amplitudes"].shape[0]
    n_phase = arrays["cell_waveforms"].shape[1] if arrays["cell_waveforms"].ndim == 3 else 0
    shapes = {"amplitudes": (g,), "unit_wrench": (g, 6), "mean_cells": (g, 4), "cell_waveforms": (g, n_phase, 4)}
    for name, shape in shapes.items():
        if arrays[name].shape != shape:
            raise FlapinvError(
                f"{where}: field '{name}' must have shape {list(shape)} (G = {g} amplitudes, "
                f"P = {n_phase} phases), not {list(arrays[name].shape)}; {fix}"
            )
    if g < 2 or n_phase < 2:
        raise FlapinvError(f"{where}: field 'amplitudes' needs at least 2 amplitudes and 2 phases; {fix}")
    lifts = arrays["unit_wrench"][:, 2]
    if np.any(np.diff(arrays["amplitudes"]) <= 0) or np.any(np.diff(lifts) <= 0):
        raise FlapinvError(
            f"{where}: field 'unit_wrench' mean lift must grow with 'amplitudes' (both strictly increasing); {fix}"
        )
    return WingCharacterization(
        flap_hz=float(doc["flap_hz"]),
        bw_k=float(doc["bw_k"]),
        wing=WingUnitParams(**{k: float(doc["wing"][k]) for k in WING_FIELDS}),
        **arrays,
    )


def check_matches(
    characterization: WingCharacterization, vehicle: VehicleParams, ranges: TrainingRanges, source: str, fix: str
) -> None:
    """Raise unless ``characterization`` (read from ``source``) was swept for ``vehicle``'s flapping
    frequency and K, its nominal wing, and the model's training amplitude range ``ranges``."""
    c = characterization
    if (c.flap_hz, c.bw_k) != (float(vehicle.flap_hz), float(vehicle.bw_k)):
        raise FlapinvError(
            f"{source}: field 'flap_hz'/'bw_k' is {c.flap_hz} Hz, K={c.bw_k}, but vehicle "
            f"{vehicle.name!r} flaps at {vehicle.flap_hz} Hz, K={vehicle.bw_k}; {fix}"
        )
    if c.wing != WingUnitParams():
        raise FlapinvError(f"{source}: field 'wing' is not this version's nominal wing; {fix}")
    amps = (float(c.amplitudes[0]), float(c.amplitudes[-1]))
    if amps != tuple(float(a) for a in ranges.stroke_amplitude):
        lo, hi = ranges.stroke_amplitude
        raise FlapinvError(
            f"{source}: field 'amplitudes' spans {math.degrees(amps[0]):.6g}–"
            f"{math.degrees(amps[1]):.6g}°, but the model was trained on "
            f"{math.degrees(lo):.6g}–{math.degrees(hi):.6g}°; {fix}"
        )
    ranges.check_flapping(c.flap_hz, c.bw_k)


def hover_check(vehicle: VehicleParams, characterization: WingCharacterization) -> None:
    """Raise if the vehicle cannot hover inside the envelope (mean lift per wing for the weight)."""
    lo, hi = characterization.lift_range
    need = vehicle.weight / vehicle.n_wings / max(1e-9, float(np.mean([m.matrix[2, 2] for m in vehicle.mounts])))
    if not lo < need < hi:
        raise FlapinvError(
            f"vehicle {vehicle.name!r}: hover needs {need * 1e3:.2f} mN per wing but the wings reach "
            f"{lo * 1e3:.2f}–{hi * 1e3:.2f} mN at {vehicle.flap_hz} Hz; change the mass or frequency"
        )


def envelope_summary(characterization: WingCharacterization) -> dict[str, object]:
    """JSON-able summary of the envelope (for the metrics file)."""
    c = characterization
    w0, w1, resid = c.affine_wrench()
    return {
        "flap_hz": c.flap_hz,
        "bw_k": c.bw_k,
        "amplitude_deg": [math.degrees(float(a)) for a in (c.amplitudes[0], c.amplitudes[-1])],
        "lift_mN": [1e3 * x for x in c.lift_range],
        "affine_fit_max_relative_residual": resid,
    }
