"""Seq2Seq: shapes, batch-position independence, attention form, parameter counts, registry errors."""

from __future__ import annotations

import pytest
import torch

from flapinv.errors import FlapinvError
from flapinv.models import ASLConfig, Seq2Seq, Seq2SeqConfig, build_model, count_parameters
from flapinv.models.registry import MODEL_REGISTRY

SMALL = dict(
    enc_embedding_size=6,
    enc_hidden_size=12,
    dec_embedding_size=5,
    dec_hidden_size=10,
    asl={"freq_threshold": 20.0},
)


def make_model(target_win: int = 1, h: int = 48, f: int = 4, fs: float = 100.0, **overrides) -> Seq2Seq:
    torch.manual_seed(0)
    args = {**SMALL, **overrides}
    return build_model("seq2seq", args, n_features=f, feature_win=h, target_win=target_win, fs=fs)


@pytest.mark.parametrize("target_win", [1, 5])
@pytest.mark.parametrize("heads", [1, 4])
@pytest.mark.parametrize(("layers", "bidirectional"), [(1, False), (2, True)])
def test_output_shape(target_win: int, heads: int, layers: int, bidirectional: bool) -> None:
    model = make_model(target_win, attention_heads=heads, enc_num_layers=layers, enc_bidirectional=bidirectional)
    y = model(torch.randn(3, 48, 4))
    assert y.shape == (3, target_win, 3)
    assert model.last_attention.shape == (3, target_win, heads, 48)
    torch.testing.assert_close(model.last_attention.sum(-1), torch.ones(3, target_win, heads))


@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"positional_encoding": True},
        {"positional_encoding": True, "concat_asl": True, "enc_bidirectional": True, "enc_num_layers": 2},
        {"use_asl": False, "attention_heads": 3},
    ],
)
def test_sample_does_not_depend_on_batch_position(overrides: dict) -> None:
    model = make_model(target_win=3, **overrides).eval()
    torch.manual_seed(4)
    batch = torch.randn(7, 48, 4)
    with torch.no_grad():
        full = model(batch)
        for i in (0, 4, 6):
            single = model(batch[i : i + 1])
            torch.testing.assert_close(single[0], full[i], atol=1e-6, rtol=0)


def test_positional_encoding_is_indexed_by_time_step() -> None:
    model = make_model(positional_encoding=True)
    pe = model.pos_encoding
    assert pe.shape == (48, 4)
    torch.testing.assert_close(pe[0], torch.tensor([0.0, 1.0, 0.0, 1.0]))
    assert (pe[1:] - pe[:-1]).abs().amax(dim=1).min() > 0  # every step gets its own offset
    odd = make_model(f=5, positional_encoding=True, concat_asl=True)  # 2F = 10 channels
    assert odd.pos_encoding.shape == (48, 10)
    assert "pos_encoding" not in model.state_dict()


def test_concat_asl_doubles_encoder_input_channels() -> None:
    model = make_model(target_win=2, concat_asl=True)
    assert model.enc_embedding.in_features == 8
    assert model.enc_residual.in_features == 8
    assert model.dec_init.in_features == 8
    assert model(torch.randn(2, 48, 4)).shape == (2, 2, 3)


def test_single_head_attention_is_bahdanau() -> None:
    model = make_model(attention_heads=1)
    attn = model.attention
    assert attn.out_proj is None
    torch.manual_seed(5)
    enc_out = torch.randn(2, 48, 12)
    h = torch.randn(2, 10)
    context, alpha = attn(attn.project_keys(enc_out), enc_out, h)
    # score_t = v·tanh(W[enc_t; h] + b) with W = [W_key | W_query].
    w = torch.cat([attn.key_proj.weight, attn.query_proj.weight], dim=1)
    cat = torch.cat([enc_out, h[:, None, :].expand(2, 48, 10)], dim=-1)
    scores = torch.tanh(cat @ w.T + attn.key_proj.bias) @ attn.v[0]
    expected_alpha = torch.softmax(scores, dim=1)
    torch.testing.assert_close(alpha[:, 0], expected_alpha)
    torch.testing.assert_close(context, torch.einsum("bt,btk->bk", expected_alpha, enc_out))


def test_decoding_is_autoregressive_without_teacher_forcing() -> None:
    short = make_model(target_win=1).eval()
    long = make_model(target_win=4).eval()
    long.load_state_dict(short.state_dict())
    x = torch.randn(3, 48, 4)
    with torch.no_grad():
        torch.testing.assert_close(long(x)[:, :1], short(x))


def test_gradients_reach_every_parameter() -> None:
    model = make_model(
        target_win=3,
        attention_heads=2,
        concat_asl=True,
        enc_bidirectional=True,
        enc_num_layers=2,
        positional_encoding=True,
        asl={"freq_threshold": 20.0, "per_freq_layer": True, "complexify": True},
    ).train()
    model(torch.randn(4, 48, 4)).abs().sum().backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


