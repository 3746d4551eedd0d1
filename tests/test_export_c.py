"""C artifacts: fp32 path ≈ PyTorch, int8 path bit-identical to the numpy golden model, sanitizers, Cortex-M4F."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from flapinv.data.normalize import Normalizer
from flapinv.errors import FlapinvError
from flapinv.export import c_emitter, c_harness, golden
from flapinv.export.deploy_model import capture_taps, deploy, dft_bases, reference_predict
from flapinv.export.int8_model import (
    ACC_LIMIT,
    build_int_model,
    headroom,
    quant_fc,
    quantize_multiplier,
    sigmoid_table,
    tanh_table,
)
from flapinv.models.registry import build_model

needs_gcc = pytest.mark.skipif(not c_harness.have_compiler("gcc"), reason="no host C compiler")
SMALL = {"enc_embedding_size": 6, "enc_hidden_size": 12, "dec_embedding_size": 5, "dec_hidden_size": 9}
VARIANTS = {
    "paper": {},
    "per_bin_freqs_nyquist": {"asl": {"per_freq_layer": True, "use_freqs": True, "freq_threshold": 0}},
    "no_gate_no_skip": {"asl": {"gate": False, "skip": False}},
    "no_asl": {"use_asl": False},
    "wide_gate": {"enc_hidden_size": 64, "asl": {"freq_threshold": 0}},  # ASL gate over 21 × 64 int16 inputs
}
H, F, T = 40, 4, 2


class Built:
    """A random-init model exported to C and compiled for the host."""

    def __init__(
        self,
        opts: dict,
        root: Path,
        seed: int = 0,
        method: str = "minmax",
        reverse_input: bool = True,
        compile_c: bool = True,
    ) -> None:
        rng = np.random.default_rng(seed)
        self.fnorm = Normalizer("zscore").fit([rng.normal(3.0, 2.0, (200, F))])
        self.tnorm = Normalizer("zscore").fit([rng.normal(0.1, 0.5, (200, 3))])
        torch.manual_seed(seed)
        self.model = build_model("seq2seq", {**SMALL, **opts}, F, H, T, 1000.0).eval()
        self.deployed = deploy(self.model, self.fnorm, self.tnorm)
        t = np.arange(H)[None, :, None] / 1000.0
        phase = rng.uniform(0, 2 * np.pi, (64, 1, F))
        self.windows = (3.0 + 2.0 * np.sin(2 * np.pi * 40 * t + phase) + 0.5 * rng.normal(size=(64, H, F))).astype(
            np.float32
        )
        self.int_model = build_int_model(self.deployed, capture_taps(self.deployed, self.windows[:32]), method)
        if not compile_c:
            return
        self.c_dir = root / "c"
        self.in_range = c_emitter.input_range(self.windows.reshape(-1, F), F)
        c_emitter.emit_c(self.c_dir, self.deployed, {"reverse_input": reverse_input}, self.int_model, self.in_range)
        self.kernel = c_harness.CKernel(c_harness.build_shared(self.c_dir, root / "lib.so"), (H, F), (T, 3))


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def built(request, tmp_path_factory) -> Built:
    return Built(VARIANTS[request.param], tmp_path_factory.mktemp(request.param))


@pytest.mark.slow
@needs_gcc
def test_c_fp32_matches_pytorch_within_1e_4(built: Built) -> None:
    ref = reference_predict(built.model, built.fnorm, built.tnorm, built.windows)
    assert np.abs(built.kernel.infer("f32", built.windows) - ref).max() <= 1e-4


@pytest.mark.slow
@needs_gcc
def test_c_int8_is_bit_identical_to_golden(built: Built) -> None:
    g = golden.run_int8(built.int_model, built.windows)
    c = built.kernel.infer("s8", built.windows)
    assert np.array_equal(c.view(np.uint32), g.view(np.uint32))


@pytest.mark.slow
@needs_gcc
def test_int8_tracks_fp32(built: Built) -> None:
    ref = reference_predict(built.model, built.fnorm, built.tnorm, built.windows)
    err = np.abs(golden.run_int8(built.int_model, built.windows) - ref)
    spread = np.abs(ref - ref.mean(axis=0)).mean()
    assert err.mean() < 0.1 * spread


@pytest.mark.slow
@needs_gcc
def test_golden_saturates_instead_of_wrapping_on_extreme_input(built: Built) -> None:
    wild = built.windows[:4].copy()
    wild[0] *= 1e6
    wild[1] = np.nan
    wild[2] = -np.inf
    g = golden.run_int8(built.int_model, wild)
    assert np.isfinite(g).all()
    assert np.array_equal(built.kernel.infer("s8", wild[3:]).view(np.uint32), g[3:].view(np.uint32))


def _bad_windows(b: Built) -> dict[str, tuple[np.ndarray, int]]:
    """Windows the kernel must refuse, with the status it must return (1 not finite, 2 out of range)."""
    lo, hi = b.in_range
    cases: dict[str, tuple[np.ndarray, int]] = {}
    for name, value, status in (
        ("nan", np.nan, 1),
        ("+inf", np.inf, 1),
        ("-inf", -np.inf, 1),
        ("huge", 1e4 * float(hi.max()), 2),
        ("-huge", -3e38, 2),
    ):
        for where in ("first", "last"):
            w = b.windows[0].copy()
            w[0 if where == "first" else -1, F - 1] = value
            cases[f"{name}@{where}"] = (w, status)
    over = b.windows[0].copy()
    over[H // 2, 0] = np.nextafter(hi[0], np.float32(np.inf))
    cases["just above hi"] = (over, 2)
    mixed = b.windows[0].copy()
    mixed[1, 0], mixed[2, 1] = 1e30, np.nan
    cases["huge and nan"] = (mixed, 1)
    return cases


@needs_gcc
@pytest.mark.parametrize("mode", ["f32", "s8", "s8-fast"])
def test_bad_windows_return_a_status_and_hold_the_last_output(built: Built, tmp_path: Path, mode: str) -> None:
    kernel = built.kernel
    if mode == "s8-fast":
        lib = c_harness.build_shared(built.c_dir, tmp_path / "fast.so", extra=("-DFLAPINV_S8_FAST=1",))
        kernel = c_harness.CKernel(lib, (H, F), (T, 3))
    path = mode.split("-")[0]
    edge = built.windows[1].copy()
    edge[0], edge[1] = built.in_range[0], built.in_range[1]  # the calibrated bounds themselves are accepted
    assert kernel.status(edge) == 0
    good = kernel.infer_one(path, built.windows[0])
    assert kernel.last_status == 0
    for name, (w, status) in _bad_windows(built).items():
        assert kernel.status(w) == status, name
        out = kernel.infer_one(path, w)
        assert kernel.last_status == status, name
        assert np.array_equal(out.view(np.uint32), good.view(np.uint32)), f"{name}: output not held"
    again = kernel.infer(path, built.windows[:8])
    assert kernel.last_status == 0
    x = built.windows[:8]
    want = golden.run_int8(built.int_model, x) if path == "s8" else built.kernel.infer("f32", x)
    assert np.array_equal(again.view(np.uint32), want.view(np.uint32))


def test_input_range_widens_the_training_range_by_its_span() -> None:
    lo, hi = c_emitter.input_range(np.array([[0.0, 5.0, -2.0], [1.0, 5.0, 2.0]]), 3)
    assert lo.tolist() == [-1.0, 0.0, -6.0] and hi.tolist() == [2.0, 10.0, 6.0]
    lo, hi = c_emitter.input_range(None, 2)
    assert np.isfinite(lo).all() and np.isfinite(hi).all() and (hi == -lo).all() and hi[0] > 3e38


@pytest.mark.slow
def test_emitted_c_is_deterministic(built: Built, tmp_path: Path) -> None:
    c_emitter.emit_c(tmp_path / "again", built.deployed, {"reverse_input": True}, built.int_model, built.in_range)
    for p in sorted(built.c_dir.iterdir()):
        assert (tmp_path / "again" / p.name).read_bytes() == p.read_bytes(), p.name


@pytest.mark.slow
@needs_gcc
def test_sanitized_harness_runs_all_paths_and_the_ring_buffer(tmp_path: Path) -> None:
    b = Built(VARIANTS["paper"], tmp_path, seed=3)
    exe = c_harness.build_harness(
        b.c_dir, tmp_path / "harness_san", extra=("-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all")
    )
    env = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0", "UBSAN_OPTIONS": "halt_on_error=1", "PATH": "/usr/bin"}
    x = b.windows[:6]
    for mode in ("f32", "s8"):
        out = c_harness.run_harness(exe, mode, x, (T, 3), env=env)
        assert np.array_equal(out, b.kernel.infer(mode, x))
    ring = c_harness.run_harness(exe, "ring", x, (T, 3), env=env)
    assert np.array_equal(ring, b.kernel.infer("f32", x))


@pytest.mark.slow
@needs_gcc
def test_clang_builds_the_kernel_warning_free_and_bit_identical_to_gcc(tmp_path: Path) -> None:
    """The same sources under clang with the kernel's flags (-Wall -Wextra -Werror -pedantic,
    -ffp-contract=off): both paths give gcc's bits, reference and fast int8 kernels alike."""
    if not c_harness.have_compiler("clang"):
        pytest.fail("clang not installed: apt-get install clang (bash scripts/setup.sh --test does)")
    b = Built(VARIANTS["paper"], tmp_path, seed=5)
    x = b.windows[:8]
    for extra in ((), ("-DFLAPINV_S8_FAST=1",)):
        lib = c_harness.build_shared(b.c_dir, tmp_path / f"clang{len(extra)}.so", cc="clang", extra=extra)
        kernel = c_harness.CKernel(lib, (H, F), (T, 3))
        for path in ("f32", "s8"):
            assert np.array_equal(kernel.infer(path, x).view(np.uint32), b.kernel.infer(path, x).view(np.uint32)), (
                path,
                extra,
            )
    assert np.array_equal(b.kernel.infer("s8", x), golden.run_int8(b.int_model, x))


