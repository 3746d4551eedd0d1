"""ONNX int8: onnxruntime static QDQ quantization, per-channel weights, calibrated on training windows.

Quantized: every matrix product (MatMul/Gemm: DFT bases, projections, gate, GRU-cell and
attention products, heads) and the ops that only move data. Left in float, between
DequantizeLinear/QuantizeLinear pairs: the encoder GRU (onnxruntime has no int8 GRU), the
polar features (Sqrt, Div, Where), the elementwise Add/Mul/Sigmoid/Tanh and the Softmax.
Why not the elementwise ops too: with onnxruntime's default op set, the QDQ Softmax
rounds the 512-step attention weights to an int8 grid of max/255 and raised the test
median MAE of a quick-trained bench-air model by 34 % (MatMul/Gemm only: −0.1 %).
:func:`float_ops` lists exactly which nodes stay float. The C kernel has its own integer
GRU, softmax and features (``export/int8_model.py``).

As in the C kernel, the tensors that carry the input window's resolution (:func:`int16_tensors`:
the normalized, decimated window and the ASL output) are int16, symmetric: at int8 their step was
coarser than the force differences between neighbouring steady templates (docs/quantization.md §9).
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
QUANTIZED_OP_TYPES: tuple[str, ...] = ("MatMul", "Gemm", "Relu", "Reshape", "Transpose", "Squeeze", "Unsqueeze",
                                       "Slice", "Split", "Gather")
PERCENTILE = 99.999
STOP_OP_TYPES: tuple[str, ...] = ("MatMul", "Gemm", "GRU")
INVERSE_DFT = "asl.dft_inverse"


def int16_tensors(model: onnx.ModelProto) -> list[str]:
    """The activations that carry the input window's resolution, quantized to int16 (docs/quantization.md §9):
    every tensor reached from the graph input, and from the ASL inverse DFT's product, through
    operations other than a matrix product or the GRU — the normalized and decimated window, its
    transposes, the ASL output (with the skip added) and the decoder's last input row."""
    consumers: dict[str, list[onnx.NodeProto]] = {}
    for node in model.graph.node:
        for name in node.input:
            consumers.setdefault(name, []).append(node)
    seeds = [INPUT_NAME] + [n.output[0] for n in model.graph.node
                            if n.op_type == "MatMul" and INVERSE_DFT in n.input]
    found: list[str] = []
    todo = list(seeds)
    while todo:
        name = todo.pop(0)
        if name in found:
            continue
        found.append(name)
        todo += [o for n in consumers.get(name, []) if n.op_type not in STOP_OP_TYPES for o in n.output]
    return sorted(found)


class _WindowReader:
    """onnxruntime CalibrationDataReader over calibration windows, one batch-1 window per call."""

    def __init__(self, windows: np.ndarray) -> None:
        self.windows = windows.astype(np.float32)
        self.pos = 0

    def get_next(self) -> dict[str, np.ndarray] | None:
        if self.pos >= len(self.windows):
            return None
        self.pos += 1
        return {INPUT_NAME: self.windows[self.pos - 1:self.pos]}

    def rewind(self) -> None:
        self.pos = 0


def _method(name: str) -> Any:
    from onnxruntime.quantization import CalibrationMethod

    return {"minmax": CalibrationMethod.MinMax, "percentile": CalibrationMethod.Percentile,
            "entropy": CalibrationMethod.Entropy}[name]


def quantize_int8(fp32: onnx.ModelProto, calibration: np.ndarray, method: str,
                  metadata: dict[str, str]) -> onnx.ModelProto:
    """Static QDQ int8 (activations per tensor, asymmetric, the :func:`int16_tensors` int16 symmetric;
    weights per channel, symmetric). The int16 overrides raise the opset to 21 (16-bit QuantizeLinear)."""
    from onnxruntime.quantization import QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if method not in CALIBRATION_METHODS:
        raise FlapinvError(f"--calibration-method {method!r}: choose {', '.join(CALIBRATION_METHODS)}")
    extra: dict[str, Any] = {"WeightSymmetric": True, "ActivationSymmetric": False}
    extra["TensorQuantOverrides"] = {name: [{"quant_type": QuantType.QInt16, "symmetric": True}]
                                     for name in int16_tensors(fp32)}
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
                quantize_static(str(pre), str(out), _WindowReader(calibration), quant_format=QuantFormat.QDQ,
                                op_types_to_quantize=list(QUANTIZED_OP_TYPES), per_channel=True,
                                reduce_range=False, activation_type=QuantType.QInt8,
                                weight_type=QuantType.QInt8, calibrate_method=_method(method),
                                extra_options=extra)
            finally:
                logging.getLogger().setLevel(level)
        model = onnx.load(str(out))
    doc = (f"flapinv Seq2Seq(+ASL) int8 QDQ ({method} calibration on {len(calibration)} training windows); "
           "same input/output contract as the fp32 model.")
    return finalize(model, metadata, doc)


def float_ops(model: onnx.ModelProto) -> dict[str, Any]:
    """Which compute nodes of a QDQ model stay float: op types not quantized, or not fed by DequantizeLinear;
    and which activations are quantized to int16 (``int16_activations``).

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
    int16 = sorted(n.input[0] for n in model.graph.node
                   if n.op_type == "QuantizeLinear" and len(n.input) > 2 and n.input[2] in inits
                   and inits[n.input[2]].data_type == onnx.TensorProto.INT16)
    return {"quantized": dict(sorted(quantized.items())), "int16_activations": int16,
            "float": {k: len(v) for k, v in sorted(floating.items())},
            "float_nodes": {k: sorted(v) for k, v in sorted(floating.items())}}
