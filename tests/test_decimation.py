"""Decimating front end: anti-aliasing, window arithmetic, streaming = batch, export parity."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from flapinv.data.normalize import Normalizer
from flapinv.errors import FlapinvError
from flapinv.export import c_emitter, c_harness, golden
from flapinv.export.deploy_model import capture_taps, deploy, reference_predict, run_deployed
from flapinv.export.frontend import model_windows
from flapinv.export.int8_model import build_int_model
from flapinv.export.onnx_export import export_fp32, make_session, run_session
from flapinv.models.decimation import (
    DecimatedModel,
    DecimatingFrontEnd,
    DecimationConfig,
    design_lowpass,
    gain_db,
    model_window,
    resolve_taps,
)
from flapinv.models.registry import build_model

needs_gcc = pytest.mark.skipif(not c_harness.have_compiler("gcc"), reason="no host C compiler")
FS = 5000.0
STOPBAND_DB = -40.0  # stated attenuation at and above the decimated Nyquist (default design)
SMALL = {
    "enc_embedding_size": 6,
    "enc_hidden_size": 12,
    "dec_embedding_size": 5,
    "dec_hidden_size": 9,
    "asl": {"freq_threshold": 150.0},
}


@pytest.mark.parametrize("factor", [2, 5, 10, 20])
def test_default_filter_attenuates_tones_above_the_new_nyquist(factor: int) -> None:
    cfg = DecimationConfig(factor=factor)
    taps = resolve_taps(cfg, 512)
    fe = DecimatingFrontEnd(cfg, 1, 512, FS)
    nyquist = FS / (2 * factor)
    # the design response over the whole stopband …
    assert gain_db(fe.fir.numpy(), np.linspace(nyquist, FS / 2, 4000), FS).max() <= STOPBAND_DB
    # … and real tones through the strided module: 1.3× the new Nyquist (it would fold into the
    # band) is attenuated, a passband tone comes out as the same sinusoid delayed by (taps − 1)/2
    t = np.arange(512) / FS
    centers = (np.arange(fe.model_win) * factor + (taps - 1) / 2) / FS
    for f_tone in (1.3 * nyquist, 0.1 * nyquist):
        x = torch.tensor(np.sin(2 * np.pi * f_tone * t), dtype=torch.float32)[None, :, None]
        y = fe(x)[0, :, 0].numpy()
        if f_tone > nyquist:
            assert 20 * np.log10(np.abs(y).max()) <= STOPBAND_DB, (factor, taps, f_tone)
        else:
            assert np.abs(y - np.sin(2 * np.pi * f_tone * centers)).max() <= 0.02, (factor, taps, f_tone)


def test_filter_is_symmetric_with_unit_dc_gain() -> None:
    h = design_lowpass(82, 10, 0.6)
    assert h.dtype == np.float32 and np.array_equal(h, h[::-1])
    assert abs(float(h.astype(np.float64).sum()) - 1.0) < 1e-6


def test_window_arithmetic_and_taps_errors() -> None:
    cfg = DecimationConfig(factor=10)
    assert resolve_taps(cfg, 512) == 82 and model_window(cfg, 512) == 44
    assert model_window(DecimationConfig(factor=1), 512) == 512
    assert model_window(DecimationConfig(factor=10, taps=42), 512) == 48
    with pytest.raises(FlapinvError, match="taps = 52 or 0"):
        resolve_taps(DecimationConfig(factor=10, taps=45), 512)
    with pytest.raises(FlapinvError, match="shorter than the"):
        resolve_taps(cfg, 60)
    with pytest.raises(FlapinvError, match="cutoff"):
        DecimationConfig(factor=4, cutoff=float("nan"))


def test_registry_builds_the_inner_model_at_the_decimated_rate() -> None:
    m = build_model("seq2seq", {**SMALL, "decimation": {"factor": 10}}, 4, 512, 1, FS)
    assert isinstance(m, DecimatedModel)
    assert m.model.feature_win == 44 and m.model.fs == 500.0
    # ASL bins from the decimated rate: k · 500/44 Hz ≤ 150 Hz → k ≤ 13
    assert m.model.asl.n_bins == 14
    assert m(torch.zeros(3, 512, 4)).shape == (3, 1, 3)
    with pytest.raises(FlapinvError, match="target_win = 1"):
        build_model("seq2seq", {**SMALL, "decimation": {"factor": 10}}, 4, 512, 2, FS)
    with pytest.raises(FlapinvError, match="decimation: unknown key"):
        build_model("seq2seq", {**SMALL, "decimation": {"rate": 10}}, 4, 512, 1, FS)


def test_frontend_does_not_depend_on_row_order() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, 172, 3)).astype(np.float32)
    fe = DecimatingFrontEnd(DecimationConfig(factor=5), 3, 172, FS)
    fwd = fe(torch.from_numpy(x)).numpy()
    rev = fe(torch.from_numpy(x[:, ::-1].copy())).numpy()[:, ::-1]
    np.testing.assert_allclose(fwd, rev, atol=1e-6)


@pytest.mark.parametrize("reverse_input", [True, False])
def test_numpy_frontend_matches_the_torch_module(reverse_input: bool) -> None:
    rng = np.random.default_rng(1)
    fe = DecimatingFrontEnd(DecimationConfig(factor=8), 4, 256, FS)
    x = rng.normal(2.0, 3.0, size=(7, 256, 4)).astype(np.float32)
    from flapinv.export.frontend import decimate_windows

    np.testing.assert_allclose(
        decimate_windows(fe.fir.numpy(), 8, x, reverse_input), fe(torch.from_numpy(x)).numpy(), atol=2e-6
    )


class DecimatedExport:
    """A random-init decimating model, its deployment form, int8 model and compiled C."""

    H_RAW, F = 172, 4  # factor 5, auto taps 42 → 27 model steps

    def __init__(self, root: Path, reverse_input: bool = True, remove_mean: bool = False) -> None:
        rng = np.random.default_rng(3)
        self.reverse_input = reverse_input
        self.fnorm = Normalizer("zscore").fit([rng.normal(3.0, 2.0, (400, self.F))])
        self.tnorm = Normalizer("zscore").fit([rng.normal(0.1, 0.5, (400, 3))])
        torch.manual_seed(3)
        decimation = {"factor": 5, "remove_mean": remove_mean}
        self.model = build_model("seq2seq", {**SMALL, "decimation": decimation}, self.F, self.H_RAW, 1, FS).eval()
        self.deployed = deploy(self.model, self.fnorm, self.tnorm)
        t = np.arange(self.H_RAW)[None, :, None] / FS
        phase = rng.uniform(0, 2 * np.pi, (48, 1, self.F))
        self.windows = (
            3.0
            + 2.0 * np.sin(2 * np.pi * 60 * t + phase)
            + 0.5 * np.sin(2 * np.pi * 900 * t)
            + 0.3 * rng.normal(size=(48, self.H_RAW, self.F))
        ).astype(np.float32)
        self.int_model = build_int_model(self.deployed, capture_taps(self.deployed, self.windows[:24]), "minmax")
        self.c_dir = root / "c"
        c_emitter.emit_c(self.c_dir, self.deployed, {"reverse_input": reverse_input}, self.int_model)
        self.model_x = model_windows(self.deployed, self.windows, reverse_input)
        lib = c_harness.build_shared(self.c_dir, root / "lib.so")
        self.kernel = c_harness.CKernel(lib, (self.deployed.model_win, self.F), (1, 3))


@pytest.fixture(scope="module")
def dec_export(tmp_path_factory) -> DecimatedExport:
    return DecimatedExport(tmp_path_factory.mktemp("decimated"))


@pytest.fixture(scope="module")
def centred_export(tmp_path_factory) -> DecimatedExport:
    """The same model with ``remove_mean``: the front end subtracts each channel's window mean."""
    return DecimatedExport(tmp_path_factory.mktemp("centred"), remove_mean=True)


