"""Deployment form and ONNX fp32 export: plain ops equal the training model; the ONNX is valid and self-describing."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
import torch

from flapinv.data.normalize import Normalizer
from flapinv.errors import FlapinvError
from flapinv.export import onnx_export
from flapinv.export.deploy_model import deploy, dft_bases, reference_predict, run_deployed
from flapinv.models.registry import build_model

SMALL = {"enc_embedding_size": 6, "enc_hidden_size": 12, "dec_embedding_size": 5, "dec_hidden_size": 9}
VARIANTS = {
    "paper": {},
    "per_bin_freqs_nyquist": {"asl": {"per_freq_layer": True, "use_freqs": True, "freq_threshold": 0}},
    "no_gate_no_skip_csd": {"asl": {"gate": False, "skip": False, "cross_spectral_density": True}},
    "deep_bidir_heads": {
        "enc_num_layers": 2,
        "enc_bidirectional": True,
        "attention_heads": 3,
        "positional_encoding": True,
        "concat_asl": True,
    },
    "no_asl": {"use_asl": False},
}


def normalizers(rng: np.random.Generator, n_features: int = 4) -> tuple[Normalizer, Normalizer]:
    f = Normalizer("zscore").fit([rng.normal(3.0, 2.0, (200, n_features))])
    t = Normalizer("zscore").fit([rng.normal(0.1, 0.5, (200, 3))])
    return f, t


def random_model(opts: dict, seed: int = 0, window: int = 48, target_win: int = 2, fs: float = 1000.0):
    torch.manual_seed(seed)
    return build_model("seq2seq", {**SMALL, **opts}, 4, window, target_win, fs).eval()


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_deployment_form_matches_training_model(name: str) -> None:
    rng = np.random.default_rng(1)
    fnorm, tnorm = normalizers(rng)
    model = random_model(VARIANTS[name])
    windows = rng.normal(3.0, 2.0, (24, 48, 4)).astype(np.float32)
    ref = reference_predict(model, fnorm, tnorm, windows)
    out = run_deployed(deploy(model, fnorm, tnorm), windows)
    assert out.shape == (24, 2, 3)
    assert np.abs(out - ref).max() <= 1e-5


@pytest.mark.parametrize("h", [31, 32])
def test_dft_bases_equal_torch_rfft_and_irfft(h: int) -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(3, h))
    nf = h // 2 + 1
    fwd, inv = dft_bases(h, nf)
    spec = np.fft.rfft(x, norm="ortho")
    assert np.allclose(x @ fwd[:, :nf], spec.real, atol=1e-12)
    assert np.allclose(x @ fwd[:, nf:], spec.imag, atol=1e-12)
    assert np.allclose(np.concatenate([spec.real, spec.imag], 1) @ inv, x, atol=1e-12)
    low = 5
    fwd5, inv5 = dft_bases(h, low)
    kept = spec.copy()
    kept[:, low:] = 0
    assert np.allclose((x @ fwd5) @ inv5, np.fft.irfft(kept, n=h, norm="ortho"), atol=1e-12)


def test_zero_window_takes_the_guarded_phase() -> None:
    rng = np.random.default_rng(3)
    fnorm, tnorm = normalizers(rng)
    model = random_model({})
    d = deploy(model, fnorm, tnorm)
    zero_norm = np.broadcast_to(fnorm.shift.astype(np.float32), (1, 48, 4)).copy()
    taps: dict = {}
    with torch.inference_mode():
        d(torch.from_numpy(zero_norm), taps)
    assert np.isfinite(taps["asl_hidden"].numpy()).all()


def test_unsupported_options_are_one_line_errors() -> None:
    rng = np.random.default_rng(4)
    fnorm, tnorm = normalizers(rng)
    with pytest.raises(FlapinvError, match="complexify"):
        deploy(random_model({"asl": {"complexify": True, "per_freq_layer": True}}), fnorm, tnorm)
    with pytest.raises(FlapinvError, match="phase_encoding"):
        deploy(random_model({"asl": {"phase_encoding": "angle"}}), fnorm, tnorm)
    per_event = Normalizer("zscore", global_normalizer=False).fit([rng.normal(size=(10, 4))])
    with pytest.raises(FlapinvError, match="per-event"):
        deploy(random_model({}), per_event, tnorm)


@pytest.fixture(scope="module")
def onnx_model() -> tuple[onnx.ModelProto, torch.nn.Module, Normalizer, Normalizer]:
    rng = np.random.default_rng(5)
    fnorm, tnorm = normalizers(rng)
    model = random_model(VARIANTS["per_bin_freqs_nyquist"], seed=5)
    proto = onnx_export.export_fp32(deploy(model, fnorm, tnorm), {"flapinv.output_units": "rad", "b": "c"})
    return proto, model, fnorm, tnorm


@pytest.mark.slow
def test_onnx_fp32_is_valid_opset17plus_with_metadata(onnx_model) -> None:
    proto, *_ = onnx_model
    onnx.checker.check_model(proto, full_check=True)
    assert max(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx")) >= 17
    assert proto.producer_name == onnx_export.PRODUCER
    meta = {p.key: p.value for p in proto.metadata_props}
    assert meta == {"b": "c", "flapinv.output_units": "rad"}
    ops = {n.op_type for n in proto.graph.node}
    assert "GRU" in ops and "DFT" not in ops and "Einsum" not in ops
    (inp,), (out,) = proto.graph.input, proto.graph.output
    assert inp.name == onnx_export.INPUT_NAME and out.name == onnx_export.OUTPUT_NAME
    assert [d.dim_param or d.dim_value for d in inp.type.tensor_type.shape.dim] == [onnx_export.BATCH_DIM, 48, 4]
    assert [d.dim_param or d.dim_value for d in out.type.tensor_type.shape.dim] == [onnx_export.BATCH_DIM, 2, 3]
    assert all(vi.type.tensor_type.HasField("shape") for vi in proto.graph.value_info)


@pytest.mark.slow
def test_onnxruntime_matches_pytorch_within_1e_5(onnx_model) -> None:
    proto, model, fnorm, tnorm = onnx_model
    rng = np.random.default_rng(6)
    windows = rng.normal(3.0, 2.0, (16, 48, 4)).astype(np.float32)
    session = onnx_export.make_session(proto.SerializeToString())
    out = onnx_export.run_session(session, windows)
    assert np.abs(out - reference_predict(model, fnorm, tnorm, windows)).max() <= 1e-5


@pytest.mark.slow
def test_onnx_batches_give_each_window_the_same_bits(onnx_model) -> None:
    """The symbolic batch: a window's output is the same in any batch of two or more, whatever its
    batch-mates and their order (what the controller's exact result cache relies on), and within
    1e-6 rad of its batch-1 run."""
    proto, *_ = onnx_model
    rng = np.random.default_rng(8)
    windows = rng.normal(3.0, 2.0, (9, 48, 4)).astype(np.float32)
    session = onnx_export.make_session(proto.SerializeToString(), optimized=True)

    def run(x: np.ndarray) -> np.ndarray:
        return session.run(None, {onnx_export.INPUT_NAME: np.ascontiguousarray(x)})[0]

    full = run(windows)
    for rows in ([3, 3], [0, 1], [8, 2, 5], [1, 0, 2, 3, 4, 5, 6, 7, 8][::-1]):
        np.testing.assert_array_equal(run(windows[rows]), full[rows])
    single = onnx_export.run_session(session, windows)
    assert np.abs(single - full).max() <= 1e-6


@pytest.mark.slow
def test_onnx_export_is_byte_identical(onnx_model) -> None:
    proto, model, fnorm, tnorm = onnx_model
    again = onnx_export.export_fp32(deploy(model, fnorm, tnorm), {"flapinv.output_units": "rad", "b": "c"})
    assert again.SerializeToString(deterministic=True) == proto.SerializeToString(deterministic=True)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["minmax", "percentile", "entropy"])
def test_onnx_int8_quantizes_matmuls_and_reports_float_ops(onnx_model, method: str) -> None:
    from flapinv.export import quantize

    proto, model, fnorm, tnorm = onnx_model
    rng = np.random.default_rng(7)
    windows = rng.normal(3.0, 2.0, (12, 48, 4)).astype(np.float32)
    q = quantize.quantize_int8(proto, windows[:8], method, {"k": "v"})
    ops = quantize.float_ops(q)
    assert ops["quantized"].get("MatMul", 0) + ops["quantized"].get("Gemm", 0) > 0
    assert {"GRU", "Softmax", "Sqrt"} <= set(ops["float"])
    assert set(ops["activations"]) == {"int16"} and ops["activations"]["int16"] > 0  # the 16x8 scheme of the C kernel
    assert set(ops["weights"]) <= {"int8", "int32"} and ops["weights"].get("int8", 0) > 0  # int32: biases
    assert {p.key: p.value for p in q.metadata_props} == {"k": "v"}
    out = onnx_export.run_session(onnx_export.make_session(q.SerializeToString()), windows)
    ref = reference_predict(model, fnorm, tnorm, windows)
    assert np.isfinite(out).all() and np.abs(out - ref).mean() < 0.5 * np.abs(ref - ref.mean(0)).mean()
    # the control loop's optimized session computes the QDQ graph's values (no QDQ fusion)
    fast = onnx_export.run_session(onnx_export.make_session(q.SerializeToString(), optimized=True), windows)
    assert np.abs(fast - out).max() <= 1e-5
