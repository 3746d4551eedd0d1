"""Baselines: shapes, learning, batch-position independence, parameter counts, mechanisms, configs."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from flapinv.errors import FlapinvError
from flapinv.models import build_model, count_parameters
from flapinv.models.baselines import (
    BASELINE_REGISTRY,
    AutoCorrelation,
    FEDformerModel,
    FourierBlock,
    ProbAttention,
    prob_sample_count,
)
from flapinv.models.baselines.layers import FullAttention, MovingAverage, SeriesDecomposition
from flapinv.models.registry import MODEL_REGISTRY
from flapinv.train import run_dir as run_files
from flapinv.train.config import load_config

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
# (force channels, sampling rate) of the default datasets.
DATASETS = {"bench-air": (4, 5000.0), "oil-bayiz": (5, 25.0)}
CONFIG_DATASETS = {**DATASETS, "bench-air-control": (4, 5000.0), "bench-air-split": (4, 5000.0)}
MODELS = [*BASELINE_REGISTRY, "seq2seq"]
H = 64


def test_every_baseline_is_registered() -> None:
    assert set(BASELINE_REGISTRY) <= set(MODEL_REGISTRY)


def make(name: str, f: int = 4, h: int = H, target_win: int = 1, fs: float = 100.0, **args) -> torch.nn.Module:
    """Model ``name`` with its default (paper) config; ``seq2seq`` means Seq2Seq without ASL."""
    torch.manual_seed(0)
    if name == "seq2seq":
        args = {"use_asl": False, **args}
    return build_model(name, args, n_features=f, feature_win=h, target_win=target_win, fs=fs)


@pytest.mark.parametrize("f", [4, 5])
@pytest.mark.parametrize("target_win", [1, 5])
@pytest.mark.parametrize("name", MODELS)
def test_output_shape(name: str, target_win: int, f: int) -> None:
    model = make(name, f=f, target_win=target_win)
    for mode in (model.train(), model.eval()):
        y = mode(torch.randn(3, H, f))
        assert y.shape == (3, target_win, 3)
        assert torch.isfinite(y).all()


@pytest.mark.parametrize("name", MODELS)
def test_rejects_wrong_input_shape(name: str) -> None:
    with pytest.raises(FlapinvError, match=r"expected \[B, 64, 4\]"):
        make(name)(torch.randn(2, H, 5))


@pytest.mark.parametrize("name", MODELS)
def test_training_steps_lower_the_loss(name: str) -> None:
    model = make(name, target_win=2)
    torch.manual_seed(1)
    x = torch.randn(16, H, 4)
    t = torch.linspace(0, 1, H)
    y = torch.stack([x[:, :, 0].mean(1), (x[:, :, 1] * t).sum(1) / 10, x[:, -8:, 2].mean(1)], dim=-1)
    y = y[:, None, :].expand(16, 2, 3)

    def loss() -> float:
        model.eval()
        with torch.no_grad():
            return F.l1_loss(model(x), y).item()

    before = loss()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    model.train()
    for _ in range(15):
        optimizer.zero_grad()
        F.l1_loss(model(x), y).backward()
        optimizer.step()
    assert loss() < before


@pytest.mark.parametrize(
    ("name", "args"),
    [
        *[(name, {}) for name in MODELS],
        ("informer", {"e_layers": 3, "d_layers": 1}),  # distilling layers (BatchNorm in eval mode)
        ("autoformer", {"label_len": 16}),
        ("fedformer", {"label_len": 16, "cross_activation": "softmax"}),
        ("linear", {"individual": True}),
        ("nlinear", {"individual": True}),
    ],
)
def test_sample_does_not_depend_on_batch_position(name: str, args: dict) -> None:
    model = make(name, target_win=3, **args).eval()
    torch.manual_seed(4)
    batch = torch.randn(7, H, 4)
    with torch.no_grad():
        full = model(batch)
        for i in (0, 3, 6):
            torch.testing.assert_close(model(batch[i : i + 1])[0], full[i], atol=1e-5, rtol=0)


# --- parameter counts -----------------------------------------------------------------------

# Official counts (docs/reference-implementation.md §4), "ours" = bench-air (F=4, H=512),
# PRSSM = oil-bayiz (F=5, H=256), target_win 1.
OFFICIAL = {
    "bench-air": {"linear": 528, "transformer": 4963, "autoformer": 2695, "fedformer": 69895},
    "oil-bayiz": {"linear": 275, "transformer": 5011, "autoformer": 2794, "fedformer": 70378},
}
SHAPES = {"bench-air": (4, 512), "oil-bayiz": (5, 256)}


def fedformer_difference(d_model: int = 40, heads: int = 8, modes: int = 32, dec_modes: int = 32) -> int:
    """Parameters the official FEDformer has and ours leaves out (structure otherwise equal).

    - Calendar embeddings of the encoder and decoder (hour 24 + weekday 7 + day 32 + month
      13 rows of d_model): the windows carry no timestamps. Inferred, not documented: the
      remainder 6,080 = 2·76·40 is exactly the LTSF TemporalEmbedding for freq "h" (the
      official Autoformer count shows none, its tables at d_model 8 would be 2·76·8).
    - Key/value projections of the FEB-f self-attention blocks (1 encoder + 1 decoder per
      layer = 3 blocks): the official computed and discarded them.
    - Complex weights of the decoder's shared FEB-f and FEA-f for the modes that do not
      exist in our decoder input (official blocks sized for FL//2 + TL: ``dec_modes``).
    """
    calendar = 2 * (24 + 7 + 32 + 13) * d_model
    dead_kv = 3 * 2 * (d_model * d_model + d_model)
    d_head = d_model // heads
    missing_modes = 2 * heads * d_head * d_head * (modes - dec_modes)
    return calendar + dead_kv + missing_modes


@pytest.mark.parametrize("dataset", ["bench-air", "oil-bayiz"])
def test_parameter_counts_match_the_official_models(dataset: str) -> None:
    f, h = SHAPES[dataset]
    official = OFFICIAL[dataset]
    counts = {name: count_parameters(make(name, f=f, h=h)) for name in BASELINE_REGISTRY}
    # Same structure as the official code: equal counts.
    for name in ("linear", "transformer", "autoformer"):
        assert counts[name] == official[name], name
    assert counts["nlinear"] == counts["linear"]  # NLinear adds no parameters
    # FEDformer at label_len = 0, target_win 1: the decoder has 1 step, so 1 Fourier mode.
    assert counts["fedformer"] == official["fedformer"] - fedformer_difference(dec_modes=1)
    # With the official decoder length (label_len = FL//2) the only differences are the
    # calendar embedding and the dead key/value projections.
    with_label = count_parameters(make("fedformer", f=f, h=h, label_len=h // 2))
    assert with_label == official["fedformer"] - fedformer_difference()
    # Informer: no official count; hand count of the LTSF structure (d_model = d_ff = 40).
    d = 40
    attention = 4 * (d * d + d)
    ffn = 2 * (d * d + d)
    encoder = 3 * f * d + (attention + ffn + 2 * 2 * d) + 2 * d
    decoder = 3 * 3 * d + 2 * (2 * attention + ffn + 3 * 2 * d) + 2 * d + (3 * d + 3)
    assert counts["informer"] == encoder + decoder


def test_bench_air_counts_are_the_documented_values() -> None:
    counts = {name: count_parameters(make(name, f=4, h=512)) for name in BASELINE_REGISTRY}
    assert counts == {
        "linear": 528,
        "nlinear": 528,
        "transformer": 4963,
        "autoformer": 2695,
        "fedformer": 41575,
        "informer": 44403,
    }


def test_fedformer_shares_fourier_blocks_across_layers_as_official() -> None:
    model = make("fedformer", h=512)
    dec = model.net.decoder_layers
    assert dec[0].self_attention.inner is dec[1].self_attention.inner is model.decoder_feb
    assert dec[0].cross_attention.inner is dec[1].cross_attention.inner is model.decoder_fea
    assert dec[0].self_attention.out_projection is not dec[1].self_attention.out_projection
    weights = [k for k in model.state_dict() if k.endswith(".weights")]
    assert sorted(weights) == ["decoder_fea.weights", "decoder_feb.weights", "encoder_feb.weights"]


@pytest.mark.parametrize("name", MODELS)
def test_weights_round_trip_through_run_dir_checkpoints(name: str, tmp_path: Path) -> None:
    model = make(name, target_win=2).eval()
    run_files.save_tensors(tmp_path / run_files.WEIGHTS, model.state_dict())
    torch.manual_seed(9)
    fresh = build_model(name, {"use_asl": False} if name == "seq2seq" else {}, 4, H, 2, 100.0).eval()
    run_files.load_weights_into(fresh, tmp_path / run_files.WEIGHTS)
    x = torch.randn(2, H, 4)
    with torch.no_grad():
        torch.testing.assert_close(fresh(x), model(x))


# --- mechanisms -----------------------------------------------------------------------------


def test_informer_works_at_target_win_one() -> None:
    # The official sample count c·⌈ln L⌉ is 0 for L = 1 (factor 1): IndexError there.
    assert prob_sample_count(1, 1) == 1
    assert prob_sample_count(1, 512) == 7
    assert prob_sample_count(5, 3) == 3  # never more than L
    for args in ({}, {"e_layers": 2}):
        model = make("informer", h=512, target_win=1, **args)
        x = torch.randn(2, 512, 4)
        y = model.train()(x)
        assert y.shape == (2, 1, 3)
        y.abs().sum().backward()
        assert model.eval()(x[:1]).shape == (1, 1, 3)


@pytest.mark.parametrize("causal", [False, True])
def test_prob_attention_with_every_query_active_is_full_attention(causal: bool) -> None:
    torch.manual_seed(2)
    q, k, v = (torch.randn(3, 6, 2, 5) for _ in range(3))
    prob = ProbAttention(causal, factor=10, dropout=0.0).eval()  # u = min(L, 10·⌈ln 6⌉) = 6
    full = FullAttention(causal, dropout=0.0).eval()
    torch.testing.assert_close(prob(q, k, v), full(q, k, v))


def test_prob_attention_lazy_queries_get_the_mean_of_visible_values() -> None:
    torch.manual_seed(3)
    q, k, v = (torch.randn(1, 50, 1, 4) for _ in range(3))
    q[:, 10:] = 0.0  # zero queries have zero sparsity: never in the top u = ⌈ln 50⌉ = 4
    out = ProbAttention(True, factor=1, dropout=0.0).eval()(q, k, v)
    cummean = v.cumsum(dim=1) / torch.arange(1, 51).view(1, 50, 1, 1)
    torch.testing.assert_close(out[:, 10:], cummean[:, 10:])
    out = ProbAttention(False, factor=1, dropout=0.0).eval()(q, k, v)
    torch.testing.assert_close(out[:, 10:], v.mean(dim=1, keepdim=True).expand(1, 40, 1, 4))


def test_auto_correlation_aggregates_values_rolled_by_the_top_lags() -> None:
    torch.manual_seed(5)
    b, length, h, e = 2, 30, 2, 3
    q, k, v = (torch.randn(b, length, h, e) for _ in range(3))
    out = AutoCorrelation(factor=1.0)(q, k, v)
    # Reference: circular cross-correlation by direct sums, top ⌊ln 30⌋ = 3 lags per sample.
    qp, kp, vp = (t.permute(0, 2, 3, 1) for t in (q, k, v))
    corr = torch.stack([(qp * torch.roll(kp, tau, dims=-1)).sum(-1) for tau in range(length)], dim=-1)
    weights, lags = corr.mean(dim=(1, 2)).topk(3, dim=-1)
    weights = torch.softmax(weights, dim=-1)
    for i in range(b):
        expected = sum(w * torch.roll(vp[i], -int(tau), dims=-1) for w, tau in zip(weights[i], lags[i]))
        torch.testing.assert_close(out[i], expected.permute(2, 0, 1), atol=1e-5, rtol=1e-5)
    assert AutoCorrelation(factor=1.0)(q[:, :1], k, v).shape == (b, 1, h, e)  # L = 1: one lag


@pytest.mark.parametrize("kernel", [25, 4])
def test_series_decomposition_keeps_length_and_sums_back(kernel: int) -> None:
    x = torch.randn(2, 33, 3)
    seasonal, trend = SeriesDecomposition(kernel)(x)
    assert seasonal.shape == trend.shape == x.shape
    torch.testing.assert_close(seasonal + trend, x)
    const = torch.full((1, 10, 2), 3.0)
    torch.testing.assert_close(MovingAverage(kernel)(const), const)


def test_fourier_block_with_all_modes_and_identity_weights_is_identity() -> None:
    length, d_model, heads = 20, 8, 2
    block = FourierBlock(d_model, heads, length, torch.arange(length // 2 + 1))
    eye = torch.eye(d_model // heads, dtype=torch.cfloat)
    with torch.no_grad():
        block.weights.copy_(eye[None, :, :, None].expand_as(block.weights))
    x = torch.randn(3, length, heads, d_model // heads)
    torch.testing.assert_close(block(x, x, x), x, atol=1e-5, rtol=1e-5)


def test_fedformer_mode_sets_are_seeded_and_in_range() -> None:
    a = make("fedformer", h=512).mode_sets
    b = make("fedformer", h=512).mode_sets
    c = make("fedformer", h=512, mode_seed=1).mode_sets
    assert a == b and a["encoder"] != c["encoder"]
    assert len(a["encoder"]) == len(a["cross_kv"]) == 32 and a["encoder"] != a["cross_kv"]
    assert all(0 <= i <= 256 for i in a["encoder"]) and a["encoder"] == sorted(set(a["encoder"]))
    assert a["decoder"] == a["cross_q"] == [0]  # one decoder step: only the DC bin exists
    low = make("fedformer", h=512, target_win=8, label_len=40, mode_select="low").mode_sets
    assert low["encoder"] == list(range(32)) and low["decoder"] == list(range(25))


@pytest.mark.parametrize("name", ["autoformer", "fedformer"])
@pytest.mark.parametrize("label_len", [0, 10])
def test_decomposition_decoder_input_is_label_len_plus_target_win(name: str, label_len: int) -> None:
    model = make(name, target_win=3, label_len=label_len)
    seen = []
    model.net.dec_embedding.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].shape))
    assert model(torch.randn(2, H, 4)).shape == (2, 3, 3)
    assert seen == [torch.Size([2, label_len + 3, 4])]
    with pytest.raises(FlapinvError, match="label_len"):
        make(name, label_len=H + 1)


def test_nlinear_is_shift_equivariant() -> None:
    model = make("nlinear", target_win=2)
    x = torch.randn(3, H, 4)
    c = torch.tensor([0.5, -2.0, 1.0, 3.0])
    shift = model(x + c) - model(x)
    expected = (c @ model.channel_mixing.weight.T).expand(3, 2, 3)
    torch.testing.assert_close(shift, expected, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("name", ["linear", "nlinear"])
@pytest.mark.parametrize("individual", [False, True])
def test_linear_time_map_works_channel_by_channel(name: str, individual: bool) -> None:
    model = make(name, f=5, h=512, individual=individual)
    temporal = 5 * (512 + 1) if individual else 512 + 1
    assert count_parameters(model) == temporal + (5 * 3 + 3)
    x = torch.randn(2, 512, 5)
    bumped = x.clone()
    bumped[:, :, 2] += torch.randn(2, 512)
    with torch.no_grad():
        changed = (model.time_map(bumped) - model.time_map(x)).abs().amax(dim=(0, 1)) > 0
        same_series = model.time_map(x[:, :, :1].expand(2, 512, 5))
    assert changed.tolist() == [False, False, True, False, False]
    spread = (same_series - same_series[:, :, :1]).abs().amax().item()
    assert (spread > 1e-3) if individual else (spread < 1e-6)


def test_configs_reject_bad_values() -> None:
    with pytest.raises(FlapinvError, match=r"unknown key 'd_modl'"):
        make("transformer", d_modl=8)
    with pytest.raises(FlapinvError, match=r"n_heads: 3 must divide d_model = 40"):
        make("fedformer", n_heads=3)
    with pytest.raises(FlapinvError, match=r"mode_select"):
        make("fedformer", mode_select="lowest")
    with pytest.raises(FlapinvError, match=r"dropout"):
        make("informer", dropout=1.0)
    with pytest.raises(FlapinvError, match=r"activation"):
        make("autoformer", activation="tanh")


@pytest.mark.parametrize("name", list(BASELINE_REGISTRY))
def test_registry_round_trips_configs(name: str) -> None:
    model = make(name)
    rebuilt = make(name, **dataclasses.asdict(model.config))
    assert rebuilt.config == model.config
    torch.testing.assert_close(rebuilt.eval()(torch.ones(1, H, 4)), model.eval()(torch.ones(1, H, 4)))


# --- configs --------------------------------------------------------------------------------

CONFIGS = sorted(CONFIG_DIR.glob("*.toml"))
EXPECTED = {f"{ds}-{m}.toml" for ds in DATASETS for m in [*BASELINE_REGISTRY, "seq2seq", "seq2seq-asl"]}


def test_every_dataset_has_every_model_config() -> None:
    assert EXPECTED <= {p.name for p in CONFIGS}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_config_loads_and_builds(path: Path) -> None:
    for preset in (None, "quick"):
        cfg = load_config(path, preset=preset)
        f, fs = CONFIG_DATASETS[cfg.dataset]
        model = build_model(cfg.model_name, cfg.model_args, f, cfg.feature_win, cfg.target_win, fs)
        assert count_parameters(model) > 0
        with torch.no_grad():
            assert model.eval()(torch.randn(1, cfg.feature_win, f)).shape == (1, cfg.target_win, 3)


@pytest.mark.parametrize("path", [p for p in CONFIGS if p.name in EXPECTED], ids=lambda p: p.name)
def test_config_shares_data_training_and_quick_preset_with_seq2seq_asl(path: Path) -> None:
    """The benchmark's models share split, windows and training settings (the embedded
    preset is sized for a flight controller and is not one of them)."""
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    reference = tomllib.loads((CONFIG_DIR / f"{raw['dataset']}-seq2seq-asl.toml").read_text(encoding="utf-8"))
    for table in (raw, reference):
        table.pop("model_name")
        table.pop("model_args")
    assert raw == reference


def test_seq2seq_configs_have_no_asl() -> None:
    for ds in DATASETS:
        cfg = load_config(CONFIG_DIR / f"{ds}-seq2seq.toml")
        assert cfg.model_name == "seq2seq" and cfg.model_args["use_asl"] is False
    oil = load_config(CONFIG_DIR / "oil-bayiz-seq2seq.toml")
    model = build_model(oil.model_name, oil.model_args, 5, oil.feature_win, oil.target_win, 25.0)
    assert count_parameters(model) == 272_791  # the official PRSSM Seq2seq without ASL


def test_fedformer_config_modes_are_reproducible_across_builds() -> None:
    cfg = load_config(CONFIG_DIR / "bench-air-fedformer.toml")
    models = [build_model(cfg.model_name, cfg.model_args, 4, cfg.feature_win, 1, 5000.0) for _ in range(2)]
    assert isinstance(models[0], FEDformerModel)
    assert models[0].mode_sets == models[1].mode_sets
    assert np.all(np.diff(models[0].mode_sets["encoder"]) > 0)
