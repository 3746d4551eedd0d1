"""FEDformer, Fourier version (Zhou et al. 2022): frequency-enhanced blocks on a fixed mode set.

FEB-f (self-attention): rfft of the projected queries over time, keep M selected modes,
multiply each by a learned complex matrix per head (mixing the channels of that head),
zero-pad, inverse FFT. FEA-f (cross-attention): σ(Q̃·K̃ᵀ)·Ṽ on the selected modes of
queries, keys and values, σ = tanh, followed by a learned complex weight per mode, padded
back to the query modes' positions. Encoder/decoder = Autoformer's decomposition layers
(moving average 25).

Mode sets: M = min(modes, L//2 + 1) bins of the length-L sequence, drawn at random
without replacement from bins 0…L//2 by a NumPy generator seeded with ``mode_seed``
(``mode_select = "low"`` takes the lowest M). Drawn once at construction, in the order
encoder FEB, decoder FEB, decoder FEA queries, decoder FEA keys; stored as buffers.

Adaptation to input/output widths: as Autoformer — dec_in = c_out = F_in and the official
ASL code's ``trend_projection`` Linear(F_in → 3, no bias) maps the F_in-channel trend to
the 3 angles; the seasonal part goes through Linear(d_model → 3). The decoder blocks are
sized for the real decoder length ``label_len + target_win`` (the official sizes them for
FL//2 + TL while its ``[-0:]`` slicing fed FL + TL steps). Shapes: [B, H, F_in] →
[B, target_win, 3].

Differences from the official code (each keeps the paper's definition): FEB-f writes
mode i back to bin i (the official wrote it to bin position w of the mode list); FEA-f
aggregates the values Ṽ (the official used the keys twice); FEB-f has no key/value
projections (the official computed and discarded them); the number of heads is a
parameter (the official hard-coded 8); no calendar embedding. As in the official code,
one FEB-f module is shared by all encoder layers and one FEB-f/FEA-f pair by all decoder
layers (registered once, on the model), the complex weights start at U(0,1)/d_model² and
FEA-f's output is divided by d_model².

The complex weights are complex64 parameters (counted once each, as the official count):
move the model with ``.to(device)``, not ``.to(dtype)`` — a real dtype drops their
imaginary parts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from torch import Tensor, nn

from flapinv.errors import FlapinvError
from flapinv.models.baselines.layers import (
    AttentionLayer,
    DecompDecoderLayer,
    DecompEncoderLayer,
    DecompTransformer,
    WindowModel,
    check_activation,
    check_dropout,
    check_label_len,
    check_positive,
    check_window,
)

OUT_SIZE = 3
MODE_SELECTS: tuple[str, ...] = ("random", "low")
CROSS_ACTIVATIONS: tuple[str, ...] = ("tanh", "softmax")


@dataclass
class FEDformerConfig:
    """FEDformer-f hyperparameters; defaults = the official ASL-paper configuration.

    ``modes`` Fourier modes per block chosen by ``mode_select`` ("random", seeded with
    ``mode_seed``, or "low"); ``cross_activation`` is σ of FEA-f.
    """

    d_model: int = 40
    d_ff: int = 40
    n_heads: int = 8
    e_layers: int = 1
    d_layers: int = 2
    moving_avg: int = 25
    modes: int = 32
    mode_select: Literal["random", "low"] = "random"
    mode_seed: int = 3407
    cross_activation: Literal["tanh", "softmax"] = "tanh"
    dropout: float = 0.05
    activation: str = "gelu"
    label_len: int = 0

    def __post_init__(self) -> None:
        where = "model_args"
        check_positive(
            where,
            d_model=self.d_model,
            d_ff=self.d_ff,
            n_heads=self.n_heads,
            e_layers=self.e_layers,
            d_layers=self.d_layers,
            moving_avg=self.moving_avg,
            modes=self.modes,
        )
        check_dropout(where, self.dropout)
        check_activation(where, self.activation)
        if self.mode_select not in MODE_SELECTS:
            raise FlapinvError(f"{where}.mode_select: {self.mode_select!r} is not one of {', '.join(MODE_SELECTS)}")
        if self.cross_activation not in CROSS_ACTIVATIONS:
            raise FlapinvError(
                f"{where}.cross_activation: {self.cross_activation!r} is not one of {', '.join(CROSS_ACTIVATIONS)}"
            )
        if self.d_model % self.n_heads:
            raise FlapinvError(f"{where}.n_heads: {self.n_heads} must divide d_model = {self.d_model}")


def frequency_modes(length: int, modes: int, method: str, rng: np.random.Generator) -> Tensor:
    """Sorted rfft bin indices: min(modes, L//2+1) of bins 0…L//2, random (``rng``) or lowest."""
    n_bins = length // 2 + 1
    m = min(modes, n_bins)
    if method == "random":
        index = np.sort(rng.choice(n_bins, size=m, replace=False))
    else:
        index = np.arange(m)
    return torch.as_tensor(index, dtype=torch.long)


def _complex_weights(n_heads: int, d_head: int, n_modes: int, scale: float) -> nn.Parameter:
    """Official init: scale · U(0,1) real and imaginary parts, [heads, E_in, E_out, modes]."""
    return nn.Parameter(scale * torch.rand(n_heads, d_head, d_head, n_modes, dtype=torch.cfloat))


class FourierBlock(nn.Module):
    """FEB-f on [B, L, heads, E] queries: select modes → per-head complex mixing → pad → irfft."""

    index: Tensor  # registered buffer: the selected Fourier bins

    def __init__(self, d_model: int, n_heads: int, length: int, index: Tensor) -> None:
        super().__init__()
        self.length = length
        self.register_buffer("index", index)
        self.weights = _complex_weights(n_heads, d_model // n_heads, len(index), 1.0 / (d_model * d_model))

    def forward(self, queries: Tensor, keys: Tensor, values: Tensor) -> Tensor:
        b, length, h, e = queries.shape
        x_ft = torch.fft.rfft(queries.permute(0, 2, 3, 1), dim=-1)  # [B, H, E, L//2+1]
        mixed = torch.einsum("bhem,heom->bhom", x_ft[..., self.index], self.weights)
        out_ft = x_ft.new_zeros(b, h, e, length // 2 + 1)
        out_ft[..., self.index] = mixed
        return torch.fft.irfft(out_ft, n=length, dim=-1).permute(0, 3, 1, 2)


class FourierCrossAttention(nn.Module):
    """FEA-f: σ(Q̃·K̃ᵀ)·Ṽ on selected modes, complex weight per query mode, padded back, irfft."""

    index_q: Tensor  # registered buffers: the query and key/value Fourier bins
    index_kv: Tensor

    def __init__(self, d_model: int, n_heads: int, index_q: Tensor, index_kv: Tensor, activation: str) -> None:
        super().__init__()
        self.d_model = d_model
        self.activation = activation
        self.register_buffer("index_q", index_q)
        self.register_buffer("index_kv", index_kv)
        self.weights = _complex_weights(n_heads, d_model // n_heads, len(index_q), 1.0 / (d_model * d_model))

    def forward(self, queries: Tensor, keys: Tensor, values: Tensor) -> Tensor:
        b, length, h, e = queries.shape
        q_ft = torch.fft.rfft(queries.permute(0, 2, 3, 1), dim=-1)[..., self.index_q]  # [B, H, E, Mq]
        k_ft = torch.fft.rfft(keys.permute(0, 2, 3, 1), dim=-1)[..., self.index_kv]  # [B, H, E, Mkv]
        v_ft = torch.fft.rfft(values.permute(0, 2, 3, 1), dim=-1)[..., self.index_kv]
        qk = torch.einsum("bhex,bhey->bhxy", q_ft, k_ft)
        if self.activation == "tanh":
            qk = qk.tanh()
        else:
            qk = torch.complex(torch.softmax(qk.abs(), dim=-1), torch.zeros_like(qk.real))
        qkv = torch.einsum("bhxy,bhey->bhex", qk, v_ft)
        weighted = torch.einsum("bhex,heox->bhox", qkv, self.weights)
        out_ft = q_ft.new_zeros(b, h, e, length // 2 + 1)
        out_ft[..., self.index_q] = weighted
        out = torch.fft.irfft(out_ft / (self.d_model * self.d_model), n=length, dim=-1)
        return out.permute(0, 3, 1, 2)


class FEDformerModel(WindowModel):
    """Force window → kinematics with FEDformer-f (Fourier-enhanced decomposition Transformer)."""

    def __init__(self, config: FEDformerConfig, n_features: int, feature_win: int, target_win: int, fs: float) -> None:
        super().__init__("FEDformer", config, n_features, feature_win, target_win)
        check_label_len("model_args", config.label_len, feature_win)
        c = config
        dec_len = c.label_len + target_win
        rng = np.random.default_rng(c.mode_seed)
        enc_index = frequency_modes(feature_win, c.modes, c.mode_select, rng)
        dec_index = frequency_modes(dec_len, c.modes, c.mode_select, rng)
        cross_q = frequency_modes(dec_len, c.modes, c.mode_select, rng)
        cross_kv = frequency_modes(feature_win, c.modes, c.mode_select, rng)
        # One block per role, registered here and borrowed by every layer (official sharing).
        self.encoder_feb = FourierBlock(c.d_model, c.n_heads, feature_win, enc_index)
        self.decoder_feb = FourierBlock(c.d_model, c.n_heads, dec_len, dec_index)
        self.decoder_fea = FourierCrossAttention(c.d_model, c.n_heads, cross_q, cross_kv, c.cross_activation)

        encoder_layers = [
            DecompEncoderLayer(
                AttentionLayer(self.encoder_feb, c.d_model, c.n_heads, use_keys_values=False, shared=True),
                c.d_model,
                c.d_ff,
                c.moving_avg,
                c.dropout,
                c.activation,
            )
            for _ in range(c.e_layers)
        ]
        decoder_layers = [
            DecompDecoderLayer(
                AttentionLayer(self.decoder_feb, c.d_model, c.n_heads, use_keys_values=False, shared=True),
                AttentionLayer(self.decoder_fea, c.d_model, c.n_heads, shared=True),
                c.d_model,
                n_features,
                c.d_ff,
                c.moving_avg,
                c.dropout,
                c.activation,
            )
            for _ in range(c.d_layers)
        ]
        self.net = DecompTransformer(
            n_features,
            target_win,
            c.label_len,
            c.d_model,
            OUT_SIZE,
            c.moving_avg,
            c.dropout,
            encoder_layers,
            decoder_layers,
        )

    @property
    def mode_sets(self) -> dict[str, list[int]]:
        """The Fourier bins each block uses (for reports and reproducibility checks)."""
        return {
            "encoder": self.encoder_feb.index.tolist(),
            "decoder": self.decoder_feb.index.tolist(),
            "cross_q": self.decoder_fea.index_q.tolist(),
            "cross_kv": self.decoder_fea.index_kv.tolist(),
        }

    def forward(self, x: Tensor) -> Tensor:
        """x [B, feature_win, F_in] → [B, target_win, 3]."""
        check_window("FEDformer", x, self.feature_win, self.n_features)
        return self.net(x)