@pytest.mark.slow
@pytest.mark.skipif(not c_harness.have_compiler(c_harness.ARM_CC), reason="arm-none-eabi-gcc not installed")
def test_cortex_m4f_build_is_warning_free(built: Built, tmp_path: Path) -> None:
    sizes = c_harness.compile_arm(built.c_dir, tmp_path / "obj")
    assert sizes["rodata"] > 0 and sizes["text"] > 0


def test_quantize_multiplier_is_precise() -> None:
    for real in (1e-9, 3.1e-5, 0.25, 0.7071, 0.999999, 12.5, 1e5):
        m, s = quantize_multiplier(real)
        assert 2**30 <= m < 2**31 and 1 <= s <= 62
        assert abs(m * 2.0**-s / real - 1) < 2**-30
    assert quantize_multiplier(0.0) == (0, 1)
    with pytest.raises(FlapinvError):
        quantize_multiplier(2.0**31)


def test_requantization_rounds_half_up() -> None:
    m, s = quantize_multiplier(0.5)
    acc = np.array([-3, -2, -1, 0, 1, 2, 3], dtype=np.int64)
    assert golden.rq(acc, m, s).tolist() == [-1, -1, 0, 0, 1, 1, 2]


def test_lookup_tables_approximate_sigmoid_and_tanh() -> None:
    x = np.arange(-32768, 32768, dtype=np.int64)
    real = x / 4096.0
    sig = golden.lut(sigmoid_table(), x) / 32768.0
    th = golden.lut(tanh_table(), x) / 32768.0
    assert np.abs(sig - 1 / (1 + np.exp(-real))).max() < 3.5e-5  # about 1 LSB of Q0.15
    assert np.abs(th - np.tanh(real)).max() < 3.5e-5
    assert (np.diff(sig) >= 0).all() and (np.diff(th) >= 0).all()


