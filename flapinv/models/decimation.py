"""Decimating front end: anti-aliasing low-pass and downsampling of the raw force stream.

Why: the inverse model needs a window that spans a wingbeat (0.1 s on bench-air), not 512
samples at 5 kHz; the forces carry little above a few hundred Hz and the ASL's bin spacing
is 1/(window duration) whatever the rate. Filtering and keeping every D-th sample gives the
same duration with D× fewer recurrent steps — the cost that decides whether a model fits a
flight controller.

The filter is a fixed linear-phase FIR (windowed sinc, :func:`design_lowpass`), part of the
model: it is trained with it (not trained itself), exported to ONNX as a strided Conv, and
run by the C kernel as a streaming filter that touches each raw sample once
(``docs/decimation.md``).

Window arithmetic: a raw window of ``feature_win`` samples gives ``model_win`` =
(feature_win − taps)/D + 1 outputs of a *valid* convolution with stride D, so
feature_win − taps must be a multiple of D (``taps = 0`` picks the shortest such length
≥ max(8·D, 32)). Because the filter is symmetric the outputs do not depend on the row order of the
window: with ``reverse_input`` row 0 of the output is still the newest decimated sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy import signal
from torch import Tensor, nn
from torch.nn import functional as F

from flapinv.errors import FlapinvError

WINDOWS = ("hamming", "blackman", "hann")
MIN_TAPS_PER_FACTOR = 8
MIN_TAPS = 32


@dataclass
class DecimationConfig:
    """``[model_args.decimation]``: ``factor`` D (1 = off), FIR ``taps`` (0 = auto), ``cutoff``.

    ``cutoff`` is the filter's −6 dB frequency as a fraction of the decimated Nyquist
    fs/(2D); ``window`` the design window of the windowed-sinc FIR. ``remove_mean`` subtracts
    each channel's mean over the decimated window: the model then reads the force waveform, not
    its level, so a load cell's tare residual or drift (constant over a window) moves nothing.
    """

    factor: int = 1
    taps: int = 0
    cutoff: float = 0.6
    window: str = "hamming"
    remove_mean: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.factor, int) and self.factor >= 1):
            raise FlapinvError(f"model_args.decimation.factor: {self.factor!r} must be an integer >= 1")
        if not (isinstance(self.taps, int) and self.taps >= 0):
            raise FlapinvError(f"model_args.decimation.taps: {self.taps!r} must be 0 (auto) or a positive integer")
        if not (math.isfinite(self.cutoff) and 0.0 < self.cutoff <= 1.0):
            raise FlapinvError(
                f"model_args.decimation.cutoff: {self.cutoff!r} must be in (0, 1] "
                "(a fraction of the decimated Nyquist frequency)"
            )
        if not isinstance(self.remove_mean, bool):
            raise FlapinvError(f"model_args.decimation.remove_mean: {self.remove_mean!r} must be true or false")
        if self.remove_mean and self.factor < 2:
            raise FlapinvError(
                "model_args.decimation.remove_mean needs the decimating front end (factor >= 2), which removes it"
            )
        if self.window not in WINDOWS:
            raise FlapinvError(f"model_args.decimation.window: {self.window!r}; choose one of {', '.join(WINDOWS)}")

    @property
    def enabled(self) -> bool:
        return self.factor > 1


def resolve_taps(config: DecimationConfig, feature_win: int) -> int:
    """The FIR length for a raw window of ``feature_win`` samples (checks the exact fit)."""
    d = config.factor
    if config.taps:
        taps = config.taps
        if taps > feature_win:
            raise FlapinvError(
                f"model_args.decimation.taps = {taps} is longer than feature_win = {feature_win}; "
                "use fewer taps or 0 (auto)"
            )
        if (feature_win - taps) % d:
            lo = feature_win - ((feature_win - taps) // d) * d
            raise FlapinvError(
                f"model_args.decimation.taps = {taps} with feature_win = {feature_win} and factor {d}: "
                f"feature_win - taps must be a non-negative multiple of {d}; use taps = {lo} or 0 (auto)"
            )
        return taps
    shortest = max(MIN_TAPS_PER_FACTOR * d, MIN_TAPS)
    taps = shortest + (feature_win - shortest) % d
    if taps > feature_win:
        raise FlapinvError(
            f"feature_win = {feature_win} is shorter than the {taps}-tap anti-aliasing filter of "
            f"decimation factor {d}; raise feature_win or lower model_args.decimation.factor"
        )
    return taps


def model_window(config: DecimationConfig, feature_win: int) -> int:
    """Steps the model sees after decimation for a raw window of ``feature_win`` samples."""
    if not config.enabled:
        return feature_win
    return (feature_win - resolve_taps(config, feature_win)) // config.factor + 1


def design_lowpass(taps: int, factor: int, cutoff: float, window: str = "hamming") -> np.ndarray:
    """Linear-phase low-pass FIR (float32, exactly symmetric, unit DC gain in float64).

    The −6 dB point is ``cutoff`` × the decimated Nyquist 1/(2·factor) (in units of fs).
    """
    h = signal.firwin(taps, cutoff / factor, window=window, pass_zero="lowpass", scale=True)
    h = 0.5 * (h + h[::-1])
    h32 = (h / h.sum()).astype(np.float32)
    return np.ascontiguousarray(0.5 * (h32 + h32[::-1]), dtype=np.float32)


def gain_db(h: np.ndarray, freqs_hz: np.ndarray, fs: float) -> np.ndarray:
    """The filter's magnitude response in dB at ``freqs_hz`` for sampling rate ``fs``."""
    _, resp = signal.freqz(np.asarray(h, dtype=np.float64), worN=np.asarray(freqs_hz, dtype=np.float64), fs=fs)
    return 20.0 * np.log10(np.maximum(np.abs(resp), 1e-300))


