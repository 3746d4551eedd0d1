"""Models: the paper's Seq2Seq with the Adaptive Spectrum Layer, and the model registry."""

from flapinv.models.asl import AdaptiveSpectrumLayer, ASLConfig, retained_bins
from flapinv.models.registry import MODEL_REGISTRY, build_model, count_parameters, model_config_from_dict
from flapinv.models.seq2seq import Seq2Seq, Seq2SeqConfig

__all__ = [
    "MODEL_REGISTRY",
    "AdaptiveSpectrumLayer",
    "ASLConfig",
    "Seq2Seq",
    "Seq2SeqConfig",
    "build_model",
    "model_config_from_dict",
    "count_parameters",
    "retained_bins",
]
