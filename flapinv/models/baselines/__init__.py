"""Baseline inverse models of the paper's comparison, each [B, H, F_in] → [B, target_win, 3].

Linear and NLinear (Zeng et al. 2023), the vanilla Transformer, Autoformer (Wu et al.
2021), FEDformer (Zhou et al. 2022) and Informer (Zhou et al. 2021), written from their
papers in the structure of the LTSF-Linear code used by the official ASL repository.
Seq2Seq without ASL is ``seq2seq`` with ``use_asl = false``. ``BASELINE_REGISTRY`` has the
``MODEL_REGISTRY`` form ``{name: (ConfigDataclass, ModelClass)}``.
"""

from __future__ import annotations

from torch import nn

from flapinv.models.baselines.autoformer import AutoCorrelation, AutoformerConfig, AutoformerModel
from flapinv.models.baselines.fedformer import FEDformerConfig, FEDformerModel, FourierBlock, FourierCrossAttention
from flapinv.models.baselines.informer import InformerConfig, InformerModel, ProbAttention, prob_sample_count
from flapinv.models.baselines.linear import LinearConfig, LinearModel, NLinearConfig, NLinearModel
from flapinv.models.baselines.transformer import TransformerConfig, TransformerModel

BASELINE_REGISTRY: dict[str, tuple[type, type[nn.Module]]] = {
    "linear": (LinearConfig, LinearModel),
    "nlinear": (NLinearConfig, NLinearModel),
    "transformer": (TransformerConfig, TransformerModel),
    "autoformer": (AutoformerConfig, AutoformerModel),
    "fedformer": (FEDformerConfig, FEDformerModel),
    "informer": (InformerConfig, InformerModel),
}

__all__ = [
    "BASELINE_REGISTRY",
    "AutoCorrelation",
    "AutoformerConfig",
    "AutoformerModel",
    "FEDformerConfig",
    "FEDformerModel",
    "FourierBlock",
    "FourierCrossAttention",
    "InformerConfig",
    "InformerModel",
    "LinearConfig",
    "LinearModel",
    "NLinearConfig",
    "NLinearModel",
    "ProbAttention",
    "TransformerConfig",
    "TransformerModel",
    "prob_sample_count",
]