class DecimatingFrontEnd(nn.Module):
    """[B, feature_win, F] → [B, model_win, F]: depthwise FIR, stride ``factor``, valid part only,
    then (``remove_mean``) each channel's window mean subtracted."""

    fir: Tensor  # buffers: the low-pass taps and the depthwise conv weight made from them
    kernel: Tensor

    def __init__(self, config: DecimationConfig, n_features: int, feature_win: int, fs: float) -> None:
        super().__init__()
        self.config = config
        self.factor = config.factor
        self.n_features = n_features
        self.feature_win = feature_win
        self.taps = resolve_taps(config, feature_win)
        self.model_win = (feature_win - self.taps) // self.factor + 1
        self.fs_in = float(fs)
        self.fs_out = float(fs) / self.factor
        h = design_lowpass(self.taps, self.factor, config.cutoff, config.window)
        self.register_buffer("fir", torch.from_numpy(h), persistent=False)
        # the depthwise conv weight, precomputed so the exported graph is one constant Conv
        self.register_buffer("kernel", self.fir.flip(0).expand(n_features, 1, self.taps).clone(), persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        y = F.conv1d(x.transpose(1, 2), self.kernel, stride=self.factor, groups=self.n_features).transpose(1, 2)
        if self.config.remove_mean:
            y = y - y.mean(dim=1, keepdim=True)
        return y


class DecimatedModel(nn.Module):
    """A window model behind a :class:`DecimatingFrontEnd`; the inner model runs at fs/D."""

    def __init__(self, frontend: DecimatingFrontEnd, model: nn.Module) -> None:
        super().__init__()
        self.frontend = frontend
        self.model = model
        self.feature_win = frontend.feature_win
        self.n_features = frontend.n_features
        self.target_win = getattr(model, "target_win", 1)

    def forward(self, x: Tensor) -> Tensor:
        if x.dim() != 3 or x.shape[1] != self.feature_win or x.shape[2] != self.n_features:
            raise FlapinvError(
                f"decimated model input: expected [B, {self.feature_win}, {self.n_features}], got {list(x.shape)}"
            )
        return self.model(self.frontend(x))


def unwrap(model: nn.Module) -> tuple[DecimatingFrontEnd | None, nn.Module]:
    """(front end or None, the model behind it)."""
    if isinstance(model, DecimatedModel):
        return model.frontend, model.model
    return None, model
