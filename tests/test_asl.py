"""Adaptive Spectrum Layer: bin grid, identity/low-pass properties, gradients, ablation flags."""

from __future__ import annotations

import itertools
import math

import pytest
import torch

from flapinv.errors import FlapinvError
from flapinv.models.asl import AdaptiveSpectrumLayer, ASLConfig, retained_bins
from flapinv.models.registry import count_parameters


def make_asl(h: int = 64, f: int = 3, hid: int = 8, fs: float = 100.0, **kwargs) -> AdaptiveSpectrumLayer:
    torch.manual_seed(0)
    return AdaptiveSpectrumLayer(ASLConfig(**kwargs), n_features=f, history_size=h, hidden_size=hid, fs=fs)


def force_unit_gate(asl: AdaptiveSpectrumLayer) -> None:
    """Gate weights ≡ 1: zero FC weights, huge bias (sigmoid(SiLU(100)) == 1 in float32)."""
    with torch.no_grad():
        asl.gate_fc.weight.zero_()
        asl.gate_fc.bias.fill_(100.0)


@pytest.mark.parametrize(
    ("h", "fs", "f_max", "expected"),
    [
        (512, 5000.0, 210.0, 22),
        (512, 5000.0, 200.0, 21),
        (256, 5000.0, 200.0, 11),
        (256, 25.0, 5.0, 52),
        (256, 25.0, 12.5, 129),
        (256, 25.0, 200.0, 129),
        (255, 25.0, 100.0, 128),
        (512, 5000.0, None, 257),
        (512, 5000.0, 0.0, 257),
    ],
)
def test_retained_bins_match_frequency_grid(h: int, fs: float, f_max: float | None, expected: int) -> None:
    assert retained_bins(h, fs, f_max) == expected
    asl = AdaptiveSpectrumLayer(ASLConfig(freq_threshold=f_max), 4, h, 8, fs)
    assert asl.n_bins == expected
    assert asl.gate_fc.out_features == expected
    # Every kept bin is ≤ f_max, the first dropped one is above it.
    if f_max:
        assert float(asl.bin_frequencies[-1]) <= f_max + 1e-6
        if expected < h // 2 + 1:
            assert expected * fs / h > f_max


