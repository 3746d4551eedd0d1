"""Model registry: build a model by name from a plain ``model_args`` dict, validated against its config.

Every registered model is ``(ConfigDataclass, ModelClass)`` with the constructor
``ModelClass(config, n_features, feature_win, target_win, fs)``, so run configs stay JSON.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, Literal, Union

from torch import nn

from flapinv.errors import FlapinvError
from flapinv.models.asl import AdaptiveSpectrumLayer
from flapinv.models.baselines import BASELINE_REGISTRY
from flapinv.models.decimation import DecimatedModel, DecimatingFrontEnd, DecimationConfig
from flapinv.models.seq2seq import Seq2Seq, Seq2SeqConfig

MODEL_REGISTRY: dict[str, tuple[type, type[nn.Module]]] = {
    "seq2seq": (Seq2SeqConfig, Seq2Seq),
}
MODEL_REGISTRY.update(BASELINE_REGISTRY)


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        return " | ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "null"
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Return ``value`` checked against type hint ``tp`` (int → float allowed); raise otherwise."""
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        for option in typing.get_args(tp):
            try:
                return _coerce(value, option, where)
            except FlapinvError:
                continue
    elif origin is Literal:
        if value in typing.get_args(tp) and isinstance(value, str):
            return value
    elif tp is type(None):
        if value is None:
            return None
    elif isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if isinstance(value, dict):
            return model_config_from_dict(tp, value, where)
    elif tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    else:
        raise FlapinvError(f"{where}: field type {tp!r} is not supported by the config validator")
    raise FlapinvError(f"{where}: expected {_type_name(tp)}, got {type(value).__name__} {value!r}")


def model_config_from_dict(config_cls: type, args: dict[str, Any], where: str = "model_args") -> Any:
    """Build dataclass ``config_cls`` from ``args``, rejecting unknown keys and wrong types.

    Nested dataclass fields accept dicts. Errors are one-line ``FlapinvError``s naming the
    key and the allowed keys (or the expected type).
    """
    if not isinstance(args, dict):
        raise FlapinvError(f"{where}: expected a mapping of options, got {type(args).__name__}")
    hints = typing.get_type_hints(config_cls)
    allowed = [f.name for f in dataclasses.fields(config_cls)]
    kwargs: dict[str, Any] = {}
    for key, value in args.items():
        if key not in allowed:
            raise FlapinvError(f"{where}: unknown key {key!r}; allowed: {', '.join(allowed)}")
        kwargs[key] = _coerce(value, hints[key], f"{where}.{key}")
    return config_cls(**kwargs)


def build_model(
    name: str,
    model_args: dict[str, Any] | None,
    n_features: int,
    feature_win: int,
    target_win: int,
    fs: float,
) -> nn.Module:
    """Instantiate registered model ``name`` for windows [B, feature_win, n_features] at ``fs`` Hz.

    ``model_args.decimation`` (see :mod:`flapinv.models.decimation`) puts an anti-aliasing
    decimating front end before any model; the model itself then sees fs/D.
    """
    if name not in MODEL_REGISTRY:
        raise FlapinvError(f"model: unknown model {name!r}; available: {', '.join(sorted(MODEL_REGISTRY))}")
    config_cls, model_cls = MODEL_REGISTRY[name]
    args = dict(model_args or {})
    decimation = model_config_from_dict(DecimationConfig, args.pop("decimation", {}), where="model_args.decimation")
    config = model_config_from_dict(config_cls, args, where="model_args")
    if not decimation.enabled:
        return model_cls(config, n_features, feature_win, target_win, fs)
    if target_win != 1:
        raise FlapinvError(
            f"model_args.decimation.factor = {decimation.factor} needs target_win = 1 "
            f"(got {target_win}); the decoder's steps would be at the decimated rate"
        )
    frontend = DecimatingFrontEnd(decimation, n_features, feature_win, fs)
    inner = model_cls(config, n_features, frontend.model_win, target_win, frontend.fs_out)
    if decimation.remove_mean:
        for layer in inner.modules():
            if isinstance(layer, AdaptiveSpectrumLayer):
                layer.centred_input = True
    return DecimatedModel(frontend, inner)


def count_parameters(model: nn.Module, trainable_only: bool = True) -> int:
    """Number of (trainable) parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)
