"""Per-channel normalizers (``zscore``, ``minmax``, ``identity``), fitted on training events only.

``global_normalizer=True`` (the official default): statistics per channel over all samples
of the training events concatenated ([ΣT_i, C]); z-score uses the unbiased std (ddof=1) as
the official code. A channel whose std/range is at most :data:`EPS` (constant in the
training data) gets scale 1, so it is only shifted, instead of dividing by ~0.

``global_normalizer=False``: each event is normalized by its *own* statistics when it is
transformed, so nothing is fitted. That is valid for input forces only: a target
normalized this way would need the statistics of the unknown test targets, so asking for
a per-event target normalizer raises :class:`FlapinvError`.

Statistics are float64; transformed arrays are float32. A fitted normalizer is saved as
JSON (``to_json``/``save``) and restored exactly (``from_json``/``load``).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flapinv.atomic import write_text_atomic
from flapinv.errors import FlapinvError

EPS = 1e-8
KINDS: tuple[str, ...] = ("zscore", "minmax", "identity")
FORMAT_VERSION = 1
_JSON_KEYS: tuple[str, ...] = (
    "kind",
    "global_normalizer",
    "n_channels",
    "shift",
    "scale",
    "format_version",
)

Arrays = np.ndarray | Sequence[np.ndarray]


def _finite_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _stats(kind: str, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(shift, scale) per channel of samples ``x`` [S, C] such that y = (x − shift) / scale."""
    c = x.shape[1]
    if kind == "identity":
        return np.zeros(c), np.ones(c)
    if kind == "zscore":
        if x.shape[0] < 2:
            raise FlapinvError("zscore needs at least 2 samples per channel to estimate a std")
        shift, spread = x.mean(axis=0), x.std(axis=0, ddof=1)
    else:
        shift, spread = x.min(axis=0), x.max(axis=0) - x.min(axis=0)
    return shift, np.where(spread > EPS, spread, 1.0)


