"""Adaptive Spectrum Layer (ASL), Algorithm 1 of Sharvit, Karl & Beatus (ICLR 2025).

The layer low-passes a window at ``freq_threshold`` and rescales every retained Fourier
bin of every channel by an input-conditioned gate weight. Shapes: input and output
[B, H, F] (batch, window length, channels); time is dim 1.

Differences from the official code (see ``docs/reference-implementation.md`` §8):
the sampling rate is a constructor argument (never a hard-coded 5000 Hz); the skip
connection of the paper is explicit (``skip``); ``per_freq_layer`` really has separate
weights per bin; ``complexify`` works with shared and per-bin projections; the
cross-spectral density is computed per sample from the spectra (no O(B²) conv1d); the
inverse FFT gets an explicit length so odd H works; phases of zero bins are defined
(cos 1, sin 0) with finite gradients.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from flapinv.errors import FlapinvError

PhaseEncoding = Literal["sincos", "angle"]
PHASE_ENCODINGS: tuple[str, ...] = ("sincos", "angle")

# |X|² at or below this is treated as an exact zero (phase undefined → cos 1, sin 0).
_ZERO_POWER = 1e-30


@dataclass
class ASLConfig:
    """Hyperparameters of the Adaptive Spectrum Layer (names after the paper / official code).

    ``freq_threshold`` is f_max in Hz (None or 0 → Nyquist); the default 210 Hz is the
    paper's best bench-air setting. ``skip`` adds the input to the output (the paper's
    residual; the official Seq2seq runs without it). ``dropout`` is applied to the gate input.
    """

    freq_threshold: float | None = 210.0
    gate: bool = True
    per_freq_layer: bool = False
    complexify: bool = False
    use_freqs: bool = False
    cross_spectral_density: bool = False
    phase_encoding: PhaseEncoding = "sincos"
    skip: bool = True
    dropout: float = 0.1

    def __post_init__(self) -> None:
        if self.freq_threshold is not None and not self.freq_threshold >= 0:
            raise FlapinvError(f"asl.freq_threshold: {self.freq_threshold!r} must be >= 0 Hz (None or 0 = Nyquist)")
        if self.phase_encoding not in PHASE_ENCODINGS:
            raise FlapinvError(
                f"asl.phase_encoding: {self.phase_encoding!r} is not one of {', '.join(PHASE_ENCODINGS)}"
            )
        if not 0.0 <= self.dropout < 1.0:
            raise FlapinvError(f"asl.dropout: {self.dropout!r} must be in [0, 1)")


def retained_bins(history_size: int, fs: float, freq_threshold: float | None) -> int:
    """Number Nf of rfft bins with frequency k·fs/H ≤ f_max (DC included, capped at H//2+1).

    ``freq_threshold`` None or 0 keeps every bin up to Nyquist.
    """
    if history_size < 1:
        raise FlapinvError(f"history_size: {history_size!r} must be a positive window length")
    if not (math.isfinite(fs) and fs > 0):
        raise FlapinvError(f"fs: sampling rate {fs!r} must be a positive number of Hz")
    n_all = history_size // 2 + 1
    if not freq_threshold:
        return n_all
    # The small epsilon keeps a threshold placed exactly on a bin from losing it to rounding.
    return min(int(math.floor(freq_threshold * history_size / fs + 1e-9)) + 1, n_all)


class PerBinLinear(nn.Module):
    """Affine map with separate weights for every frequency bin: [..., Nf, C, in] → [..., Nf, C, out].

    Implemented as one batched einsum over a [Nf, in, out] weight instead of Nf modules.
    Initialised like ``nn.Linear`` (uniform ±1/√in for weight and bias).
    """

    def __init__(self, n_bins: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.n_bins = n_bins
        self.in_features = in_features
        self.out_features = out_features
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(torch.empty(n_bins, in_features, out_features).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n_bins, out_features).uniform_(-bound, bound))

    def forward(self, x: Tensor) -> Tensor:
        """x: [B, Nf, C, in] → [B, Nf, C, out]."""
        return torch.einsum("bkci,kio->bkco", x, self.weight) + self.bias[None, :, None, :]


def safe_polar(re: Tensor, im: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Magnitude, cos and sin of the phase, and a mask of non-zero bins, with finite gradients.

    Uses the double-``where`` trick so that exact zeros get |X| = 0, cos = 1, sin = 0 and
    zero (not NaN) gradients.
    """
    power = re * re + im * im
    nonzero = power > _ZERO_POWER
    safe_mag = torch.sqrt(torch.where(nonzero, power, torch.ones_like(power)))
    mag = torch.where(nonzero, safe_mag, torch.zeros_like(power))
    cos = torch.where(nonzero, re / safe_mag, torch.ones_like(power))
    sin = torch.where(nonzero, im / safe_mag, torch.zeros_like(power))
    return mag, cos, sin, nonzero


def _safe_angle(re: Tensor, im: Tensor, nonzero: Tensor) -> Tensor:
    """atan2(im, re), 0 for exact zeros, gradient-safe there."""
    re_safe = torch.where(nonzero, re, torch.ones_like(re))
    im_safe = torch.where(nonzero, im, torch.zeros_like(im))
    return torch.where(nonzero, torch.atan2(im_safe, re_safe), torch.zeros_like(re))


class AdaptiveSpectrumLayer(nn.Module):
    """ASL: rfft → keep bins ≤ f_max → per-(bin, channel) gate from Fourier features → irfft (+ x).

    Args:
        config: layer hyperparameters.
        n_features: F, number of input channels.
        history_size: H, window length (samples).
        hidden_size: width of the per-bin feature projection (the official code uses the
            encoder hidden size).
        fs: the dataset's real sampling rate in Hz (sets which bins f_max keeps).
    """

    bin_frequencies: Tensor  # buffer: the kept bins' frequencies in Hz

    def __init__(self, config: ASLConfig, n_features: int, history_size: int, hidden_size: int, fs: float) -> None:
        super().__init__()
        if n_features < 1 or hidden_size < 1:
            raise FlapinvError(f"ASL: n_features={n_features!r} and hidden_size={hidden_size!r} must be positive")
        self.config = config
        self.n_features = n_features
        self.history_size = history_size
        self.hidden_size = hidden_size
        self.fs = float(fs)
        self.n_bins = retained_bins(history_size, self.fs, config.freq_threshold)
        self.n_all_bins = history_size // 2 + 1

        n_ff = 2 if config.phase_encoding == "angle" else 3
        if config.use_freqs:
            n_ff += 1
        self.n_fourier_features = n_ff
        freqs = torch.arange(self.n_bins, dtype=torch.float32) * (self.fs / history_size)
        self.register_buffer("bin_frequencies", freqs, persistent=False)

        if config.per_freq_layer:
            self.projection: nn.Module = PerBinLinear(self.n_bins, n_ff, hidden_size)
        else:
            self.projection = nn.Linear(n_ff, hidden_size)
        self.gate_dropout = nn.Dropout(config.dropout)
        self.gate_fc = nn.Linear(self.n_bins * hidden_size, self.n_bins)
        self.complexifier = PerBinLinear(self.n_bins, hidden_size, 2) if config.complexify else None
        self.last_weights: Tensor | None = None
        # Set by the model registry behind a ``remove_mean`` front end: the input's mean is zero by
        # construction, so the DC bin is taken as exactly 0 (its phase would be rounding noise).
        self.centred_input = False

    def _spectrum(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Real and imaginary parts [B, Nf, F] of the retained orthonormal rfft bins (+ CSD)."""
        spec = torch.fft.rfft(x, dim=1, norm="ortho")[:, : self.n_bins, :]
        re, im = spec.real, spec.imag
        if self.centred_input:
            re = torch.cat([torch.zeros_like(re[:, :1]), re[:, 1:]], dim=1)
            im = torch.cat([torch.zeros_like(im[:, :1]), im[:, 1:]], dim=1)
        if self.config.cross_spectral_density:
            re = re + self.cross_spectral_density(re, im)
        return re, im

    @staticmethod
    def cross_spectral_density(re: Tensor, im: Tensor) -> Tensor:
        """Mean over all ordered channel pairs (a, b) of X_a·conj(X_b), per sample and bin.

        Σ_a Σ_b X_a·conj(X_b) / F² = |mean_a X_a|², so the mean cross-spectrum is real and
        costs O(F) per bin. Returns [B, Nf, 1], broadcast over channels when added to X.
        (The official code cross-correlates in time with conv1d, O(B²·H²·F²), and its value
        is ≈√H times this one because its correlation is unnormalised.)
        """
        mean_re = re.mean(dim=-1, keepdim=True)
        mean_im = im.mean(dim=-1, keepdim=True)
        return mean_re * mean_re + mean_im * mean_im

    def _features(self, re: Tensor, im: Tensor) -> Tensor:
        """Fourier features [B, Nf, F, n_ff] (|X|, cos∠X, sin∠X or |X|, ∠X; + f in Hz)."""
        mag, cos, sin, nonzero = safe_polar(re, im)
        if self.config.phase_encoding == "angle":
            feats = [mag, _safe_angle(re, im, nonzero)]
        else:
            feats = [mag, cos, sin]
        if self.config.use_freqs:
            feats.append(self.bin_frequencies.to(re.dtype)[None, :, None].expand_as(mag))
        return torch.stack(feats, dim=-1)

    def forward(self, x: Tensor) -> Tensor:
        """x: [B, H, F] → [B, H, F]."""
        if x.dim() != 3 or x.shape[1] != self.history_size or x.shape[2] != self.n_features:
            raise FlapinvError(f"ASL input: expected [B, {self.history_size}, {self.n_features}], got {list(x.shape)}")
        batch = x.shape[0]
        re, im = self._spectrum(x)
        feats = self._features(re, im)
        hidden = F.relu(self.projection(feats))  # [B, Nf, F, hid]

        # Gate: one weight per (bin, channel); same weights for every channel, no mixing.
        per_channel = hidden.permute(0, 2, 1, 3).reshape(batch, self.n_features, -1)
        logits = self.gate_fc(self.gate_dropout(per_channel))
        if self.config.gate:
            logits = F.silu(logits)
        weights = torch.sigmoid(logits).permute(0, 2, 1)  # [B, Nf, F]
        self.last_weights = weights.detach()

        if self.complexifier is not None:
            params = self.complexifier(hidden)  # [B, Nf, F, 2]
            z_mag = F.relu(params[..., 0])
            z_phase = 2.0 * math.pi * torch.sigmoid(params[..., 1])
            y_re = weights * z_mag * torch.cos(z_phase) + (1.0 - weights) * re
            y_im = weights * z_mag * torch.sin(z_phase) + (1.0 - weights) * im
        else:
            y_re = weights * re
            y_im = weights * im

        n_pad = self.n_all_bins - self.n_bins
        if n_pad:
            y_re = F.pad(y_re, (0, 0, 0, n_pad))
            y_im = F.pad(y_im, (0, 0, 0, n_pad))
        out = torch.fft.irfft(torch.complex(y_re, y_im), n=self.history_size, dim=1, norm="ortho")
        if self.config.skip:
            out = out + x
        return out
