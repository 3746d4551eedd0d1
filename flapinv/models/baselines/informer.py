"""Informer (Zhou et al. 2021): ProbSparse self-attention, self-attention distilling, zero decoder input.

ProbSparse attention: for each query the sparsity measure M(q, K) = max_j(q·k_j/√d) −
mean_j(q·k_j/√d) is estimated on U = c·⌈ln L_K⌉ randomly sampled keys; only the top
u = c·⌈ln L_Q⌉ queries attend to all keys, the others ("lazy" queries) output the mean
of the values (for masked self-attention: the mean of the values up to their position).
Distilling: between encoder layers, Conv1d(k 3, circular) → BatchNorm → ELU →
MaxPool(3, stride 2) halves the sequence (no such layer with one encoder layer).
Decoder: masked ProbSparse self-attention, full cross-attention.

Adaptation to input/output widths: the encoder embedding takes F_in channels; the decoder
input is ``target_win`` steps of zeros with 3 channels (dec_in = c_out = 3; no label
part, whose "label" would be past kinematics), projected Linear(d_model → 3) at the end.
Shapes: [B, H, F_in] → [B, target_win, 3].

Differences from the official code: U and u are at least 1, so target_win = 1 (ln 1 = 0)
works — the official code crashed there; in eval mode the keys are sampled from a fixed
seed, so predictions are deterministic and a sample's output does not depend on its
batch-mates (training samples afresh each call, as the paper); lazy masked queries get
the cumulative mean of the values (the official cumulative sum grows with position);
scores keep the batch dimension for batch 1 (the official ``squeeze()`` dropped it); no
calendar embedding and no ``mix`` head interleaving.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from flapinv.errors import FlapinvError
from flapinv.models.baselines.layers import (
    AttentionLayer,
    DataEmbedding,
    DecoderLayer,
    EncoderLayer,
    FullAttention,
    WindowModel,
    check_activation,
    check_dropout,
    check_positive,
    check_window,
)

OUT_SIZE = 3
EVAL_SAMPLING_SEED = 0


@dataclass
class InformerConfig:
    """Informer hyperparameters; defaults = the official ASL-paper configuration.

    d_model = d_ff = 40 is our pick from the paper's sweep values (40…110, the smallest);
    ``factor`` is c of the sample counts c·⌈ln L⌉; ``distil`` adds the distilling layers.
    """

    d_model: int = 40
    d_ff: int = 40
    n_heads: int = 2
    e_layers: int = 1
    d_layers: int = 2
    factor: int = 1
    distil: bool = True
    dropout: float = 0.1
    activation: str = "gelu"

    def __post_init__(self) -> None:
        where = "model_args"
        check_positive(
            where,
            d_model=self.d_model,
            d_ff=self.d_ff,
            n_heads=self.n_heads,
            e_layers=self.e_layers,
            d_layers=self.d_layers,
            factor=self.factor,
        )
        check_dropout(where, self.dropout)
        check_activation(where, self.activation)


def prob_sample_count(factor: int, length: int) -> int:
    """c·⌈ln L⌉ clamped to 1..L: ProbSparse's sampled-key / active-query count.

    The official count is 0 for L = 1 (ln 1 = 0), which crashed Informer at target_win = 1.
    """
    return min(length, max(1, factor * math.ceil(math.log(length))))


class ProbAttention(nn.Module):
    """ProbSparse attention on [B, L, heads, E] tensors (optionally causal, for self-attention)."""

    def __init__(self, causal: bool, factor: int, dropout: float) -> None:
        super().__init__()
        self.causal = causal
        self.factor = factor
        self.dropout = nn.Dropout(dropout)

    def _sample_keys(self, l_q: int, l_k: int, n_sample: int, device: torch.device) -> Tensor:
        """[L_Q, n_sample] key indices (with replacement); fixed seed outside training."""
        generator = None
        if not self.training:
            generator = torch.Generator().manual_seed(EVAL_SAMPLING_SEED)
        return torch.randint(l_k, (l_q, n_sample), generator=generator).to(device)

    def forward(self, queries: Tensor, keys: Tensor, values: Tensor) -> Tensor:
        q = queries.transpose(1, 2)  # [B, H, L_Q, E]
        k = keys.transpose(1, 2)
        v = values.transpose(1, 2)
        b, h, l_q, e = q.shape
        l_k = k.shape[2]
        if self.causal and l_q != l_k:
            raise FlapinvError(f"ProbAttention: causal self-attention needs L_Q = L_K, got {l_q} and {l_k}")
        n_sample = prob_sample_count(self.factor, l_k)
        n_top = prob_sample_count(self.factor, l_q)
        scale = 1.0 / math.sqrt(e)

        sample = self._sample_keys(l_q, l_k, n_sample, q.device)
        k_sample = k[:, :, sample, :]  # [B, H, L_Q, n_sample, E]
        qk_sample = torch.einsum("bhqe,bhqse->bhqs", q, k_sample)
        sparsity = qk_sample.max(dim=-1).values - qk_sample.sum(dim=-1) / l_k
        top = sparsity.topk(n_top, dim=-1, sorted=False).indices  # [B, H, u]

        q_top = torch.gather(q, 2, top[..., None].expand(-1, -1, -1, e))
        scores = torch.einsum("bhue,bhke->bhuk", q_top, k) * scale
        if self.causal:
            future = torch.arange(l_k, device=q.device)[None, None, None, :] > top[..., None]
            scores = scores.masked_fill(future, float("-inf"))
        attn = self.dropout(torch.softmax(scores, dim=-1))
        top_context = torch.einsum("bhuk,bhke->bhue", attn, v)

        if self.causal:
            counts = torch.arange(1, l_q + 1, device=v.device, dtype=v.dtype)[:, None]
            context = v.cumsum(dim=2) / counts
        else:
            context = v.mean(dim=2, keepdim=True).expand(b, h, l_q, v.shape[-1])
        context = context.scatter(2, top[..., None].expand(-1, -1, -1, v.shape[-1]), top_context)
        return context.transpose(1, 2)


class DistilConv(nn.Module):
    """Informer's distilling layer: Conv1d(k 3, circular) → BatchNorm → ELU → MaxPool(3, 2, 1)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.down_conv = nn.Conv1d(channels, channels, kernel_size=3, padding=1, padding_mode="circular")
        self.norm = nn.BatchNorm1d(channels)
        self.pool = nn.MaxPool1d(kernel_size=3, stride=2, padding=1)

    def forward(self, x: Tensor) -> Tensor:
        y = F.elu(self.norm(self.down_conv(x.transpose(1, 2))))
        return self.pool(y).transpose(1, 2)