@pytest.mark.parametrize("h", [64, 63])
@pytest.mark.parametrize("per_freq_layer", [False, True])
def test_unit_gate_at_nyquist_without_skip_is_identity(h: int, per_freq_layer: bool) -> None:
    asl = make_asl(h=h, freq_threshold=None, skip=False, per_freq_layer=per_freq_layer).eval()
    force_unit_gate(asl)
    x = torch.randn(5, h, 3)
    y = asl(x)
    assert y.shape == x.shape
    assert torch.equal(asl.last_weights, torch.ones(5, h // 2 + 1, 3))
    torch.testing.assert_close(y, x, atol=1e-5, rtol=0)


def test_low_pass_keeps_sinusoid_below_threshold_and_removes_one_above() -> None:
    h, fs = 512, 5000.0
    asl = AdaptiveSpectrumLayer(ASLConfig(freq_threshold=210.0, skip=False), 2, h, 8, fs).eval()
    force_unit_gate(asl)
    t = torch.arange(h, dtype=torch.float32) / fs
    low_f, high_f = 5 * fs / h, 40 * fs / h  # 48.8 Hz and 390.6 Hz, exactly on bins (no leakage)
    low = torch.sin(2 * math.pi * low_f * t + 0.3)
    high = torch.cos(2 * math.pi * high_f * t - 1.1)
    x = torch.stack([low, high], dim=-1)[None]  # channel 0 low, channel 1 high
    y = asl(x)
    torch.testing.assert_close(y[0, :, 0], low, atol=1e-5, rtol=0)
    assert y[0, :, 1].abs().max() < 1e-5
    # A mixture is split accordingly.
    mix = (low + high)[None, :, None].expand(1, h, 2).contiguous()
    y_mix = asl(mix)
    torch.testing.assert_close(y_mix[0, :, 0], low, atol=1e-5, rtol=0)


def test_skip_adds_the_input() -> None:
    torch.manual_seed(1)
    x = torch.randn(4, 64, 3)
    with_skip = make_asl(skip=True).eval()
    without = make_asl(skip=False).eval()
    without.load_state_dict(with_skip.state_dict())
    torch.testing.assert_close(with_skip(x), without(x) + x)


def test_default_gate_weights_are_in_the_silu_sigmoid_range() -> None:
    asl = make_asl().eval()
    asl(torch.randn(6, 64, 3))
    w = asl.last_weights
    assert w.shape == (6, asl.n_bins, 3)
    assert not w.requires_grad
    # sigmoid(SiLU(z)) ≥ sigmoid(-0.2785) ≈ 0.4308.
    assert float(w.min()) > 0.43 and float(w.max()) < 1.0


FLAG_NAMES = ("gate", "per_freq_layer", "complexify", "use_freqs", "cross_spectral_density", "phase_encoding")
FLAG_COMBINATIONS = [
    dict(zip(FLAG_NAMES, values)) for values in itertools.product(*([[True, False]] * 5), ["sincos", "angle"])
]


def flags_id(flags: dict) -> str:
    return ",".join(f"{k}={v}" for k, v in flags.items())


@pytest.mark.parametrize("flags", FLAG_COMBINATIONS, ids=flags_id)
def test_gradients_reach_every_parameter(flags: dict) -> None:
    asl = make_asl(h=32, f=3, hid=6, fs=100.0, freq_threshold=20.0, **flags).train()
    torch.manual_seed(2)
    x = torch.randn(8, 32, 3, requires_grad=True)
    asl(x).pow(2).sum().backward()
    for name, p in asl.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name
    assert torch.isfinite(x.grad).all()


@pytest.mark.parametrize("phase_encoding", ["sincos", "angle"])
@pytest.mark.parametrize("csd", [False, True])
@pytest.mark.parametrize("complexify", [False, True])
def test_all_zero_input_has_no_nan_in_output_or_gradients(phase_encoding: str, csd: bool, complexify: bool) -> None:
    asl = make_asl(
        h=33,
        phase_encoding=phase_encoding,
        cross_spectral_density=csd,
        complexify=complexify,
        use_freqs=True,
    )
    x = torch.zeros(2, 33, 3, requires_grad=True)
    y = asl(x)
    assert torch.isfinite(y).all()
    (y.sum() + asl.last_weights.sum()).backward()
    assert torch.isfinite(x.grad).all()
    for name, p in asl.named_parameters():
        assert p.grad is None or torch.isfinite(p.grad).all(), name


def test_zero_bins_get_phase_cos_one_sin_zero() -> None:
    asl = make_asl(h=16, f=1, freq_threshold=None)
    feats = asl._features(torch.zeros(1, 9, 1), torch.zeros(1, 9, 1))
    torch.testing.assert_close(feats[0, :, 0], torch.tensor([0.0, 1.0, 0.0]).expand(9, 3))


def test_per_freq_layer_has_separate_projection_weights_per_bin() -> None:
    shared = make_asl(h=64, fs=100.0, freq_threshold=20.0, per_freq_layer=False)
    per_bin = make_asl(h=64, fs=100.0, freq_threshold=20.0, per_freq_layer=True)
    n_bins = shared.n_bins
    assert n_bins == 13
    assert count_parameters(per_bin.projection) == n_bins * count_parameters(shared.projection)
    # Changing bin 3's weights changes only bin 3's projection.
    feats = torch.randn(2, n_bins, 3, per_bin.n_fourier_features)
    before = per_bin.projection(feats)
    with torch.no_grad():
        per_bin.projection.weight[3] += 1.0
    diff = (per_bin.projection(feats) - before).abs().amax(dim=(0, 2, 3))
    assert diff[3] > 0 and torch.count_nonzero(diff) == 1


def test_official_asl_parameter_count() -> None:
    # docs/reference-implementation.md §1: F=4, H=512, hid=110, gate: 440 + Nf·110·Nf + Nf.
    for f_max, expected in ((200.0, 48_971), (210.0, 53_702)):
        asl = AdaptiveSpectrumLayer(ASLConfig(freq_threshold=f_max), 4, 512, 110, 5000.0)
        assert count_parameters(asl) == expected


def test_cross_spectral_density_is_mean_pairwise_cross_spectrum() -> None:
    torch.manual_seed(3)
    x = torch.randn(4, 64, 3)
    spec = torch.fft.rfft(x, dim=1, norm="ortho")
    pairwise = torch.einsum("bka,bkc->bk", spec, spec.conj()) / 9  # all 3² ordered pairs
    csd = AdaptiveSpectrumLayer.cross_spectral_density(spec.real, spec.imag)
    torch.testing.assert_close(csd[..., 0], pairwise.real)
    assert pairwise.imag.abs().max() < 1e-5
    # The layer adds it to the retained bins of every channel.
    asl = make_asl(h=64, freq_threshold=20.0, cross_spectral_density=True)
    re, im = asl._spectrum(x)
    torch.testing.assert_close(re, spec.real[:, : asl.n_bins] + csd[:, : asl.n_bins])
    torch.testing.assert_close(im, spec.imag[:, : asl.n_bins])


def test_use_freqs_appends_bin_frequency_in_hz() -> None:
    asl = make_asl(h=64, fs=100.0, freq_threshold=20.0, use_freqs=True)
    spec = torch.fft.rfft(torch.randn(2, 64, 3), dim=1, norm="ortho")[:, : asl.n_bins]
    feats = asl._features(spec.real, spec.imag)
    assert feats.shape == (2, asl.n_bins, 3, 4)
    torch.testing.assert_close(feats[0, :, 0, -1], torch.arange(asl.n_bins) * 100.0 / 64)


def test_angle_phase_encoding_is_one_feature() -> None:
    asl = make_asl(phase_encoding="angle")
    assert asl.n_fourier_features == 2
    re, im = torch.tensor([[[-1.0]]]), torch.tensor([[[1.0]]])
    torch.testing.assert_close(asl._features(re, im)[0, 0, 0], torch.tensor([math.sqrt(2), 3 * math.pi / 4]))


def test_bad_config_and_input_raise_flapinv_error() -> None:
    with pytest.raises(FlapinvError, match="phase_encoding"):
        ASLConfig(phase_encoding="polar")
    with pytest.raises(FlapinvError, match="freq_threshold"):
        ASLConfig(freq_threshold=-1.0)
    with pytest.raises(FlapinvError, match="fs"):
        AdaptiveSpectrumLayer(ASLConfig(), 3, 64, 8, fs=0.0)
    with pytest.raises(FlapinvError, match="expected"):
        make_asl(h=64)(torch.randn(2, 32, 3))