def test_remove_mean_needs_the_front_end() -> None:
    with pytest.raises(FlapinvError, match="remove_mean needs the decimating front end"):
        DecimationConfig(factor=1, remove_mean=True)
    fe = DecimatingFrontEnd(DecimationConfig(factor=5, remove_mean=True), 3, 172, FS)
    y = fe(torch.randn(4, 172, 3) + 7.0)
    assert torch.abs(y.mean(dim=1)).max() <= 1e-5


@needs_gcc
def test_remove_mean_makes_every_path_blind_to_a_load_cell_offset(centred_export, dec_export) -> None:
    """A tare offset per channel (constant over the window) moves the training model, its
    deployment form, ONNX and the C fp32 kernel by float rounding only, and the int8 golden model
    (bit-equal to the C int8 kernel) by at most a few quantization steps; the same model without
    ``remove_mean`` (the control) moves by far more."""
    offset = np.array([0.8, -1.5, 2.0, 0.4], np.float32)
    moved: dict[str, float] = {}
    for name, d in (("centred", centred_export), ("plain", dec_export)):
        shifted = d.windows + offset
        ref = reference_predict(d.model, d.fnorm, d.tnorm, d.windows)
        ref_shifted = reference_predict(d.model, d.fnorm, d.tnorm, shifted)
        moved[name] = float(np.abs(ref_shifted - ref).max())
        if name == "plain":
            continue
        assert moved[name] <= 1e-5
        assert np.abs(run_deployed(d.deployed, shifted) - ref).max() <= 1e-5
        onnx_out = run_session(make_session(export_fp32(d.deployed, {}).SerializeToString()), shifted)
        assert np.abs(onnx_out - ref).max() <= 1e-5
        x_shifted = model_windows(d.deployed, shifted, d.reverse_input)
        assert np.abs(x_shifted.mean(axis=1)).max() <= 1e-5
        assert np.abs(d.kernel.infer("f32", x_shifted) - ref).max() <= 1e-4
        g, g_shifted = golden.run_int8(d.int_model, d.model_x), golden.run_int8(d.int_model, x_shifted)
        assert np.array_equal(d.kernel.infer("s8", x_shifted).view(np.uint32), g_shifted.view(np.uint32))
        moved["int8"] = float(np.abs(g_shifted - g).max())
    assert moved["int8"] <= 0.02
    assert moved["plain"] >= 10 * max(moved["int8"], 1e-3), moved


