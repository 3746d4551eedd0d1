"""Load-cell error augmentation of training windows: offsets, drift ramps, noise and gain errors.

Why: a load cell's tare drifts by millimewtons over an event (bench-air draws 1–5 mN per cell),
so a window's mean level is partly sensor error; a model that reads the stroke amplitude off the
mean (the learned controller's Φ̂ moved by up to 7° under a 2 mN drift) flies the drift. Adding
the same kind of error to the training windows — a constant offset and a linear ramp per channel,
drawn per window — teaches it to read the waveform instead. The labels are untouched (the
kinematics do not change with the sensor's error), so the augmentation respects the physics.

Per window and force channel: offset ~ U(−``augment_offset``, +``augment_offset``) and a ramp
from 0 at the oldest sample to U(−``augment_ramp``, +``augment_ramp``) at the newest, in sensor
units (N), divided by the features normalizer's scale (the windows are normalized); a gain error
g ~ U(1 − ``augment_gain``, 1 + ``augment_gain``) applied to the raw reading (a miscalibrated
cell); white noise of standard deviation ``augment_noise`` (N) per sample. Draws come from a
generator seeded by (seed, epoch, batch) for the whole global batch, so a run — a resumed run, and
a data-parallel run whose ranks each take rows of the batch — is deterministic.
"""

from __future__ import annotations

import numpy as np

from flapinv.data.normalize import Normalizer
from flapinv.errors import FlapinvError

Array = np.ndarray


class SensorAugment:
    """Adds offsets and ramps (sensor units ``offset``, ``ramp``) to normalized windows [B, H, F]
    whose rows are in time order, newest first when ``reverse_input``."""

    def __init__(
        self,
        offset: float,
        ramp: float,
        normalizer: Normalizer,
        feature_win: int,
        reverse_input: bool,
        seed: int,
        noise: float = 0.0,
        gain: float = 0.0,
    ) -> None:
        self.offset, self.ramp, self.seed = float(offset), float(ramp), int(seed)
        self.noise, self.gain = float(noise), float(gain)
        if not self.active:
            return
        if normalizer.per_event or normalizer.scale is None or normalizer.shift is None:
            raise FlapinvError(
                "config: augment_offset/augment_ramp/augment_noise/augment_gain need a global "
                "features normalizer (features_global_normalizer = true)"
            )
        self.inv_scale = (1.0 / np.asarray(normalizer.scale, dtype=np.float64)).astype(np.float32)
        self.shift_n = (
            np.asarray(normalizer.shift, dtype=np.float64) / np.asarray(normalizer.scale, dtype=np.float64)
        ).astype(np.float32)
        shape = np.linspace(0.0, 1.0, feature_win, dtype=np.float32)
        self.shape = (shape[::-1] if reverse_input else shape)[None, :, None].copy()

    @property
    def active(self) -> bool:
        return self.offset > 0 or self.ramp > 0 or self.noise > 0 or self.gain > 0

    def __call__(
        self, x: Array, epoch: int, batch: int, rows: slice | None = None, batch_len: int | None = None
    ) -> Array:
        """``x`` with this batch's drawn sensor errors (a new array).

        ``x`` holds rows ``rows`` of a global batch of ``batch_len`` windows (default: all of it).
        """
        rng = np.random.default_rng([self.seed, epoch, batch])
        rows = rows or slice(0, x.shape[0])
        b = batch_len or x.shape[0]
        _, h, f = x.shape
        off = rng.uniform(-self.offset, self.offset, (b, 1, f)).astype(np.float32)[rows]
        end = rng.uniform(-self.ramp, self.ramp, (b, 1, f)).astype(np.float32)[rows]
        out = x + (off + end * self.shape) * self.inv_scale
        if self.gain > 0:  # g·raw in normalized units: g·x + (g − 1)·shift/scale
            g = rng.uniform(1.0 - self.gain, 1.0 + self.gain, (b, 1, f)).astype(np.float32)[rows]
            out = g * out + (g - 1.0) * self.shift_n
        if self.noise > 0:
            noise = rng.standard_normal((b, h, f), dtype=np.float32)[rows]
            out = out + noise * (self.noise * self.inv_scale)
        return out