def test_integer_helpers_are_exact() -> None:
    p = np.array([0, 1, 2, 3, 4, 15, 16, 17, 2**30, 2**31 - 1], dtype=np.int64)
    assert golden.isqrt(p).tolist() == [math.isqrt(int(v)) for v in p]
    n = np.array([-7, -5, -1, 0, 1, 5, 7], dtype=np.int64)
    assert golden.div_round(n, np.full_like(n, 2)).tolist() == [-4, -3, -1, 0, 1, 3, 4]


def test_wide_gate_variant_saturates_its_projection_below_int16() -> None:
    # the wide_gate variant of the bit-identity tests runs the ASL projection at a reduced bound
    b = Built(VARIANTS["wide_gate"], Path("/nonexistent"), compile_c=False)
    assert 16000 < b.int_model.limits["proj"] < 32767 and b.int_model.limits["x"] == 32767
    assert Built(VARIANTS["paper"], Path("/nonexistent"), compile_c=False).int_model.limits == {
        "x": 32767,
        "proj": 32767,
    }


@pytest.mark.parametrize("win", [40, 512, 2000])
def test_headroom_keeps_the_dft_of_any_window_within_int32(win: int) -> None:
    fwd = dft_bases(win, 20)[0].T  # [2 * bins, window]
    q = headroom(1.0, [(fwd, None)])
    assert q == 32767 if win <= 512 else 8000 < q < 32767
    layer = quant_fc("DFT", fwd, None, 1.0 / q, 1.0, q)
    assert int(np.abs(layer.w.astype(np.int64)).sum(axis=1).max()) * q <= ACC_LIMIT
    if q < 32767:
        with pytest.raises(FlapinvError, match="overflow"):
            quant_fc("DFT", fwd, None, 1.0 / 32767, 1.0, 32767)