class InformerModel(WindowModel):
    """Force window → kinematics with Informer (ProbSparse encoder with distilling, zero decoder input)."""

    def __init__(self, config: InformerConfig, n_features: int, feature_win: int, target_win: int, fs: float) -> None:
        super().__init__("Informer", config, n_features, feature_win, target_win)
        c = config
        self.enc_embedding = DataEmbedding(n_features, c.d_model, feature_win, c.dropout, positional=True)
        self.dec_embedding = DataEmbedding(OUT_SIZE, c.d_model, target_win, c.dropout, positional=True)
        self.encoder_layers = nn.ModuleList(
            EncoderLayer(
                AttentionLayer(ProbAttention(False, c.factor, c.dropout), c.d_model, c.n_heads),
                c.d_model,
                c.d_ff,
                c.dropout,
                c.activation,
            )
            for _ in range(c.e_layers)
        )
        n_conv = c.e_layers - 1 if c.distil else 0
        self.distil_layers = nn.ModuleList(DistilConv(c.d_model) for _ in range(n_conv))
        self.encoder_norm = nn.LayerNorm(c.d_model)
        self.decoder_layers = nn.ModuleList(
            DecoderLayer(
                AttentionLayer(ProbAttention(True, c.factor, c.dropout), c.d_model, c.n_heads),
                AttentionLayer(FullAttention(False, c.dropout), c.d_model, c.n_heads),
                c.d_model,
                c.d_ff,
                c.dropout,
                c.activation,
            )
            for _ in range(c.d_layers)
        )
        self.decoder_norm = nn.LayerNorm(c.d_model)
        self.projection = nn.Linear(c.d_model, OUT_SIZE)

    def forward(self, x: Tensor) -> Tensor:
        """x [B, feature_win, F_in] → [B, target_win, 3]."""
        check_window("Informer", x, self.feature_win, self.n_features)
        enc = self.enc_embedding(x)
        for i, layer in enumerate(self.encoder_layers):
            enc = layer(enc)
            if i < len(self.distil_layers):
                enc = self.distil_layers[i](enc)
        enc = self.encoder_norm(enc)
        dec = self.dec_embedding(x.new_zeros(x.shape[0], self.target_win, OUT_SIZE))
        for layer in self.decoder_layers:
            dec = layer(dec, enc)
        return self.projection(self.decoder_norm(dec))