def paper_bench_air_parameters(f: int, h: int, fs: float, f_max: float, emb: int = 10, hid: int = 110) -> int:
    """Hand count of the official best "ours" Seq2Seq + ASL (1 unidirectional layer, out 3)."""
    out = 3
    n_bins = min(int(f_max * h / fs) + 1, h // 2 + 1)
    asl = (3 * hid + hid) + (n_bins * hid * n_bins + n_bins)  # projection + gate FC
    enc_embedding = f * emb + emb
    encoder_gru = 3 * hid * (emb + hid) + 2 * 3 * hid
    enc_residual = f * hid + hid
    enc_to_dec = hid * hid + hid
    attention = (hid + hid) * hid + hid + hid  # W on [enc; h] with bias, v without
    dec_init = f * out + out
    dec_embedding = out * emb + emb
    decoder_gru_cell = 3 * hid * ((emb + hid) + hid) + 2 * 3 * hid
    dec_output = (hid + hid + emb) * out + out
    return (
        asl
        + enc_embedding
        + encoder_gru
        + enc_residual
        + enc_to_dec
        + attention
        + dec_init
        + dec_embedding
        + decoder_gru_cell
        + dec_output
    )


def test_paper_bench_air_parameter_count() -> None:
    # Official best "ours" (docs/reference-implementation.md §2): 208,500 at f_max 210, 203,769 at 200.
    # Our per_freq_layer=False equals the official per_freq_layer=True (which shares one module),
    # skip and positional encoding add no parameters, so the counts match exactly.
    args = {"asl": {"freq_threshold": 210.0, "gate": True, "per_freq_layer": False, "skip": False}}
    model = build_model("seq2seq", args, n_features=4, feature_win=512, target_win=1, fs=5000.0)
    assert paper_bench_air_parameters(4, 512, 5000.0, 210.0) == 208_500
    assert count_parameters(model) == 208_500
    args["asl"]["freq_threshold"] = 200.0
    model = build_model("seq2seq", args, n_features=4, feature_win=512, target_win=1, fs=5000.0)
    assert count_parameters(model) == paper_bench_air_parameters(4, 512, 5000.0, 200.0) == 203_769
    assert model(torch.randn(2, 512, 4)).shape == (2, 1, 3)


def test_oil_tank_parameter_counts() -> None:
    # Same sizes on Bayiz & Cheng (F=5, H=256, fs=25 Hz). The official runs used "200 Hz" with a
    # hard-coded fs=5000, i.e. 11 bins; at the real 25 Hz that is f_max = 10·25/256 ≈ 0.98 Hz.
    model = build_model("seq2seq", {"asl": {"freq_threshold": 10 * 25 / 256}}, 5, 256, 1, 25.0)
    assert model.asl.n_bins == 11
    assert count_parameters(model) == paper_bench_air_parameters(5, 256, 25.0, 10 * 25 / 256) == 168_682
    # The official PRSSM Seq2seq without ASL (emb 130, hid 90, bidirectional): 272,791.
    no_asl = {
        "use_asl": False,
        "enc_embedding_size": 130,
        "enc_hidden_size": 90,
        "enc_bidirectional": True,
        "dec_embedding_size": 130,
        "dec_hidden_size": 90,
    }
    assert count_parameters(build_model("seq2seq", no_asl, 5, 256, 1, 25.0)) == 272_791


def test_build_model_rejects_unknown_keys_and_wrong_types() -> None:
    with pytest.raises(FlapinvError, match=r"unknown key 'enc_hiden_size'; allowed: .*enc_hidden_size"):
        build_model("seq2seq", {"enc_hiden_size": 10}, 4, 64, 1, 100.0)
    nested = r"model_args\.asl: unknown key 'hidden_size'; allowed: .*freq_threshold"
    with pytest.raises(FlapinvError, match=nested):
        build_model("seq2seq", {"asl": {"hidden_size": 10}}, 4, 64, 1, 100.0)
    with pytest.raises(FlapinvError, match=r"model_args\.enc_hidden_size: expected int"):
        build_model("seq2seq", {"enc_hidden_size": "110"}, 4, 64, 1, 100.0)
    with pytest.raises(FlapinvError, match=r"model_args\.use_asl: expected bool"):
        build_model("seq2seq", {"use_asl": 1}, 4, 64, 1, 100.0)
    with pytest.raises(FlapinvError, match=r"model_args\.asl\.phase_encoding"):
        build_model("seq2seq", {"asl": {"phase_encoding": "polar"}}, 4, 64, 1, 100.0)
    with pytest.raises(FlapinvError, match="attention_heads"):
        build_model("seq2seq", {"attention_heads": 11}, 4, 64, 1, 100.0)
    with pytest.raises(FlapinvError, match="unknown model 'lstm'"):
        build_model("lstm", {}, 4, 64, 1, 100.0)
    with pytest.raises(FlapinvError) as err:
        build_model("seq2seq", {"bogus": 1}, 4, 64, 1, 100.0)
    assert "\n" not in str(err.value)


def test_registry_round_trips_nested_config() -> None:
    import dataclasses

    model = make_model(asl={"freq_threshold": 20.0, "complexify": True}, attention_heads=2)
    args = dataclasses.asdict(model.config)
    rebuilt = build_model("seq2seq", args, 4, 48, 1, 100.0)
    assert rebuilt.config == model.config
    assert isinstance(rebuilt.config.asl, ASLConfig)
    coerced = build_model("seq2seq", {"asl": {"freq_threshold": 5}}, 4, 48, 1, 100.0)
    assert coerced.config.asl.freq_threshold == 5.0  # int accepted for a float field
    assert MODEL_REGISTRY["seq2seq"] == (Seq2SeqConfig, Seq2Seq)