class Normalizer:
    """y = (x − shift) / scale per channel (last axis); see the module docstring."""

    def __init__(self, kind: str = "zscore", global_normalizer: bool = True) -> None:
        if kind not in KINDS:
            raise FlapinvError(f"normalizer {kind!r} is unknown; use one of {', '.join(KINDS)}")
        self.kind = kind
        self.global_normalizer = bool(global_normalizer)
        self.n_channels: int | None = None
        self.shift: np.ndarray | None = None
        self.scale: np.ndarray | None = None

    @property
    def per_event(self) -> bool:
        """True when each event is normalized by its own statistics (nothing to fit)."""
        return not self.global_normalizer and self.kind != "identity"

    @property
    def fitted(self) -> bool:
        return self.n_channels is not None

    @staticmethod
    def _as_list(events: Arrays) -> tuple[list[np.ndarray], bool]:
        if isinstance(events, np.ndarray):
            return [events], True
        return [np.asarray(e) for e in events], False

    def _check_channels(self, arrays: list[np.ndarray]) -> None:
        for a in arrays:
            if a.ndim < 1 or a.shape[-1] != self.n_channels:
                raise FlapinvError(
                    f"{self.kind} normalizer was fitted on {self.n_channels} channels but got an "
                    f"array of shape {tuple(a.shape)}"
                )

    def fit(self, events: Arrays) -> Normalizer:
        """Fit on training events (list of [T_i, C] or one [..., C] array); returns self."""
        arrays, _ = self._as_list(events)
        if not arrays:
            raise FlapinvError("cannot fit a normalizer on zero events")
        widths = {a.shape[-1] if a.ndim >= 1 else None for a in arrays}
        width = next(iter(widths)) if len(widths) == 1 else None
        if width is None:
            raise FlapinvError(f"events to fit have inconsistent channel counts {sorted(map(str, widths))}")
        self.n_channels = int(width)
        if self.per_event:
            self.shift = self.scale = None
            return self
        samples = np.concatenate([a.reshape(-1, self.n_channels) for a in arrays], axis=0)
        samples = samples.astype(np.float64, copy=False)
        if not np.isfinite(samples).all():
            raise FlapinvError("training data contain NaN or Inf; clean them before fitting")
        self.shift, self.scale = _stats(self.kind, samples)
        return self

    def _require_fitted(self) -> None:
        if not self.fitted:
            raise FlapinvError(f"{self.kind} normalizer is not fitted; call fit() on training events")

    def _global_stats(self) -> tuple[np.ndarray, np.ndarray]:
        """The fitted (shift, scale) of a global normalizer."""
        if self.shift is None or self.scale is None:
            raise FlapinvError(f"{self.kind} normalizer has no global statistics; fit it with global_normalizer=True")
        return self.shift, self.scale

    def transform(self, events: Arrays) -> Any:
        """Normalize; returns a list for a list input, an array for an array input (float32)."""
        self._require_fitted()
        arrays, single = self._as_list(events)
        self._check_channels(arrays)
        if self.per_event:
            out = []
            for a in arrays:
                if a.ndim != 2:
                    raise FlapinvError(f"per-event normalization needs events shaped [T, C], got {tuple(a.shape)}")
                shift, scale = _stats(self.kind, a.astype(np.float64))
                out.append(((a - shift) / scale).astype(np.float32))
        else:
            shift, scale = self._global_stats()
            out = [((a.astype(np.float64) - shift) / scale).astype(np.float32) for a in arrays]
        return out[0] if single else out

    def inverse_transform(self, events: Arrays) -> Any:
        """Undo :meth:`transform` (global normalizers only)."""
        self._require_fitted()
        if self.per_event:
            raise FlapinvError(
                "a per-event normalizer cannot be inverted (its statistics belong to each event); "
                "use global_normalizer=True"
            )
        arrays, single = self._as_list(events)
        self._check_channels(arrays)
        shift, scale = self._global_stats()
        out = [(a.astype(np.float64) * scale + shift).astype(np.float32) for a in arrays]
        return out[0] if single else out

    def fit_transform(self, events: Arrays) -> Any:
        return self.fit(events).transform(events)

    def to_json(self) -> dict[str, Any]:
        """A JSON-serialisable dict that :meth:`from_json` restores exactly."""
        self._require_fitted()
        return {
            "kind": self.kind,
            "global_normalizer": self.global_normalizer,
            "n_channels": self.n_channels,
            "shift": None if self.shift is None else [float(v) for v in self.shift],
            "scale": None if self.scale is None else [float(v) for v in self.scale],
            "format_version": FORMAT_VERSION,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any] | str, source: str = "normalizer JSON") -> Normalizer:
        """Rebuild from :meth:`to_json` output (dict or JSON text); validates keys and shapes."""
        if isinstance(data, str):
            try:
                data = json.loads(data)
            except json.JSONDecodeError as exc:
                raise FlapinvError(f"{source}: not valid JSON ({exc}); re-save the normalizer") from None
        if not isinstance(data, dict):
            raise FlapinvError(f"{source}: expected a JSON object; re-save the normalizer")
        missing = [k for k in _JSON_KEYS if k not in data]
        if missing:
            raise FlapinvError(f"{source}: missing {', '.join(missing)}; re-save the normalizer")
        if data["format_version"] != FORMAT_VERSION:
            raise FlapinvError(
                f"{source}: format_version {data['format_version']!r} is not supported "
                f"(expected {FORMAT_VERSION}); re-save the normalizer"
            )
        if data["kind"] not in KINDS:
            raise FlapinvError(f"{source}: unknown kind {data['kind']!r}; expected one of {', '.join(KINDS)}")
        if not isinstance(data["global_normalizer"], bool):
            raise FlapinvError(f"{source}: global_normalizer must be true or false")
        c = data["n_channels"]
        if isinstance(c, bool) or not isinstance(c, int) or c < 1:
            raise FlapinvError(f"{source}: n_channels={c!r} must be a positive integer")
        norm = cls(data["kind"], data["global_normalizer"])
        norm.n_channels = c
        if norm.per_event:
            return norm
        vectors = []
        for key in ("shift", "scale"):
            v = data[key]
            if not isinstance(v, list) or len(v) != c or not all(_finite_number(x) for x in v):
                raise FlapinvError(f"{source}: '{key}' must be a list of {c} finite numbers")
            vectors.append(np.array(v, dtype=np.float64))
        if not (vectors[1] > 0).all():
            raise FlapinvError(f"{source}: 'scale' must be positive")
        norm.shift, norm.scale = vectors
        return norm

    def save(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_json` to ``path`` atomically."""
        write_text_atomic(path, json.dumps(self.to_json(), indent=2, sort_keys=True) + "\n")
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Normalizer:
        """Read a normalizer saved by :meth:`save`; one-line errors name the file."""
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise FlapinvError(f"{p}: cannot read normalizer ({exc.__class__.__name__}); check the path") from None
        return cls.from_json(text, source=str(p))


ROLES: tuple[str, ...] = ("features", "targets")


def make_normalizer(kind: str = "zscore", global_normalizer: bool = True, role: str = "features") -> Normalizer:
    """A normalizer for the input ``"features"`` or the ``"targets"``; rejects per-event targets."""
    if role not in ROLES:
        raise FlapinvError(f"normalizer role {role!r} is unknown; use 'features' or 'targets'")
    norm = Normalizer(kind, global_normalizer)
    if role == "targets" and norm.per_event:
        raise FlapinvError(
            f"per-event ({kind}, global_normalizer=False) normalization of targets would need the "
            "statistics of the unknown test targets; use global_normalizer=True or 'identity'"
        )
    return norm


def normalizer_from_json(data: dict[str, Any] | str, source: str = "normalizer JSON") -> Normalizer:
    """Rebuild a normalizer from :meth:`Normalizer.to_json` output (see :meth:`Normalizer.from_json`)."""
    return Normalizer.from_json(data, source=source)


def zscore(global_normalizer: bool = True) -> Normalizer:
    """Per-channel (x − mean) / std (unbiased)."""
    return Normalizer("zscore", global_normalizer)


def minmax(global_normalizer: bool = True) -> Normalizer:
    """Per-channel (x − min) / (max − min), mapping the fitted range onto [0, 1]."""
    return Normalizer("minmax", global_normalizer)


def identity(global_normalizer: bool = True) -> Normalizer:
    """No change (kinematic targets stay in radians, as in the paper)."""
    return Normalizer("identity", global_normalizer)
