"""Seq2Seq inverse model (paper §3.2): optional ASL → GRU encoder → additive-attention GRU decoder.

Maps a force window x [B, H, F] to ``target_win`` kinematic steps [B, target_win, 3].
Follows the official ``ML/Zoo/Seq2seq.py`` (docs/reference-implementation.md §2),
except: the positional encoding is indexed by time step (the official one is indexed by
batch position), the ASL uses the dataset's sampling rate, the ASL skip connection is a
flag, and attention may have several heads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from flapinv.errors import FlapinvError
from flapinv.models.asl import AdaptiveSpectrumLayer, ASLConfig
from flapinv.models.fast_gru import gru_forward

MAX_ATTENTION_HEADS = 10


@dataclass
class Seq2SeqConfig:
    """Hyperparameters of the Seq2Seq model; defaults = the paper's best bench-air model.

    (emb 10, hid 110, 1 unidirectional layer, ASL with gate at 210 Hz, 1 attention head.)
    ``dropout`` is the dropout between stacked encoder GRU layers (no effect with one
    layer, as in the official code); the ASL has its own ``asl.dropout``.
    ``positional_encoding`` adds a sinusoidal encoding indexed by time step to the
    (post-ASL) input.
    """

    enc_embedding_size: int = 10
    enc_hidden_size: int = 110
    enc_num_layers: int = 1
    enc_bidirectional: bool = False
    dec_embedding_size: int = 10
    dec_hidden_size: int = 110
    dec_output_size: int = 3
    attention_heads: int = 1
    use_asl: bool = True
    concat_asl: bool = False
    asl: ASLConfig = field(default_factory=ASLConfig)
    positional_encoding: bool = False
    dropout: float = 0.1

    def __post_init__(self) -> None:
        if isinstance(self.asl, dict):
            from flapinv.models.registry import model_config_from_dict

            self.asl = model_config_from_dict(ASLConfig, self.asl, where="model_args.asl")
        for name in (
            "enc_embedding_size",
            "enc_hidden_size",
            "enc_num_layers",
            "dec_embedding_size",
            "dec_hidden_size",
            "dec_output_size",
        ):
            value = getattr(self, name)
            if not value >= 1:
                raise FlapinvError(f"model_args.{name}: {value!r} must be a positive integer")
        if not 1 <= self.attention_heads <= MAX_ATTENTION_HEADS:
            raise FlapinvError(
                f"model_args.attention_heads: {self.attention_heads!r} must be in 1..{MAX_ATTENTION_HEADS}"
            )
        if self.concat_asl and not self.use_asl:
            raise FlapinvError("model_args.concat_asl: needs use_asl=true (nothing to concatenate)")
        if not 0.0 <= self.dropout < 1.0:
            raise FlapinvError(f"model_args.dropout: {self.dropout!r} must be in [0, 1)")


def sinusoidal_positional_encoding(length: int, d_model: int) -> Tensor:
    """Sinusoidal table [length, d_model] indexed by time step (Vaswani et al.); odd d_model works."""
    position = torch.arange(length, dtype=torch.float32)[:, None]
    even = torch.arange(0, d_model, 2, dtype=torch.float32)
    div_term = torch.exp(even * (-math.log(10000.0) / d_model))
    table = torch.zeros(length, d_model)
    table[:, 0::2] = torch.sin(position * div_term)
    table[:, 1::2] = torch.cos(position * div_term[: d_model // 2])
    return table


class AdditiveAttention(nn.Module):
    """Multi-head additive (Bahdanau) attention of a decoder state over encoder outputs.

    Head k: score_k(t) = v_k · tanh(W_k [enc_t; h] + b_k), softmax over t, context_k =
    Σ_t α_k(t)·enc_t. W is split into a key part (applied once per sequence) and a query
    part (no bias), so the parameters equal one Linear on the concatenation. One head is
    exactly the official form (W: enc+dec → dec_hidden, v: dec_hidden → 1 without bias);
    with several heads the contexts are concatenated and projected back to the encoder width.
    """

    def __init__(self, key_size: int, query_size: int, attention_size: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.attention_size = attention_size
        self.key_proj = nn.Linear(key_size, heads * attention_size)
        self.query_proj = nn.Linear(query_size, heads * attention_size, bias=False)
        bound = 1.0 / math.sqrt(attention_size)
        self.v = nn.Parameter(torch.empty(heads, attention_size).uniform_(-bound, bound))
        self.out_proj = nn.Linear(heads * key_size, key_size) if heads > 1 else None

    def project_keys(self, enc_out: Tensor) -> Tensor:
        """[B, H, key] → [B, H, heads, attention_size]; computed once per input window."""
        batch, length, _ = enc_out.shape
        return self.key_proj(enc_out).view(batch, length, self.heads, self.attention_size)

    def forward(self, keys: Tensor, enc_out: Tensor, query: Tensor) -> tuple[Tensor, Tensor]:
        """Context [B, key] and weights [B, heads, H] for decoder state ``query`` [B, query]."""
        q = self.query_proj(query).view(query.shape[0], 1, self.heads, self.attention_size)
        scores = torch.einsum("bthd,hd->bht", torch.tanh(keys + q), self.v)
        alpha = torch.softmax(scores, dim=-1)  # [B, heads, H]
        context = torch.bmm(alpha, enc_out)  # [B, heads, key]
        if self.out_proj is None:
            return context[:, 0, :], alpha
        return self.out_proj(context.reshape(context.shape[0], -1)), alpha


class Seq2Seq(nn.Module):
    """Force window → kinematics: (ASL) → embedding → GRU encoder → attention GRU decoder.

    Args:
        config: model hyperparameters.
        n_features: F, force channels per time step.
        feature_win: H, input window length (samples).
        target_win: number of output steps, decoded autoregressively (no teacher forcing).
        fs: the dataset's sampling rate in Hz (used by the ASL frequency threshold).
    """

    def __init__(self, config: Seq2SeqConfig, n_features: int, feature_win: int, target_win: int, fs: float) -> None:
        super().__init__()
        if n_features < 1 or feature_win < 1 or target_win < 1:
            raise FlapinvError(
                f"Seq2Seq: n_features={n_features!r}, feature_win={feature_win!r} and "
                f"target_win={target_win!r} must be positive"
            )
        self.config = config
        self.n_features = n_features
        self.feature_win = feature_win
        self.target_win = target_win
        self.fs = float(fs)
        c = config

        self.asl: AdaptiveSpectrumLayer | None = None
        if c.use_asl:
            self.asl = AdaptiveSpectrumLayer(c.asl, n_features, feature_win, c.enc_hidden_size, fs)
        in_size = 2 * n_features if c.concat_asl else n_features
        if c.positional_encoding:
            self.register_buffer("pos_encoding", sinusoidal_positional_encoding(feature_win, in_size), persistent=False)
        else:
            self.pos_encoding = None

        directions = 2 if c.enc_bidirectional else 1
        enc_out_size = c.enc_hidden_size * directions
        self.enc_embedding = nn.Linear(in_size, c.enc_embedding_size)
        self.encoder = nn.GRU(
            c.enc_embedding_size,
            c.enc_hidden_size,
            num_layers=c.enc_num_layers,
            bidirectional=c.enc_bidirectional,
            batch_first=True,
            dropout=c.dropout if c.enc_num_layers > 1 else 0.0,
        )
        self.enc_residual = nn.Linear(in_size, enc_out_size)
        self.enc_to_dec = nn.Linear(c.enc_num_layers * directions * c.enc_hidden_size, c.dec_hidden_size)

        self.attention = AdditiveAttention(enc_out_size, c.dec_hidden_size, c.dec_hidden_size, c.attention_heads)
        self.dec_init = nn.Linear(in_size, c.dec_output_size)
        self.dec_embedding = nn.Linear(c.dec_output_size, c.dec_embedding_size)
        self.decoder = nn.GRUCell(c.dec_embedding_size + enc_out_size, c.dec_hidden_size)
        self.dec_output = nn.Linear(c.dec_hidden_size + enc_out_size + c.dec_embedding_size, c.dec_output_size)
        self.last_attention: Tensor | None = None
        # Training steps with gradients run the encoder through flapinv.models.fast_gru (same
        # weights, same result up to float rounding); set by the trainer's ``recurrence``.
        self.fast_recurrence = False

    def encode(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """x [B, H, F] → (encoder outputs [B, H, hid·D], decoder h0 [B, dec_hid], last input [B, C]).

        The last input step (post-ASL, post-encoding) initialises the decoder output y0.
        """
        if x.dim() != 3 or x.shape[1] != self.feature_win or x.shape[2] != self.n_features:
            raise FlapinvError(
                f"Seq2Seq input: expected [B, {self.feature_win}, {self.n_features}], got {list(x.shape)}"
            )
        if self.asl is not None:
            a = self.asl(x)
            x = torch.cat([x, a], dim=-1) if self.config.concat_asl else a
        if self.pos_encoding is not None:
            x = x + self.pos_encoding
        emb = F.relu(self.enc_embedding(x))
        if self.fast_recurrence and self.training and torch.is_grad_enabled():
            enc_out, h_n = gru_forward(self.encoder, emb)
        else:
            enc_out, h_n = self.encoder(emb)
        enc_out = F.relu(enc_out + self.enc_residual(x))
        # h_n is [layers·directions, B, hid]: flatten per sample, never across the batch.
        h0 = torch.tanh(self.enc_to_dec(h_n.transpose(0, 1).reshape(x.shape[0], -1)))
        return enc_out, h0, x[:, -1, :]

    def forward(self, x: Tensor) -> Tensor:
        """x [B, feature_win, F] → kinematics [B, target_win, dec_output_size]."""
        enc_out, h, last = self.encode(x)
        keys = self.attention.project_keys(enc_out)
        y = self.dec_init(last)
        outputs = []
        alphas = []
        for _ in range(self.target_win):
            e = self.dec_embedding(y)
            context, alpha = self.attention(keys, enc_out, h)
            h = self.decoder(torch.cat([e, context], dim=-1), h)
            y = self.dec_output(torch.cat([h, context, e], dim=-1))
            outputs.append(y)
            alphas.append(alpha)
        self.last_attention = torch.stack(alphas, dim=1).detach()  # [B, T, heads, H]
        return torch.stack(outputs, dim=1)