@pytest.mark.slow
def test_deploy_form_and_onnx_match_the_training_model(dec_export: DecimatedExport) -> None:
    d = dec_export
    ref = reference_predict(d.model, d.fnorm, d.tnorm, d.windows)
    assert d.deployed.model_win == 27 and d.deployed.feature_win == d.H_RAW
    assert np.abs(run_deployed(d.deployed, d.windows) - ref).max() <= 1e-5
    onnx_out = run_session(make_session(export_fp32(d.deployed, {}).SerializeToString()), d.windows)
    assert np.abs(onnx_out - ref).max() <= 1e-5


@needs_gcc
def test_c_paths_on_decimated_windows(dec_export: DecimatedExport) -> None:
    d = dec_export
    ref = reference_predict(d.model, d.fnorm, d.tnorm, d.windows)
    assert np.abs(d.kernel.infer("f32", d.model_x) - ref).max() <= 1e-4
    g = golden.run_int8(d.int_model, d.model_x)
    assert np.array_equal(d.kernel.infer("s8", d.model_x).view(np.uint32), g.view(np.uint32))


@pytest.mark.slow
@needs_gcc
@pytest.mark.parametrize(("reverse_input", "remove_mean"), [(True, False), (False, False), (True, True)])
def test_c_streaming_front_end_equals_batch_and_numpy_bit_for_bit(
    tmp_path: Path, reverse_input: bool, remove_mean: bool
) -> None:
    d = DecimatedExport(tmp_path, reverse_input=reverse_input, remove_mean=remove_mean)
    exe = c_harness.build_harness(
        d.c_dir, tmp_path / "harness", extra=("-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all")
    )
    x = d.windows[:8]
    # the harness feeds raw windows: batch C front end + int8 must equal golden on the numpy front end
    s8 = c_harness.run_harness(exe, "s8", x, (1, 3))
    assert np.array_equal(s8.view(np.uint32), golden.run_int8(d.int_model, d.model_x[:8]).view(np.uint32))
    # "ring" streams raw samples and fails unless the streamed window equals the batch one bytewise
    ring = c_harness.run_harness(exe, "ring", x, (1, 3))
    assert np.array_equal(ring.view(np.uint32), d.kernel.infer("f32", d.model_x[:8]).view(np.uint32))


@pytest.mark.slow
def test_decimating_run_trains_and_evaluates_at_instants_common_with_other_runs(toy_dataset, tmp_path: Path) -> None:
    from flapinv.train import run_dir as run_files
    from flapinv.train.config import config_from_dict
    from flapinv.train.evaluate import evaluate_run
    from flapinv.train.trainer import train

    args = {
        "enc_embedding_size": 6,
        "enc_hidden_size": 8,
        "dec_embedding_size": 6,
        "dec_hidden_size": 8,
        "asl": {"freq_threshold": 100.0},
        "decimation": {"factor": 4},
    }
    base = dict(dataset="toy", feature_win=64, stride=4, eval_stride=3, batch_size=32, n_epochs=1, model_args=args)
    train(config_from_dict(base), toy_dataset, tmp_path / "run", progress=False)
    for name, over in (("longer", {"feature_win": 120}), ("later", {"intersect": 7}), ("offgrid", {"intersect": 2})):
        run_files.write_json(tmp_path / name / run_files.CONFIG, config_from_dict({**base, **over}).to_dict())
    full = evaluate_run(tmp_path / "run", toy_dataset, latency_repeats=2)
    common = evaluate_run(
        tmp_path / "run", toy_dataset, latency_repeats=2, common_with=[tmp_path / "longer", tmp_path / "later"]
    )
    assert full["instants"]["future"] == 64 and full["instants"]["past"] == 0
    assert common["instants"]["future"] == 120 and common["instants"]["past"] == 6
    lengths = {e["event"]: len(toy_dataset.events[e["event"]].forces) for e in full["per_event"]}
    for a, b in zip(full["per_event"], common["per_event"]):
        length = lengths[a["event"]]
        assert a["windows"] == len(range(0, length - 64 + 1, 3))
        assert b["windows"] == len(range(6, length - 120 + 1, 3))
    with pytest.raises(FlapinvError, match="different grids"):
        evaluate_run(tmp_path / "run", toy_dataset, common_with=[tmp_path / "offgrid"])
