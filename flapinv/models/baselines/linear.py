"""Linear and NLinear (Zeng et al. 2023, "Are Transformers Effective for Time Series Forecasting?").

Linear: one Linear(H → target_win) over time, shared by all channels (one per channel with
``individual``). NLinear subtracts the (detached) last sample of the window first and adds
it back after the temporal layer, which makes the map shift-equivariant.

Adaptation to input/output widths: the papers forecast the input channels themselves
(F_in → F_in). The inverse problem maps F_in force channels to 3 angles, so — as the
official ASL code does — a channel-mixing Linear(F_in → 3) follows the temporal layer
whenever F_in ≠ 3 (identity when F_in = 3). Shapes: [B, H, F_in] → [B, target_win, 3].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from flapinv.models.baselines.layers import WindowModel, check_window

OUT_SIZE = 3


@dataclass
class LinearConfig:
    """``individual``: one temporal Linear per input channel instead of one shared by all."""

    individual: bool = False


@dataclass
class NLinearConfig(LinearConfig):
    """Same options as :class:`LinearConfig`."""


class LinearModel(WindowModel):
    """LTSF-Linear: temporal Linear(H → target_win) per channel, then channel mixing F_in → 3."""

    subtract_last = False

    def __init__(self, config: LinearConfig, n_features: int, feature_win: int, target_win: int, fs: float) -> None:
        super().__init__(type(self).__name__, config, n_features, feature_win, target_win)
        if config.individual:
            bound = 1.0 / math.sqrt(feature_win)
            self.weight = nn.Parameter(torch.empty(n_features, target_win, feature_win).uniform_(-bound, bound))
            self.bias = nn.Parameter(torch.empty(n_features, target_win).uniform_(-bound, bound))
            self.linear = None
        else:
            self.linear = nn.Linear(feature_win, target_win)
        self.channel_mixing = nn.Linear(n_features, OUT_SIZE) if n_features != OUT_SIZE else None

    def time_map(self, x: Tensor) -> Tensor:
        """The temporal part alone: x [B, H, F_in] → [B, target_win, F_in], channel by channel."""
        last = x[:, -1:, :].detach() if self.subtract_last else None
        if last is not None:
            x = x - last
        if self.linear is not None:
            y = self.linear(x.transpose(1, 2)).transpose(1, 2)
        else:
            y = torch.einsum("bhf,fth->btf", x, self.weight) + self.bias.T
        return y + last if last is not None else y

    def forward(self, x: Tensor) -> Tensor:
        """x [B, feature_win, F_in] → [B, target_win, 3]."""
        check_window(type(self).__name__, x, self.feature_win, self.n_features)
        y = self.time_map(x)
        return self.channel_mixing(y) if self.channel_mixing is not None else y


class NLinearModel(LinearModel):
    """LTSF-NLinear: Linear on the window minus its (detached) last sample, added back before mixing."""

    subtract_last = True
