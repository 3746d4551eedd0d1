"""ONNX int8: onnxruntime static QDQ quantization, per-channel int8 weights and int16 activations
(the "16x8" scheme of the C kernel), calibrated on training windows.

Quantized: every matrix product (MatMul/Gemm: DFT bases, projections, gate, GRU-cell and
attention products, heads) and the ops that only move data. Left in float, between
DequantizeLinear/QuantizeLinear pairs: the encoder GRU (onnxruntime has no int8 GRU), the
polar features (Sqrt, Div, Where), the elementwise Add/Mul/Sigmoid/Tanh and the Softmax.
Why not the elementwise ops too: with onnxruntime's default op set, the QDQ Softmax
rounds the 512-step attention weights to an int8 grid of max/255 and raised the test
median MAE of a quick-trained bench-air model by 34 % (MatMul/Gemm only: −0.1 %).
:func:`float_ops` lists exactly which nodes stay float. The C kernel has its own integer
GRU, softmax and features (``export/int8_model.py``).

Activations are int16 (symmetric), as in the C kernel: at int8 the input step was coarser than the
force differences between neighbouring steady templates, and every further int8 tensor added its
own steps to the decoded amplitude (docs/quantization.md §9). onnxruntime's 16-bit QuantizeLinear
needs opset 21, to which ``quantize_static`` raises the model.
"""

from __future__ import annotations

import contextlib
import io
import logging
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import onnx

from flapinv.errors import FlapinvError
from flapinv.export.onnx_export import INPUT_NAME, finalize

CALIBRATION_METHODS: tuple[str, ...] = ("minmax", "percentile", "entropy")
QUANTIZED_OP_TYPES: tuple[str, ...] = (
    "MatMul",
    "Gemm",
    "Relu",
    "Reshape",
    "Transpose",
    "Squeeze",
    "Unsqueeze",
    "Slice",
    "Split",
    "Gather",
)
PERCENTILE = 99.999


class _WindowReader:
    """onnxruntime CalibrationDataReader over calibration windows, one batch-1 window per call."""

    def __init__(self, windows: np.ndarray) -> None:
        self.windows = windows.astype(np.float32)
        self.pos = 0

    def get_next(self) -> dict[str, np.ndarray] | None:
        if self.pos >= len(self.windows):
            return None
        self.pos += 1
        return {INPUT_NAME: self.windows[self.pos - 1 : self.pos]}

    def rewind(self) -> None:
        self.pos = 0


def _method(name: str) -> Any:
    from onnxruntime.quantization import CalibrationMethod

    return {
        "minmax": CalibrationMethod.MinMax,
        "percentile": CalibrationMethod.Percentile,
        "entropy": CalibrationMethod.Entropy,
    }[name]


def quantize_int8(
    fp32: onnx.ModelProto, calibration: np.ndarray, method: str, metadata: dict[str, str]
) -> onnx.ModelProto:
    """Static QDQ: int16 activations per tensor, symmetric; int8 weights per channel, symmetric."""
    from onnxruntime.quantization import QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if method not in CALIBRATION_METHODS:
        raise FlapinvError(f"--calibration-method {method!r}: choose {', '.join(CALIBRATION_METHODS)}")
    extra: dict[str, bool | float] = {"WeightSymmetric": True, "ActivationSymmetric": True}
    if method == "percentile":
        extra["CalibPercentile"] = PERCENTILE
        extra["CalibTensorRangeSymmetric"] = False
    with tempfile.TemporaryDirectory(prefix="flapinv-quant-") as tmp:
        src, pre, out = Path(tmp) / "fp32.onnx", Path(tmp) / "pre.onnx", Path(tmp) / "int8.onnx"
        src.write_bytes(fp32.SerializeToString(deterministic=True))
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            level = logging.getLogger().level
            logging.getLogger().setLevel(logging.ERROR)
            try:
                quant_pre_process(str(src), str(pre), skip_optimization=True)
                quantize_static(
                    str(pre),
                    str(out),
                    _WindowReader(calibration),
                    quant_format=QuantFormat.QDQ,
                    op_types_to_quantize=list(QUANTIZED_OP_TYPES),
                    per_channel=True,
                    reduce_range=False,
                    activation_type=QuantType.QInt16,
                    weight_type=QuantType.QInt8,
                    calibrate_method=_method(method),
                    extra_options=extra,
                )
            finally:
                logging.getLogger().setLevel(level)
        model = onnx.load(str(out))
    doc = (
        f"flapinv Seq2Seq(+ASL) QDQ, int8 weights and int16 activations ({method} calibration on "
        f"{len(calibration)} training windows); same input/output contract as the fp32 model."
    )
    return finalize(model, metadata, doc)


def float_ops(model: onnx.ModelProto) -> dict[str, Any]:
    """Which compute nodes of a QDQ model stay float: op types not quantized, or not fed by DequantizeLinear;
    and the stored types of the quantized activations and weights (``activations``, ``weights``: counts
    of QuantizeLinear / stored-weight DequantizeLinear nodes by integer type).

    int8 = a node of :data:`QUANTIZED_OP_TYPES` whose inputs all come from DequantizeLinear
    (weights included). Everything else computes in float on dequantized values (with the
    session's optimizations off, as in the parity run; higher levels may fuse a few more).
    """
    producers = {o: n for n in model.graph.node for o in n.output}
    inits = {i.name: i for i in model.graph.initializer}
    quantized: dict[str, int] = {}
    floating: dict[str, list[str]] = {}
    for node in model.graph.node:
        if node.op_type in ("QuantizeLinear", "DequantizeLinear", "Constant"):
            continue
        fed = [producers[i].op_type == "DequantizeLinear" for i in node.input if i in producers]
        int8 = node.op_type in QUANTIZED_OP_TYPES and bool(fed) and all(fed)
        if int8:
            quantized[node.op_type] = quantized.get(node.op_type, 0) + 1
        else:
            floating.setdefault(node.op_type, []).append(node.name)
    stored: dict[str, dict[str, int]] = {"activations": {}, "weights": {}}
    for node in model.graph.node:
        if node.op_type == "QuantizeLinear" and len(node.input) > 2 and node.input[2] in inits:
            kind = "weights" if node.input[0] in inits else "activations"
            name = onnx.TensorProto.DataType.Name(inits[node.input[2]].data_type).lower()
            stored[kind][name] = stored[kind].get(name, 0) + 1
        elif node.op_type == "DequantizeLinear" and node.input[0] in inits:
            name = onnx.TensorProto.DataType.Name(inits[node.input[0]].data_type).lower()
            stored["weights"][name] = stored["weights"].get(name, 0) + 1
    return {
        "quantized": dict(sorted(quantized.items())),
        **stored,
        "float": {k: len(v) for k, v in sorted(floating.items())},
        "float_nodes": {k: sorted(v) for k, v in sorted(floating.items())},
    }
