"""The data model: a dataset is a list of events of synchronous forces and wing kinematics.

Kinematics are always in radians, in the canonical order stroke φ, elevation θ, pitch ψ.
Forces keep the sensor's own channels and units (load cells in newtons for the air rig;
normal/chordwise force and three moments for the oil tank).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flapinv.errors import DataFormatError

KINEMATIC_CHANNELS: tuple[str, str, str] = ("stroke", "elevation", "pitch")
KINEMATIC_SYMBOLS: tuple[str, str, str] = ("φ", "θ", "ψ")
KINEMATIC_UNITS: tuple[str, str, str] = ("rad", "rad", "rad")


@dataclass
class Event:
    """One recording: ``forces`` [T, M_F] and ``kinematics`` [T, 3] (φ, θ, ψ in rad), float32.

    ``params`` holds the simulator parameters that generated the event (empty for
    recordings); values must be JSON-serialisable.
    """

    forces: np.ndarray
    kinematics: np.ndarray
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.forces = np.ascontiguousarray(self.forces, dtype=np.float32)
        self.kinematics = np.ascontiguousarray(self.kinematics, dtype=np.float32)

    @property
    def n_samples(self) -> int:
        return int(self.forces.shape[0])


@dataclass
class Dataset:
    """A named list of events with the metadata needed to use them without guessing.

    ``fs`` is the sampling rate in Hz; ``force_channels``/``force_units`` name the force
    columns; ``provenance`` says where the data came from (source, citation, hashes).
    """

    name: str
    fs: float
    force_channels: list[str]
    force_units: list[str]
    events: list[Event]
    provenance: dict[str, Any] = field(default_factory=dict)
    kinematic_channels: list[str] = field(default_factory=lambda: list(KINEMATIC_CHANNELS))
    kinematic_units: list[str] = field(default_factory=lambda: list(KINEMATIC_UNITS))

    def __post_init__(self) -> None:
        self.validate()

    def __len__(self) -> int:
        return len(self.events)

    @property
    def n_force_channels(self) -> int:
        return len(self.force_channels)

    @property
    def lengths(self) -> np.ndarray:
        return np.array([e.n_samples for e in self.events], dtype=np.int64)

    def metadata(self) -> dict[str, Any]:
        """All metadata except the arrays and per-event parameters (JSON-serialisable)."""
        return {
            "name": self.name,
            "fs": float(self.fs),
            "force_channels": list(self.force_channels),
            "force_units": list(self.force_units),
            "kinematic_channels": list(self.kinematic_channels),
            "kinematic_units": list(self.kinematic_units),
            "provenance": self.provenance,
        }

    def subset(self, indices: list[int] | np.ndarray) -> "Dataset":
        """A dataset holding the events at ``indices`` (same metadata)."""
        return dataclasses.replace(self, events=[self.events[int(i)] for i in indices])

    def validate(self, source: str | None = None) -> None:
        """Raise :class:`DataFormatError` naming ``source`` if any event is malformed."""
        where = source or f"dataset '{self.name}'"
        if not (np.isfinite(self.fs) and self.fs > 0):
            raise DataFormatError(f"{where}: sampling rate fs={self.fs!r} must be a positive number")
        if len(self.force_channels) != len(self.force_units):
            raise DataFormatError(
                f"{where}: {len(self.force_channels)} force channel names but "
                f"{len(self.force_units)} units; give one unit per channel"
            )
        if not self.events:
            raise DataFormatError(f"{where}: no events; a dataset needs at least one event")
        m = len(self.force_channels)
        for i, ev in enumerate(self.events):
            f, k = ev.forces, ev.kinematics
            if f.ndim != 2 or f.shape[1] != m:
                raise DataFormatError(
                    f"{where}: event {i} forces have shape {tuple(f.shape)}, expected [T, {m}]"
                )
            if k.ndim != 2 or k.shape[1] != 3:
                raise DataFormatError(
                    f"{where}: event {i} kinematics have shape {tuple(k.shape)}, expected [T, 3] "
                    "(stroke, elevation, pitch)"
                )
            if f.shape[0] != k.shape[0]:
                raise DataFormatError(
                    f"{where}: event {i} has {f.shape[0]} force samples but {k.shape[0]} "
                    "kinematic samples; both streams must have the same length"
                )
            if f.shape[0] == 0:
                raise DataFormatError(f"{where}: event {i} is empty")
            if not np.isfinite(f).all():
                raise DataFormatError(f"{where}: event {i} forces contain NaN or Inf; clean or drop them")
            if not np.isfinite(k).all():
                raise DataFormatError(
                    f"{where}: event {i} kinematics contain NaN or Inf; clean or drop them"
                )
