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


def check_event_shapes(
    forces: np.ndarray,
    kinematics: np.ndarray,
    n_channels: int,
    where: str,
    *,
    kin_where: str | None = None,
    what: str = "",
    rows: str = "T",
    force_note: str = "",
    kin_note: str = "(stroke, elevation, pitch)",
    hint: str = "",
) -> None:
    """Forces [rows, n_channels] and kinematics [rows, 3] of one common, non-zero length.

    Otherwise a one-line :class:`DataFormatError` naming ``where`` (``kin_where`` for the
    kinematics, when they come from another file), ``what`` (e.g. ``"event 3"``) and the layout
    expected; ``hint`` (how to fix it) is appended.
    """
    kin_where = kin_where or where
    subject = f"{what} " if what else ""
    tail = f"; {hint}" if hint else ""
    if forces.ndim != 2 or forces.shape[1] != n_channels:
        note = f" {force_note}" if force_note else ""
        raise DataFormatError(
            f"{where}: {subject}forces have shape {tuple(forces.shape)}, expected [{rows}, {n_channels}]{note}{tail}"
        )
    if kinematics.ndim != 2 or kinematics.shape[1] != 3:
        note = f" {kin_note}" if kin_note else ""
        raise DataFormatError(
            f"{kin_where}: {subject}kinematics have shape {tuple(kinematics.shape)}, expected [{rows}, 3]{note}{tail}"
        )
    if forces.shape[0] != kinematics.shape[0]:
        other = f" in {kin_where}" if kin_where != where else ""
        raise DataFormatError(
            f"{where}: {subject}has {forces.shape[0]} force samples but {kinematics.shape[0]} "
            f"kinematic samples{other}; both streams must have the same length{tail}"
        )
    if forces.shape[0] == 0:
        raise DataFormatError(f"{where}: {subject or 'data '}is empty{tail or '; drop it'}")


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

    def subset(self, indices: list[int] | np.ndarray) -> Dataset:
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
            check_event_shapes(f, k, m, where, what=f"event {i}")
            if not np.isfinite(f).all():
                raise DataFormatError(f"{where}: event {i} forces contain NaN or Inf; clean or drop them")
            if not np.isfinite(k).all():
                raise DataFormatError(f"{where}: event {i} kinematics contain NaN or Inf; clean or drop them")
