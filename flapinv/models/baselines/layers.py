"""Layers shared by the transformer-family baselines (LTSF-Linear / Autoformer code structure).

Shapes follow the LTSF code: sequences are [B, L, d_model]; multi-head tensors inside an
attention are [B, L, heads, d_head]. Every layer works per sample (no statistic is taken
over the batch, except BatchNorm in Informer's distilling layer in training mode), so a
sample's output does not depend on its batch position.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from flapinv.errors import FlapinvError
from flapinv.models.seq2seq import sinusoidal_positional_encoding

ACTIVATIONS: tuple[str, ...] = ("gelu", "relu")


def activation_fn(name: str) -> Callable[[Tensor], Tensor]:
    """``F.gelu`` or ``F.relu`` by name (the LTSF ``--activation`` flag)."""
    return F.gelu if name == "gelu" else F.relu


def check_positive(where: str, **values: int) -> None:
    """Raise a one-line :class:`FlapinvError` for any value below 1."""
    for name, value in values.items():
        if not (isinstance(value, int) and value >= 1):
            raise FlapinvError(f"{where}.{name}: {value!r} must be a positive integer")


def check_dropout(where: str, value: float) -> None:
    if not 0.0 <= value < 1.0:
        raise FlapinvError(f"{where}.dropout: {value!r} must be in [0, 1)")


def check_activation(where: str, value: str) -> None:
    if value not in ACTIVATIONS:
        raise FlapinvError(f"{where}.activation: {value!r} is not one of {', '.join(ACTIVATIONS)}")


def check_window(name: str, x: Tensor, length: int, channels: int) -> None:
    """Raise unless ``x`` is [B, length, channels]."""
    if x.dim() != 3 or x.shape[1] != length or x.shape[2] != channels:
        raise FlapinvError(f"{name} input: expected [B, {length}, {channels}], got {list(x.shape)}")


def check_sizes(name: str, n_features: int, feature_win: int, target_win: int) -> None:
    """Raise unless the window geometry is positive."""
    if n_features < 1 or feature_win < 1 or target_win < 1:
        raise FlapinvError(
            f"{name}: n_features={n_features!r}, feature_win={feature_win!r} and "
            f"target_win={target_win!r} must be positive"
        )


class WindowModel(nn.Module):
    """Base of the baselines: checks the window geometry and keeps it with the config."""

    def __init__(self, name: str, config: object, n_features: int, feature_win: int, target_win: int) -> None:
        super().__init__()
        check_sizes(name, n_features, feature_win, target_win)
        self.config = config
        self.n_features = n_features
        self.feature_win = feature_win
        self.target_win = target_win


class TokenEmbedding(nn.Module):
    """LTSF value embedding: Conv1d(c_in → d_model, kernel 3, circular padding, no bias)."""

    def __init__(self, c_in: int, d_model: int) -> None:
        super().__init__()
        self.conv = nn.Conv1d(c_in, d_model, kernel_size=3, padding=1, padding_mode="circular", bias=False)
        nn.init.kaiming_normal_(self.conv.weight, mode="fan_in", nonlinearity="leaky_relu")

    def forward(self, x: Tensor) -> Tensor:
        return self.conv(x.transpose(1, 2)).transpose(1, 2)


class DataEmbedding(nn.Module):
    """Token embedding (+ sinusoidal PE indexed by time step) + dropout.

    The LTSF calendar ("temporal") embedding is left out: flapping-wing windows carry no
    timestamps (hour, weekday, …), so it would only ever see index 0.
    """

    def __init__(self, c_in: int, d_model: int, length: int, dropout: float, positional: bool) -> None:
        super().__init__()
        self.value_embedding = TokenEmbedding(c_in, d_model)
        if positional:
            self.register_buffer("pe", sinusoidal_positional_encoding(length, d_model), persistent=False)
        else:
            self.pe = None
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:
        out = self.value_embedding(x)
        if self.pe is not None:
            out = out + self.pe[: x.shape[1]]
        return self.dropout(out)


class AttentionLayer(nn.Module):
    """Multi-head wrapper of the LTSF code: Q/K/V projections → inner attention → output projection.

    ``inner`` maps [B, L, H, E] queries and [B, S, H, E] keys/values to [B, L, H, E].
    ``use_keys_values=False`` drops the key and value projections for inner blocks that
    only read the queries (FEDformer's FEB-f), instead of keeping dead parameters.
    ``shared=True`` borrows an inner block that the enclosing model registers once (one
    block used by several layers), so its weights appear once in the state dict.
    """

    def __init__(
        self, inner: nn.Module, d_model: int, n_heads: int, use_keys_values: bool = True, shared: bool = False
    ) -> None:
        super().__init__()
        if d_model < n_heads:
            raise FlapinvError(f"model_args.n_heads: {n_heads} heads need d_model >= {n_heads}, got {d_model}")
        d_head = d_model // n_heads
        if shared:
            self._shared_inner = (inner,)
        else:
            self.inner_attention = inner
        self.n_heads = n_heads
        self.query_projection = nn.Linear(d_model, d_head * n_heads)
        self.key_projection = nn.Linear(d_model, d_head * n_heads) if use_keys_values else None
        self.value_projection = nn.Linear(d_model, d_head * n_heads) if use_keys_values else None
        self.out_projection = nn.Linear(d_head * n_heads, d_model)

    @property
    def inner(self) -> nn.Module:
        """The inner attention block (owned or shared)."""
        shared = self.__dict__.get("_shared_inner")
        return shared[0] if shared is not None else self.inner_attention

    def forward(self, queries: Tensor, keys: Tensor, values: Tensor) -> Tensor:
        b, length, _ = queries.shape
        s = keys.shape[1]
        h = self.n_heads
        q = self.query_projection(queries).view(b, length, h, -1)
        if self.key_projection is None or self.value_projection is None:  # both or neither (use_keys_values)
            out = self.inner(q, q, q)
        else:
            k = self.key_projection(keys).view(b, s, h, -1)
            v = self.value_projection(values).view(b, s, h, -1)
            out = self.inner(q, k, v)
        return self.out_projection(out.reshape(b, length, -1))


class FullAttention(nn.Module):
    """Scaled dot-product attention softmax(QKᵀ/√E)·V with attention dropout (optionally causal)."""

    def __init__(self, causal: bool, dropout: float) -> None:
        super().__init__()
        self.causal = causal
        self.dropout = dropout

    def forward(self, queries: Tensor, keys: Tensor, values: Tensor) -> Tensor:
        out = F.scaled_dot_product_attention(
            queries.transpose(1, 2),
            keys.transpose(1, 2),
            values.transpose(1, 2),
            dropout_p=self.dropout if self.training else 0.0,
            is_causal=self.causal,
        )
        return out.transpose(1, 2)


class EncoderLayer(nn.Module):
    """Vanilla Transformer encoder layer (post-norm, position-wise 1×1 convolutions as FFN)."""

    def __init__(self, attention: AttentionLayer, d_model: int, d_ff: int, dropout: float, activation: str) -> None:
        super().__init__()
        self.attention = attention
        self.conv1 = nn.Conv1d(d_model, d_ff, kernel_size=1)
        self.conv2 = nn.Conv1d(d_ff, d_model, kernel_size=1)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.dropout = nn.Dropout(dropout)
        self.activation = activation_fn(activation)

    def forward(self, x: Tensor) -> Tensor:
        x = self.norm1(x + self.dropout(self.attention(x, x, x)))
        y = self.dropout(self.activation(self.conv1(x.transpose(1, 2))))
        y = self.dropout(self.conv2(y).transpose(1, 2))
        return self.norm2(x + y)


class DecoderLayer(nn.Module):
    """Vanilla Transformer decoder layer: masked self-attention, cross-attention, FFN (post-norm)."""

    def __init__(
        self,
        self_attention: AttentionLayer,
        cross_attention: AttentionLayer,
        d_model: int,
        d_ff: int,
        dropout: float,
        activation: str,
    ) -> None:
        super().__init__()
        self.self_attention = self_attention
        self.cross_attention = cross_attention
        self.conv1 = nn.Conv1d(d_model, d_ff, kernel_size=1)
        self.conv2 = nn.Conv1d(d_ff, d_model, kernel_size=1)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.norm3 = nn.LayerNorm(d_model)
        self.dropout = nn.Dropout(dropout)
        self.activation = activation_fn(activation)

    def forward(self, x: Tensor, cross: Tensor) -> Tensor:
        x = self.norm1(x + self.dropout(self.self_attention(x, x, x)))
        x = self.norm2(x + self.dropout(self.cross_attention(x, cross, cross)))
        y = self.dropout(self.activation(self.conv1(x.transpose(1, 2))))
        y = self.dropout(self.conv2(y).transpose(1, 2))
        return self.norm3(x + y)


class MovingAverage(nn.Module):
    """Moving average over time with edge replication, output length = input length.

    Odd kernels pad (k−1)/2 on both ends (the official padding); even kernels pad one
    sample more at the end instead of returning a shorter series.
    """

    def __init__(self, kernel_size: int) -> None:
        super().__init__()
        self.kernel_size = kernel_size
        self.avg = nn.AvgPool1d(kernel_size=kernel_size, stride=1, padding=0)

    def forward(self, x: Tensor) -> Tensor:
        front_n = (self.kernel_size - 1) // 2
        end_n = self.kernel_size - 1 - front_n
        front = x[:, :1, :].expand(-1, front_n, -1)
        end = x[:, -1:, :].expand(-1, end_n, -1)
        padded = torch.cat([front, x, end], dim=1)
        return self.avg(padded.transpose(1, 2)).transpose(1, 2)


class SeriesDecomposition(nn.Module):
    """Autoformer series decomposition: x → (seasonal = x − trend, trend = moving average of x)."""

    def __init__(self, kernel_size: int) -> None:
        super().__init__()
        self.moving_avg = MovingAverage(kernel_size)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        trend = self.moving_avg(x)
        return x - trend, trend


class SeasonalLayerNorm(nn.Module):
    """Autoformer's ``my_Layernorm``: LayerNorm over channels, then the time mean removed."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.layernorm = nn.LayerNorm(channels)

    def forward(self, x: Tensor) -> Tensor:
        x_hat = self.layernorm(x)
        return x_hat - x_hat.mean(dim=1, keepdim=True)


class DecompEncoderLayer(nn.Module):
    """Autoformer/FEDformer encoder layer: attention and FFN, each followed by a series
    decomposition that keeps only the seasonal part (no-bias 1×1 convolutions as FFN)."""

    def __init__(
        self, attention: nn.Module, d_model: int, d_ff: int, moving_avg: int, dropout: float, activation: str
    ) -> None:
        super().__init__()
        self.attention = attention
        self.conv1 = nn.Conv1d(d_model, d_ff, kernel_size=1, bias=False)
        self.conv2 = nn.Conv1d(d_ff, d_model, kernel_size=1, bias=False)
        self.decomp1 = SeriesDecomposition(moving_avg)
        self.decomp2 = SeriesDecomposition(moving_avg)
        self.dropout = nn.Dropout(dropout)
        self.activation = activation_fn(activation)

    def forward(self, x: Tensor) -> Tensor:
        x, _ = self.decomp1(x + self.dropout(self.attention(x, x, x)))
        y = self.dropout(self.activation(self.conv1(x.transpose(1, 2))))
        y = self.dropout(self.conv2(y).transpose(1, 2))
        seasonal, _ = self.decomp2(x + y)
        return seasonal


class DecompDecoderLayer(nn.Module):
    """Autoformer/FEDformer decoder layer: three decompositions; their trends are summed and
    projected d_model → c_trend by a circular Conv1d(kernel 3, no bias) as the trend residual."""

    def __init__(
        self,
        self_attention: nn.Module,
        cross_attention: nn.Module,
        d_model: int,
        c_trend: int,
        d_ff: int,
        moving_avg: int,
        dropout: float,
        activation: str,
    ) -> None:
        super().__init__()
        self.self_attention = self_attention
        self.cross_attention = cross_attention
        self.conv1 = nn.Conv1d(d_model, d_ff, kernel_size=1, bias=False)
        self.conv2 = nn.Conv1d(d_ff, d_model, kernel_size=1, bias=False)
        self.decomp1 = SeriesDecomposition(moving_avg)
        self.decomp2 = SeriesDecomposition(moving_avg)
        self.decomp3 = SeriesDecomposition(moving_avg)
        self.dropout = nn.Dropout(dropout)
        self.projection = nn.Conv1d(d_model, c_trend, kernel_size=3, padding=1, padding_mode="circular", bias=False)
        self.activation = activation_fn(activation)

    def forward(self, x: Tensor, cross: Tensor) -> tuple[Tensor, Tensor]:
        x, trend1 = self.decomp1(x + self.dropout(self.self_attention(x, x, x)))
        x, trend2 = self.decomp2(x + self.dropout(self.cross_attention(x, cross, cross)))
        y = self.dropout(self.activation(self.conv1(x.transpose(1, 2))))
        y = self.dropout(self.conv2(y).transpose(1, 2))
        x, trend3 = self.decomp3(x + y)
        residual_trend = self.projection((trend1 + trend2 + trend3).transpose(1, 2)).transpose(1, 2)
        return x, residual_trend


class DecompTransformer(nn.Module):
    """The Autoformer/FEDformer forecaster around given encoder/decoder layers.

    Decomposition init (Wu et al. 2021, §3.1): the input's seasonal part (last
    ``label_len`` steps, then ``target_win`` zeros) feeds the decoder; its trend (last
    ``label_len`` steps, then the window mean) seeds the trend accumulation. The decoder
    input therefore has ``label_len + target_win`` steps — the official code sliced
    ``[-label_len:]`` with label_len = 0, i.e. the whole window (FL + TL steps).
    Output = ``trend_projection``(trend, F_in → out) + projection(seasonal, d_model → out),
    last ``target_win`` steps.
    """

    def __init__(
        self,
        n_features: int,
        target_win: int,
        label_len: int,
        d_model: int,
        out_size: int,
        moving_avg: int,
        dropout: float,
        encoder_layers: Sequence[nn.Module],
        decoder_layers: Sequence[nn.Module],
    ) -> None:
        super().__init__()
        self.target_win = target_win
        self.label_len = label_len
        self.decomp = SeriesDecomposition(moving_avg)
        self.enc_embedding = DataEmbedding(n_features, d_model, 1, dropout, positional=False)
        self.dec_embedding = DataEmbedding(n_features, d_model, 1, dropout, positional=False)
        self.encoder_layers = nn.ModuleList(encoder_layers)
        self.encoder_norm = SeasonalLayerNorm(d_model)
        self.decoder_layers = nn.ModuleList(decoder_layers)
        self.decoder_norm = SeasonalLayerNorm(d_model)
        self.projection = nn.Linear(d_model, out_size)
        self.trend_projection = nn.Linear(n_features, out_size, bias=False)

    def forward(self, x: Tensor) -> Tensor:
        b, _, f = x.shape
        seasonal, trend = self.decomp(x)
        mean = x.mean(dim=1, keepdim=True).expand(b, self.target_win, f)
        zeros = x.new_zeros(b, self.target_win, f)
        start = x.shape[1] - self.label_len
        trend = torch.cat([trend[:, start:], mean], dim=1)
        seasonal = torch.cat([seasonal[:, start:], zeros], dim=1)

        enc = self.enc_embedding(x)
        for layer in self.encoder_layers:
            enc = layer(enc)
        enc = self.encoder_norm(enc)

        dec = self.dec_embedding(seasonal)
        for layer in self.decoder_layers:
            dec, residual_trend = layer(dec, enc)
            trend = trend + residual_trend
        out = self.projection(self.decoder_norm(dec)) + self.trend_projection(trend)
        return out[:, -self.target_win :, :]


def check_label_len(where: str, label_len: int, feature_win: int) -> None:
    """Raise unless 0 ≤ label_len ≤ feature_win."""
    if not (isinstance(label_len, int) and 0 <= label_len <= feature_win):
        raise FlapinvError(f"{where}.label_len: {label_len!r} must be in 0..feature_win ({feature_win})")


def log_count(factor: float, length: int) -> int:
    """⌊factor·ln L⌋ clamped to 1..L: Autoformer's top-k delay count, never zero (ln 1 = 0)."""
    return min(length, max(1, int(factor * math.log(length))))
