"""Training configuration: one flat dataclass with the paper's hyperparameter names.

Configs are TOML files (``configs/*.toml``). Top-level keys are :class:`TrainConfig`
fields; ``[model_args]`` holds the model's own arguments (validated by the model
registry); ``[presets.<name>]`` tables override top-level fields, e.g. ``quick`` with a
window stride and fewer epochs so a run fits in minutes on two CPU cores.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flapinv.errors import FlapinvError

CRITERIA = ("L1Loss", "MSELoss", "HuberLoss")
OPTIMIZERS = ("Adam", "AdamW", "SGD")
NORM_METHODS = ("zscore", "minmax", "identity")
SPLIT_SCHEMES = ("random", "ordered", "published")
REGULARIZERS = ("none", "l2")


@dataclass
class TrainConfig:
    """Everything that determines a training run (paper appendix names where they exist).

    ``regularization_factor`` multiplies the regularizer named by ``regularizer``:
    ``"l2"`` is the mean squared weight over all parameters, ``"none"`` adds nothing (the
    official code's factor of 10 multiplied a zero function, so 0 reproduces it).
    ``stride`` thins the windows: each training epoch draws a fresh seeded 1/``stride``
    share of all windows (so a short run still sees every part of every event), and
    validation uses every ``stride``-th window; ``eval_stride`` sets the grid for the
    final evaluation (1 = every window, as the paper).
    """

    dataset: str = "bench-air"
    data_seed: int = 3407
    train_percent: float = 0.75
    val_percent: float = 0.1
    split_scheme: str = "random"
    feature_win: int = 512
    target_win: int = 1
    intersect: int = 1
    stride: int = 1
    eval_stride: int = 1
    reverse_input: bool = True
    batch_size: int = 512
    model_name: str = "seq2seq"
    model_args: dict[str, Any] = field(default_factory=dict)
    optimizer_name: str = "Adam"
    learning_rate: float = 1e-3
    criterion_name: str = "L1Loss"
    regularizer: str = "none"
    regularization_factor: float = 0.0
    patience: int = 10
    patience_tolerance: float = 0.005
    n_epochs: int = 30
    seed: int = 3407
    features_norm_method: str = "zscore"
    targets_norm_method: str = "identity"
    features_global_normalizer: bool = True
    targets_global_normalizer: bool = True

    def validate(self, source: str = "config") -> None:
        """Raise :class:`FlapinvError` naming the field for any out-of-range value."""
        choices = {
            "criterion_name": CRITERIA,
            "optimizer_name": OPTIMIZERS,
            "features_norm_method": NORM_METHODS,
            "targets_norm_method": NORM_METHODS,
            "split_scheme": SPLIT_SCHEMES,
            "regularizer": REGULARIZERS,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise FlapinvError(f"{source}: {name} = {getattr(self, name)!r}; choose one of {', '.join(allowed)}")
        for name in ("feature_win", "target_win", "stride", "eval_stride", "batch_size", "n_epochs", "patience"):
            if getattr(self, name) < 1:
                raise FlapinvError(f"{source}: {name} = {getattr(self, name)} must be at least 1")
        if self.intersect < 0:
            raise FlapinvError(f"{source}: intersect = {self.intersect} must be >= 0")
        for name in ("learning_rate",):
            if not getattr(self, name) > 0:
                raise FlapinvError(f"{source}: {name} = {getattr(self, name)} must be > 0")
        for name in ("regularization_factor", "patience_tolerance"):
            if getattr(self, name) < 0:
                raise FlapinvError(f"{source}: {name} = {getattr(self, name)} must be >= 0")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _type_ok(value: Any, annotation: Any) -> bool:
    origin = typing.get_origin(annotation)
    if origin is dict:
        return isinstance(value, dict)
    if annotation is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(value, a) for a in typing.get_args(annotation))
    return isinstance(value, annotation)


def config_from_dict(raw: dict[str, Any], source: str = "config", preset: str | None = None) -> TrainConfig:
    """Build and validate a :class:`TrainConfig`; unknown keys and wrong types are errors."""
    raw = dict(raw)
    presets = raw.pop("presets", {})
    if preset is not None:
        if preset not in presets:
            available = ", ".join(sorted(presets)) or "none"
            raise FlapinvError(f"{source}: no preset '{preset}' (available: {available})")
        overrides = dict(presets[preset])
        model_over = overrides.pop("model_args", {})
        raw.update(overrides)
        raw["model_args"] = {**raw.get("model_args", {}), **model_over}
    hints = typing.get_type_hints(TrainConfig)
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    for key, value in raw.items():
        if key not in known:
            raise FlapinvError(f"{source}: unknown key '{key}'; allowed keys: {', '.join(sorted(known))}")
        if not _type_ok(value, hints[key]):
            raise FlapinvError(
                f"{source}: '{key}' = {value!r} has type {type(value).__name__}, expected {getattr(hints[key], '__name__', hints[key])}"
            )
    cfg = TrainConfig(**{k: (float(v) if hints[k] is float else v) for k, v in raw.items()})
    cfg.validate(source)
    return cfg


def read_toml(path: str | Path) -> dict[str, Any]:
    """The raw tables of a TOML config; a missing or malformed file is a one-line error."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FlapinvError(f"{path}: config file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise FlapinvError(f"{path}: not valid TOML ({exc}); fix the syntax") from None


def load_config(path: str | Path, preset: str | None = None) -> TrainConfig:
    """Read a TOML config (optionally applying ``[presets.<preset>]``)."""
    return config_from_dict(read_toml(path), source=str(path), preset=preset)
