"""Vanilla Transformer encoder–decoder (Vaswani et al. 2017) in the LTSF-Linear form.

Encoder: token embedding Conv1d(F_in → d_model, kernel 3, circular, no bias) + sinusoidal
positional encoding indexed by time step + dropout, then post-norm layers with full
multi-head attention and a 1×1-convolution FFN, then LayerNorm. Decoder: its input is
``target_win`` steps of zeros with 3 channels (embedded: only the positional encoding
is left), masked self-attention, cross-attention to the encoder, FFN; LayerNorm, then
Linear(d_model → 3).

Adaptation to input/output widths: the encoder embedding takes F_in channels; the
decoder works on the 3 output channels (dec_in = c_out = 3, as in the official ASL
code). No label part is fed to the decoder (label_len = 0): its "label" would be the
past kinematics, which an inverse model does not have at inference. Shapes:
[B, H, F_in] → [B, target_win, 3].
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor, nn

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


@dataclass
class TransformerConfig:
    """LTSF Transformer hyperparameters; defaults = the official ASL-paper configuration."""

    d_model: int = 16
    d_ff: int = 16
    n_heads: int = 2
    e_layers: int = 1
    d_layers: int = 1
    dropout: float = 0.05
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
        )
        check_dropout(where, self.dropout)
        check_activation(where, self.activation)


class TransformerModel(WindowModel):
    """Force window → kinematics with an encoder–decoder Transformer and a zero decoder input."""

    def __init__(
        self, config: TransformerConfig, n_features: int, feature_win: int, target_win: int, fs: float
    ) -> None:
        super().__init__("Transformer", config, n_features, feature_win, target_win)
        c = config
        self.enc_embedding = DataEmbedding(n_features, c.d_model, feature_win, c.dropout, positional=True)
        self.dec_embedding = DataEmbedding(OUT_SIZE, c.d_model, target_win, c.dropout, positional=True)
        self.encoder_layers = nn.ModuleList(
            EncoderLayer(
                AttentionLayer(FullAttention(False, c.dropout), c.d_model, c.n_heads),
                c.d_model,
                c.d_ff,
                c.dropout,
                c.activation,
            )
            for _ in range(c.e_layers)
        )
        self.encoder_norm = nn.LayerNorm(c.d_model)
        self.decoder_layers = nn.ModuleList(
            DecoderLayer(
                AttentionLayer(FullAttention(True, c.dropout), c.d_model, c.n_heads),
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
        check_window("Transformer", x, self.feature_win, self.n_features)
        enc = self.enc_embedding(x)
        for layer in self.encoder_layers:
            enc = layer(enc)
        enc = self.encoder_norm(enc)
        dec = self.dec_embedding(x.new_zeros(x.shape[0], self.target_win, OUT_SIZE))
        for layer in self.decoder_layers:
            dec = layer(dec, enc)
        return self.projection(self.decoder_norm(dec))
