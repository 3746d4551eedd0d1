"""Training configuration: one flat dataclass with the paper's hyperparameter names.

Configs are TOML files (``configs/*.toml``). Top-level keys are :class:`TrainConfig`
fields (``dataset`` is required, the rest default to the paper's values); ``[model_args]``
holds the model's own arguments (validated by the model registry); ``[presets.<name>]``
tables override top-level fields, e.g. ``quick`` with a window stride and fewer epochs so a
run fits in minutes on two CPU cores.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flapinv import schema
from flapinv.errors import FlapinvError

CRITERIA = ("L1Loss", "MSELoss", "HuberLoss")
OPTIMIZERS = ("Adam", "AdamW", "SGD")
NORM_METHODS = ("zscore", "minmax", "identity")
SPLIT_SCHEMES = ("random", "ordered", "published")
REGULARIZERS = ("none", "l2")
LR_SCHEDULES = ("constant", "cosine")
RECURRENCES = ("fast", "reference")
REQUIRED_KEYS = ("dataset",)  # an empty file would otherwise start a full paper-default run
MAX_SEED = 2**32 - 1
_FLOAT_MAX = sys.float_info.max
_NEEDS = (
    'a config needs at least dataset = "NAME" (a default dataset or a file), usually also model_name and [model_args]'
)


@dataclass
class TrainConfig:
    """Everything that determines a training run (paper appendix names where they exist).

    ``regularization_factor`` multiplies the regularizer named by ``regularizer``:
    ``"l2"`` is the mean squared weight over all parameters, ``"none"`` adds nothing (the
    official code's factor of 10 multiplied a zero function, so 0 reproduces it).
    ``stride`` thins the windows: each training epoch draws a fresh seeded 1/``stride``
    share of all windows (so a short run still sees every part of every event), and
    validation uses every ``stride``-th window; ``eval_stride`` sets the grid for the
    final evaluation (1 = every window, as the paper). ``augment_offset`` / ``augment_ramp``
    (sensor units, 0 = off) add load-cell offsets and drift ramps to the training windows
    (:mod:`flapinv.train.augment`), as do ``augment_noise`` (white sensor noise, standard
    deviation in sensor units) and ``augment_gain`` (a per-channel gain error drawn from
    1 ± ``augment_gain``).

    Recipe options (all off by default, the paper's recipe): ``lr_schedule`` "cosine" decays the
    learning rate per batch to zero at the last epoch after a linear warm-up of
    ``warmup_epochs``; ``weight_decay`` is the optimizer's (decoupled with AdamW);
    ``grad_clip_norm`` clips the global gradient norm; ``ema_decay`` keeps an exponential moving
    average of the weights, which is what validation, early stopping and the saved model use.

    ``recurrence`` picks how training steps run a model's GRU encoder: "reference" (the default) is
    ``torch.nn.GRU`` itself; "fast" is :mod:`flapinv.models.fast_gru`, the same equations with a
    hand-written backward pass. Both give the same model up to float rounding, not bit for bit, so the
    default stays the one every committed result was trained with; evaluation and export always use
    ``nn.GRU``.

    ``elevation_loss_weight`` / ``pitch_loss_weight`` weigh the elevation θ and pitch ψ errors
    against the stroke φ's (weight 1) in the loss: the controller flies only the stroke, so a small
    model can spend its capacity there (1 and 1: the paper's unweighted loss).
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
    augment_offset: float = 0.0
    augment_ramp: float = 0.0
    augment_noise: float = 0.0
    augment_gain: float = 0.0
    lr_schedule: str = "constant"
    warmup_epochs: float = 0.0
    weight_decay: float = 0.0
    grad_clip_norm: float = 0.0
    ema_decay: float = 0.0
    recurrence: str = "reference"
    elevation_loss_weight: float = 1.0
    pitch_loss_weight: float = 1.0

    def validate(self, source: str = "config") -> None:
        """Raise :class:`FlapinvError` naming the field for any wrong-typed or out-of-range value."""
        hints = typing.get_type_hints(TrainConfig)
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not _type_ok(value, hints[f.name]):
                raise FlapinvError(
                    f"{source}: {f.name} = {value!r} has type {type(value).__name__}, "
                    f"expected {_type_name(hints[f.name])}; fix the value"
                )
            if isinstance(value, float) and not math.isfinite(value):
                raise FlapinvError(f"{source}: {f.name} = {value} must be a finite number; fix the value")
        choices = {
            "criterion_name": CRITERIA,
            "optimizer_name": OPTIMIZERS,
            "features_norm_method": NORM_METHODS,
            "targets_norm_method": NORM_METHODS,
            "split_scheme": SPLIT_SCHEMES,
            "regularizer": REGULARIZERS,
            "lr_schedule": LR_SCHEDULES,
            "recurrence": RECURRENCES,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise FlapinvError(f"{source}: {name} = {getattr(self, name)!r}; choose one of {', '.join(allowed)}")
        for name in ("dataset", "model_name"):
            if not getattr(self, name).strip():
                raise FlapinvError(f"{source}: {name} is empty; set it (e.g. {name} = {getattr(TrainConfig, name)!r})")
        for name in ("feature_win", "target_win", "stride", "eval_stride", "batch_size", "n_epochs", "patience"):
            if getattr(self, name) < 1:
                raise FlapinvError(f"{source}: {name} = {getattr(self, name)} must be at least 1")
        if self.intersect < 0:
            raise FlapinvError(f"{source}: intersect = {self.intersect} must be >= 0")
        for name in ("seed", "data_seed"):
            if not 0 <= getattr(self, name) <= MAX_SEED:
                raise FlapinvError(f"{source}: {name} = {getattr(self, name)} must be between 0 and {MAX_SEED}")
        if not self.learning_rate > 0:
            raise FlapinvError(f"{source}: learning_rate = {self.learning_rate} must be > 0")
        for name in (
            "regularization_factor",
            "patience_tolerance",
            "augment_offset",
            "augment_ramp",
            "augment_noise",
            "augment_gain",
            "warmup_epochs",
            "weight_decay",
            "grad_clip_norm",
            "elevation_loss_weight",
            "pitch_loss_weight",
        ):
            if getattr(self, name) < 0:
                raise FlapinvError(f"{source}: {name} = {getattr(self, name)} must be >= 0")
        if not 0 <= self.ema_decay < 1:
            raise FlapinvError(f"{source}: ema_decay = {self.ema_decay} must be in [0, 1) (0 = off)")
        if self.augment_gain >= 1:
            raise FlapinvError(f"{source}: augment_gain = {self.augment_gain} must be below 1 (a relative gain error)")
        if self.warmup_epochs > self.n_epochs:
            raise FlapinvError(
                f"{source}: warmup_epochs = {self.warmup_epochs:g} is longer than n_epochs = "
                f"{self.n_epochs}; shorten the warm-up"
            )
        for name in ("train_percent", "val_percent"):
            if not 0 < getattr(self, name) < 1:
                raise FlapinvError(f"{source}: {name} = {getattr(self, name)} must be between 0 and 1 (exclusive)")
        if self.split_scheme != "published" and self.train_percent + self.val_percent >= 1:
            raise FlapinvError(
                f"{source}: train_percent + val_percent = {self.train_percent + self.val_percent:g} "
                "leaves no test events; keep the sum below 1"
            )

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


def _type_name(annotation: Any) -> str:
    return "table" if typing.get_origin(annotation) is dict else getattr(annotation, "__name__", str(annotation))


def _table(value: Any, where: str, source: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise FlapinvError(f"{source}: {where} = {value!r} must be a table ([{where}])")
    return value


def _check_keys(raw: dict[str, Any], where: str, source: str) -> None:
    """Unknown keys and wrong types of the :class:`TrainConfig` fields in ``raw``."""
    hints = typing.get_type_hints(TrainConfig)
    for key, value in raw.items():
        if key not in hints:
            raise FlapinvError(f"{source}: unknown key '{where}{key}'; allowed keys: {', '.join(sorted(hints))}")
        if not _type_ok(value, hints[key]):
            raise FlapinvError(
                f"{source}: '{where}{key}' = {value!r} has type {type(value).__name__}, "
                f"expected {_type_name(hints[key])}; fix the value"
            )


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` laid on top, table by table: a preset's ``[model_args.decimation]``
    that sets one key keeps the config's other decimation keys."""
    out = dict(base)
    for key, value in over.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def config_from_dict(
    raw: dict[str, Any], source: str = "config", preset: str | None = None, required: tuple[str, ...] = ()
) -> TrainConfig:
    """Build and validate a :class:`TrainConfig`; unknown keys, wrong types, malformed
    ``[presets]`` and missing ``required`` keys are errors."""
    if not isinstance(raw, dict):
        raise FlapinvError(f"{source}: a config must be a table of settings, not {type(raw).__name__}")
    raw = dict(raw)
    presets = _table(raw.pop("presets", {}), "presets", source)
    for name, table in presets.items():
        table = _table(table, f"presets.{name}", source)
        _table(table.get("model_args", {}), f"presets.{name}.model_args", source)
        _check_keys(table, f"presets.{name}.", source)
    _check_keys(raw, "", source)
    if preset is not None:
        if preset not in presets:
            available = ", ".join(sorted(presets)) or "none"
            raise FlapinvError(
                f"{source}: no preset '{preset}' (available: {available}); "
                "name one of them or add a [presets.NAME] table"
            )
        overrides = dict(presets[preset])
        model_over = overrides.pop("model_args", {})
        raw.update(overrides)
        raw["model_args"] = _merged(raw.get("model_args", {}), model_over)
    missing = [k for k in required if k not in raw]
    if missing:
        raise FlapinvError(f"{source}: missing {', '.join(missing)}; {_NEEDS} (see configs/*.toml)")
    hints = typing.get_type_hints(TrainConfig)
    for key, value in raw.items():
        if hints[key] is float and not -_FLOAT_MAX <= value <= _FLOAT_MAX:
            raise FlapinvError(f"{source}: {key} = {value} must be a finite number")
    fields: dict[str, Any] = {k: (float(v) if hints[k] is float else v) for k, v in raw.items()}
    cfg = TrainConfig(**fields)
    cfg.validate(source)
    return cfg


def read_toml(path: str | Path) -> dict[str, Any]:
    """The raw tables of a TOML config; a missing, unreadable or malformed file is a one-line error
    (:func:`flapinv.schema.read_toml`)."""
    raw = schema.read_toml(path, "config", "pass a UTF-8 TOML config file (configs/*.toml are examples)")
    if not raw:
        raise FlapinvError(f"{path}: config file is empty; {_NEEDS} (see configs/*.toml)")
    return raw


def load_config(path: str | Path, preset: str | None = None) -> TrainConfig:
    """Read a TOML config (optionally applying ``[presets.<preset>]``)."""
    return config_from_dict(read_toml(path), source=str(path), preset=preset, required=REQUIRED_KEYS)