def test_headroom_counts_the_bias() -> None:
    rng = np.random.default_rng(3)
    w, b = rng.normal(size=(4, 3000)), rng.normal(size=4) * 50.0
    q, r = headroom(2.0, [(w, b)]), 2.0
    assert q < headroom(2.0, [(w, None)]) <= 32767
    quant_fc("biased", w, b, r / q, 1.0, q)  # accepted: bias and Σ|w|·q within int32


def test_overflowing_layer_is_rejected() -> None:
    wide = np.ones((2, 70000))
    with pytest.raises(FlapinvError, match="overflow"):
        quant_fc("wide", wide, None, 1.0, 1.0)


def test_unsupported_c_options_are_rejected(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    fnorm = Normalizer("zscore").fit([rng.normal(size=(50, F))])
    tnorm = Normalizer("identity").fit([rng.normal(size=(50, 3))])
    model = build_model("seq2seq", {**SMALL, "enc_bidirectional": True}, F, H, T, 1000.0).eval()
    with pytest.raises(FlapinvError, match="enc_bidirectional"):
        c_emitter.emit_c(tmp_path / "c", deploy(model, fnorm, tnorm), {}, None)
    assert not (tmp_path / "c").exists()


@pytest.mark.slow
@needs_gcc
@pytest.mark.parametrize("method", ["percentile", "entropy"])
def test_other_calibration_methods_stay_bit_exact(method: str, tmp_path: Path) -> None:
    b = Built(VARIANTS["paper"], tmp_path, seed=7, method=method)
    assert b.int_model.calibration_method == method
    g = golden.run_int8(b.int_model, b.windows)
    assert np.array_equal(b.kernel.infer("s8", b.windows).view(np.uint32), g.view(np.uint32))


@pytest.mark.slow
@needs_gcc
def test_ring_buffer_in_forward_order(tmp_path: Path) -> None:
    b = Built(VARIANTS["no_asl"], tmp_path, seed=8, reverse_input=False)
    assert "#define FLAPINV_REVERSE_INPUT 0" in (b.c_dir / "flapinv_model.h").read_text()
    exe = c_harness.build_harness(b.c_dir, tmp_path / "harness")
    x = b.windows[:3]
    assert np.array_equal(c_harness.run_harness(exe, "ring", x, (T, 3)), b.kernel.infer("f32", x))
