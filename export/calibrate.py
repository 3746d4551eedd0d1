"""Activation ranges for the C int8 kernel from the deployment form's intermediate tensors.

The same three methods as the ONNX int8 model: ``minmax`` (observed range), ``percentile``
(cut (100 − p)/2 % on each side, p = 99.999, onnxruntime's asymmetric percentile) and
``entropy`` (onnxruntime's KL-divergence histogram collector with 2048 bins / 128
quantized bins, as TensorRT). Note: ``quantize_static`` cannot pass a bin count, and its
entropy calibrator's default of 128 bins / 128 quantized bins leaves a single candidate
threshold, so for the ONNX int8 model entropy gives the min/max range. int16 tensors
always use the observed range: with 16 bits there is no need to clip.
"""

from __future__ import annotations

import contextlib
import io

import numpy as np

from flapinv.errors import FlapinvError
from flapinv.export.quantize import CALIBRATION_METHODS, PERCENTILE


def _entropy_range(values: np.ndarray) -> tuple[float, float]:
    from onnxruntime.quantization.calibrate import HistogramCollector

    collector = HistogramCollector(
        method="entropy", symmetric=False, num_bins=2048, num_quantized_bins=128, percentile=PERCENTILE, scenario="same"
    )
    with contextlib.redirect_stdout(io.StringIO()):
        collector.collect({"t": [values.astype(np.float32).ravel()]})
        lo, hi = collector.compute_collection_result()["t"][:2]
    return float(lo), float(hi)


def tensor_range(values: np.ndarray, method: str) -> tuple[float, float]:
    """(rmin, rmax) of ``values`` by calibration ``method`` (always containing 0)."""
    if method not in CALIBRATION_METHODS:
        raise FlapinvError(f"--calibration-method {method!r}: choose {', '.join(CALIBRATION_METHODS)}")
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0 or not np.isfinite(v).all():
        raise FlapinvError("calibration: an intermediate tensor is empty or not finite; check the calibration data")
    if method == "minmax":
        lo, hi = float(v.min()), float(v.max())
    elif method == "percentile":
        cut = (100.0 - PERCENTILE) / 2.0
        lo, hi = (float(x) for x in np.percentile(v, [cut, 100.0 - cut]))
    else:
        lo, hi = _entropy_range(v)
    return min(lo, 0.0), max(hi, 0.0)


def int16_scale(values: np.ndarray) -> float:
    """Symmetric int16 scale from the observed absolute maximum."""
    m = float(np.abs(np.asarray(values, dtype=np.float64)).max())
    return m / 32767.0 if m > 0 else 1.0
