"""The under-trained control model of a config: what a closed-loop benchmark must tell apart.

A closed loop that flies a model through corrections fitted on the plant can make any monotone
model fly like the lookup table; then the loop measures the corrections, not the model. Every
closed-loop benchmark therefore also flies the same config trained for one epoch on 1/256 of its
training windows (same seed, data and split) through the same chain and reports the ratio of the
two: a chain whose control flies within :data:`NOT_IN_LOOP_RATIO` of the trained model does not
have the model in the loop.
"""

from __future__ import annotations

import dataclasses

from flapinv.train.config import TrainConfig

CONTROL_EPOCHS = 1
CONTROL_STRIDE = 256
NOT_IN_LOOP_RATIO = 2.0
"""A control whose error is below this multiple of the trained model's: "model not in the loop"."""


def control_config(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` trained for :data:`CONTROL_EPOCHS` epoch on 1/:data:`CONTROL_STRIDE` of its training
    windows (no warm-up, no early stopping to speak of, and its last step's weights: over so few
    steps a moving average of the weights would stay near their initial values and make the control
    weaker than under-trained); everything else, the seed included, kept."""
    return dataclasses.replace(
        cfg,
        n_epochs=CONTROL_EPOCHS,
        stride=CONTROL_STRIDE,
        warmup_epochs=0.0,
        patience=CONTROL_EPOCHS,
        ema_decay=0.0,
    )


def in_the_loop(trained: float, control: float) -> tuple[float, str]:
    """The control/trained ratio of an error metric and its verdict ("model in the loop" or
    "model not in the loop")."""
    ratio = control / trained if trained > 0 else float("inf")
    return ratio, "model in the loop" if ratio >= NOT_IN_LOOP_RATIO else "model not in the loop"
