"""ONNX fp32 export of the deployment form: opset 18, checked, shapes inferred, self-describing.

The graph is exported with the dynamo exporter (``torch.onnx.export(dynamo=True)``;
onnxscript ≥ 0.7.1 emits the GRU with ``linear_before_reset=1``, which the parity test
checks anyway) with a symbolic batch dimension ``batch``: an embedded target runs one window
(batch 1, the C kernel's contract), a host loop runs all the windows of a control period in one
call (:class:`flapinv.controller.inverse.OnnxInverse`). Producer fields and metadata are fixed
strings so the same run exported twice gives the same bytes.
"""

from __future__ import annotations

import contextlib
import io
import logging
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import onnx
import torch

from flapinv import __version__
from flapinv.errors import FlapinvError
from flapinv.export.deploy_model import DeployedSeq2Seq

if TYPE_CHECKING:
    from onnxruntime import InferenceSession

OPSET = 18
INPUT_NAME = "forces"
CONTRACT_KEY = "flapinv.contract"
"""Metadata key of the machine-readable deployment contract (JSON; ``flapinv.export.pipeline.contract``)."""
OUTPUT_NAME = "kinematics"
BATCH_DIM = "batch"
PRODUCER = "flapinv-export"


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence the exporter's progress prints, warnings and logging."""
    loggers = [logging.getLogger(n) for n in ("torch.onnx", "torch.export", "onnxscript", "torch._dynamo")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)


def finalize(model: onnx.ModelProto, metadata: dict[str, str], doc: str) -> onnx.ModelProto:
    """Fixed producer fields, sorted metadata, checker and strict shape inference."""
    model.producer_name = PRODUCER
    model.producer_version = __version__
    model.domain = "org.flapinv"
    model.model_version = 1
    model.doc_string = doc
    model.graph.name = "flapinv_seq2seq"
    del model.graph.metadata_props[:]  # the exporter's notes (range constraints vary from trace to trace)
    del model.metadata_props[:]
    for key in sorted(metadata):
        model.metadata_props.add(key=key, value=metadata[key])
    try:
        onnx.checker.check_model(model, full_check=True)
        model = onnx.shape_inference.infer_shapes(model, check_type=True, strict_mode=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as exc:
        raise FlapinvError(f"ONNX export failed the checker ({str(exc).splitlines()[0]}); please report") from None
    return model


def export_fp32(model: DeployedSeq2Seq, metadata: dict[str, str]) -> onnx.ModelProto:
    """The deployment form as an ONNX model with input ``forces`` [batch, H, F] and output
    ``kinematics`` [batch, T, 3] (traced at batch 2, so no step specializes to one window)."""
    example = torch.zeros(2, model.feature_win, model.n_features)
    with _quiet():
        program = torch.onnx.export(
            model,
            (example,),
            dynamo=True,
            opset_version=OPSET,
            verbose=False,
            optimize=True,
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_shapes=({0: torch.export.Dim(BATCH_DIM, min=1, max=65536)},),
            external_data=False,
        )
    if program is None:
        raise FlapinvError("ONNX export returned no program (torch.onnx.export with dynamo=True); please report")
    proto = program.model_proto
    doc = (
        "flapinv Seq2Seq(+ASL) deployment form: raw forces in sensor units (window in model order, see "
        "metadata flapinv.window_order) -> kinematics in radians."
    )
    return finalize(proto, metadata, doc)


def save(model: onnx.ModelProto, path: Path) -> None:
    """Serialize deterministically (single file, no external data)."""
    Path(path).write_bytes(model.SerializeToString(deterministic=True))


def make_session(path_or_bytes: Path | bytes, threads: int = 1, optimized: bool = False) -> InferenceSession:
    """The one onnxruntime CPU session factory: ``threads`` intra-op threads, one inter-op
    thread, worker spinning off (no pool busy-waits on the other core after a run, against a
    control loop), quiet. Graph optimizations are off by default (the export's parity oracle runs
    the graph as written) and on with ``optimized`` (the control loop and the bridge, where
    speed matters and the graph is the same), except onnxruntime's QDQ fusion: on the int8 model's
    int16 activations it does not keep the values of the QDQ graph (onnxruntime 1.32: the
    controller's int8 quad hover wrench error 0.0033 with it, 0.0007 without;
    docs/quantization.md §9)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
    if not optimized:
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    opts.add_session_config_entry("session.disable_quant_qdq", "1")
    opts.log_severity_level = 3
    src = path_or_bytes if isinstance(path_or_bytes, bytes) else str(path_or_bytes)
    return ort.InferenceSession(src, sess_options=opts, providers=["CPUExecutionProvider"])


def run_session(session: InferenceSession, windows: np.ndarray) -> np.ndarray:
    """Batch-1 onnxruntime inference over windows [N, H, F] → [N, T, 3]."""
    outs = [
        session.run([OUTPUT_NAME], {INPUT_NAME: windows[i : i + 1].astype(np.float32)})[0] for i in range(len(windows))
    ]
    return np.concatenate(outs)


def op_histogram(model: onnx.ModelProto) -> dict[str, int]:
    """Count of nodes per op type in the main graph."""
    counts: dict[str, int] = {}
    for node in model.graph.node:
        counts[node.op_type] = counts.get(node.op_type, 0) + 1
    return dict(sorted(counts.items()))
