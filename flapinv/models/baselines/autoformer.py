"""Autoformer (Wu et al. 2021): series decomposition blocks + the Auto-Correlation mechanism.

Auto-Correlation: per head and channel, the autocorrelation of queries and keys over time
lags τ is computed with FFTs (Wiener–Khinchin); the k = max(1, ⌊c·ln L⌋) lags with the
largest mean correlation are chosen per sample, and the values rolled by those lags are
summed with softmax weights of their correlations (time-delay aggregation). Moving-average
decomposition (kernel 25) splits every layer's output into seasonal and trend parts; the
decoder accumulates the trend.

Adaptation to input/output widths: the encoder and decoder embeddings take the F_in input
channels (dec_in = c_out = F_in, the decoder's seasonal input is built from the force
window), so the accumulated trend has F_in channels. The author-added
``trend_projection`` Linear(F_in → 3, no bias) of the official ASL code maps it to the 3
angles; the seasonal part goes through Linear(d_model → 3). The decoder input has
``label_len + target_win`` steps (label_len = 0 by default), not the FL + TL steps that
the official slicing ``[-0:]`` produced. Shapes: [B, H, F_in] → [B, target_win, 3].

Differences from the official code: delays are always chosen per sample (the official
training path takes them from the batch mean, so a sample's output depended on its
batch-mates); the inverse FFT gets an explicit length (odd L); k is never 0 (L = 1);
no calendar embedding (the windows carry no timestamps).
"""

from __future__ import annotations

from dataclasses import dataclass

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
    log_count,
)

OUT_SIZE = 3


@dataclass
class AutoformerConfig:
    """Autoformer hyperparameters; defaults = the official ASL-paper configuration.

    ``factor`` is c of the top-k lag count k = ⌊c·ln L⌋; ``label_len`` input steps are
    fed to the decoder before the ``target_win`` placeholders.
    """

    d_model: int = 8
    d_ff: int = 8
    n_heads: int = 2
    e_layers: int = 2
    d_layers: int = 2
    moving_avg: int = 25
    factor: float = 1.0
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
        )
        check_dropout(where, self.dropout)
        check_activation(where, self.activation)
        if not self.factor > 0:
            raise FlapinvError(f"{where}.factor: {self.factor!r} must be > 0")


class AutoCorrelation(nn.Module):
    """Period-based dependencies + time-delay aggregation, on [B, L, heads, E] tensors."""

    def __init__(self, factor: float) -> None:
        super().__init__()
        self.factor = factor

    def time_delay_aggregation(self, values: Tensor, corr: Tensor) -> Tensor:
        """values, corr [B, H, E, L] → Σ_i softmax(R(τ_i)) · Roll(values, τ_i), top lags per sample."""
        length = values.shape[-1]
        top_k = log_count(self.factor, length)
        mean_corr = corr.mean(dim=(1, 2))  # [B, L]
        weights, delays = torch.topk(mean_corr, top_k, dim=-1)
        weights = torch.softmax(weights, dim=-1)
        doubled = torch.cat([values, values], dim=-1)
        base = torch.arange(length, device=values.device)
        out = torch.zeros_like(values)
        for i in range(top_k):
            index = (base[None, :] + delays[:, i : i + 1])[:, None, None, :].expand_as(values)
            out = out + torch.gather(doubled, -1, index) * weights[:, i, None, None, None]
        return out

    def forward(self, queries: Tensor, keys: Tensor, values: Tensor) -> Tensor:
        length, s = queries.shape[1], keys.shape[1]
        if length > s:
            pad = queries.new_zeros(queries.shape[0], length - s, *queries.shape[2:])
            keys = torch.cat([keys, pad], dim=1)
            values = torch.cat([values, pad], dim=1)
        else:
            keys = keys[:, :length]
            values = values[:, :length]
        q_fft = torch.fft.rfft(queries.permute(0, 2, 3, 1), dim=-1)
        k_fft = torch.fft.rfft(keys.permute(0, 2, 3, 1), dim=-1)
        corr = torch.fft.irfft(q_fft * torch.conj(k_fft), n=length, dim=-1)
        out = self.time_delay_aggregation(values.permute(0, 2, 3, 1), corr)
        return out.permute(0, 3, 1, 2)


class AutoformerModel(WindowModel):
    """Force window → kinematics with Autoformer's decomposition encoder–decoder."""

    def __init__(self, config: AutoformerConfig, n_features: int, feature_win: int, target_win: int, fs: float) -> None:
        super().__init__("Autoformer", config, n_features, feature_win, target_win)
        check_label_len("model_args", config.label_len, feature_win)
        c = config

        def correlation() -> AttentionLayer:
            return AttentionLayer(AutoCorrelation(c.factor), c.d_model, c.n_heads)

        encoder_layers = [
            DecompEncoderLayer(correlation(), c.d_model, c.d_ff, c.moving_avg, c.dropout, c.activation)
            for _ in range(c.e_layers)
        ]
        decoder_layers = [
            DecompDecoderLayer(
                correlation(), correlation(), c.d_model, n_features, c.d_ff, c.moving_avg, c.dropout, c.activation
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

    def forward(self, x: Tensor) -> Tensor:
        """x [B, feature_win, F_in] → [B, target_win, 3]."""
        check_window("Autoformer", x, self.feature_win, self.n_features)
        return self.net(x)
