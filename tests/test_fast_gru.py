"""The fast GRU (hand-written backward) against torch.nn.GRU: outputs and every gradient."""

from __future__ import annotations

import pytest
import torch

from flapinv.models import build_model, fast_gru
from flapinv.models.fast_gru import gru_forward, use_fast_recurrence
from flapinv.train.malloc import OPT_OUT, keep_freed_memory

# float32, 60 recurrent steps: both sides round differently; the largest difference seen on this
# machine is ~1e-6 of the largest value, so 2e-5 of it (absolute) leaves room and still catches a
# wrong gate or a missing gradient term (those are O(1) of the value).
REL_TOL = 2e-5


def _close(a: torch.Tensor, b: torch.Tensor, what: str) -> None:
    scale = float(b.abs().max()) or 1.0
    err = float((a - b).abs().max())
    assert err <= REL_TOL * scale, f"{what}: max |fast - nn.GRU| = {err:.3g}, scale {scale:.3g}"


def _run(gru: torch.nn.GRU, x: torch.Tensor, h0: torch.Tensor | None, fast: bool, weights: tuple) -> dict:
    x = x.detach().clone().requires_grad_(True)
    h = None if h0 is None else h0.detach().clone().requires_grad_(True)
    gru.zero_grad(set_to_none=True)
    out, h_n = gru_forward(gru, x, h) if fast else gru(x, h)
    w_out, w_h = weights
    loss = (out * w_out).sum() + (h_n * w_h).sum() + (out**2).mean()
    loss.backward()
    res = {"out": out.detach(), "h_n": h_n.detach(), "dx": x.grad}
    if h is not None:
        res["dh0"] = h.grad
    res.update({f"d{name}": p.grad for name, p in gru.named_parameters()})
    return res


@pytest.mark.parametrize("chunk_rows", [16, 2048])  # several chunks with a short last one; one chunk
@pytest.mark.parametrize(
    ("layers", "bidirectional", "batch_first", "with_h0", "reverse"),
    [
        (1, False, True, False, False),  # the paper's encoder
        (1, False, True, True, True),  # an initial state and time-reversed input
        (2, True, False, True, False),
        (3, False, True, True, True),
    ],
)
def test_fast_gru_matches_nn_gru(
    monkeypatch: pytest.MonkeyPatch,
    chunk_rows: int,
    layers: int,
    bidirectional: bool,
    batch_first: bool,
    with_h0: bool,
    reverse: bool,
) -> None:
    monkeypatch.setattr(fast_gru, "CHUNK_ROWS", chunk_rows)
    torch.manual_seed(0)
    batch, steps, n_in, hid = 5, 60, 7, 9
    gru = torch.nn.GRU(n_in, hid, num_layers=layers, bidirectional=bidirectional, batch_first=batch_first)
    dirs = 2 if bidirectional else 1
    x = torch.randn(batch, steps, n_in) if batch_first else torch.randn(steps, batch, n_in)
    if reverse:
        x = x.flip(1 if batch_first else 0)
    h0 = torch.randn(layers * dirs, batch, hid) if with_h0 else None
    out_shape = (batch, steps, dirs * hid) if batch_first else (steps, batch, dirs * hid)
    weights = (torch.randn(out_shape), torch.randn(layers * dirs, batch, hid))
    ref = _run(gru, x, h0, False, weights)
    fast = _run(gru, x, h0, True, weights)
    assert ref.keys() == fast.keys()
    for key in ref:
        assert fast[key].shape == ref[key].shape, key
        _close(fast[key], ref[key], key)


def test_fast_gru_with_only_the_last_state_used() -> None:
    """A loss on h_n alone (no gradient reaches the outputs) still gets every gradient right."""
    torch.manual_seed(1)
    gru = torch.nn.GRU(4, 6, batch_first=True)
    x = torch.randn(3, 40, 4, requires_grad=True)
    grads = []
    for fast in (False, True):
        gru.zero_grad(set_to_none=True)
        x.grad = None
        _, h_n = gru_forward(gru, x) if fast else gru(x)
        h_n.sum().backward()
        grads.append([x.grad.clone()] + [p.grad.clone() for p in gru.parameters()])
    for a, b in zip(grads[1], grads[0], strict=True):
        _close(a, b, "gradient")


SMALL = dict(enc_embedding_size=6, enc_hidden_size=12, dec_embedding_size=5, dec_hidden_size=10)


def _model(**over: object) -> torch.nn.Module:
    torch.manual_seed(0)
    return build_model("seq2seq", {**SMALL, "asl": {"freq_threshold": 20.0}, **over}, 4, 48, 2, 100.0)


@pytest.mark.parametrize("chunk_rows", [16, 2048])  # several chunks with a short last one; one chunk
@pytest.mark.parametrize(
    "over",
    [{}, {"enc_bidirectional": True}, {"attention_heads": 2}],
)
def test_seq2seq_training_step_is_the_same_with_the_fast_recurrence(
    monkeypatch: pytest.MonkeyPatch, chunk_rows: int, over: dict
) -> None:
    """Same loss and gradients (ASL dropout included: same seed, same masks), same state_dict, same
    attention weights; the fast GRU against nn.GRU inside the model."""
    monkeypatch.setattr(fast_gru, "CHUNK_ROWS", chunk_rows)
    model = _model(**over)
    keys = list(model.state_dict())
    x, y = torch.randn(6, 48, 4), torch.randn(6, 2, 3)
    results = []
    for fast in (False, True):
        assert use_fast_recurrence(model, fast) == 1
        model.train()
        model.zero_grad(set_to_none=True)
        torch.manual_seed(5)
        loss = torch.nn.functional.l1_loss(model(x), y)
        loss.backward()
        results.append((loss.detach(), {n: p.grad.clone() for n, p in model.named_parameters()}, model.last_attention))
    assert list(model.state_dict()) == keys
    _close(results[1][0], results[0][0], "loss")
    assert results[1][2].shape == results[0][2].shape
    _close(results[1][2], results[0][2], "attention weights")
    for name in results[0][1]:
        _close(results[1][1][name], results[0][1][name], name)


def test_inference_always_runs_nn_gru() -> None:
    """Evaluation and export (eval mode or no gradients) see the standard module: bit-identical."""
    model = _model()
    x = torch.randn(3, 48, 4)
    with torch.no_grad():
        torch.manual_seed(3)  # the same ASL dropout masks
        ref_train = model.train()(x)
        ref_eval = model.eval()(x)
    use_fast_recurrence(model, True)
    with torch.no_grad():
        torch.manual_seed(3)
        assert torch.equal(model.train()(x), ref_train)
    assert torch.equal(model.eval()(x), ref_eval)


def test_malloc_setting_respects_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(OPT_OUT, "system")
    assert keep_freed_memory() is False
    monkeypatch.delenv(OPT_OUT)
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "131072")
    assert keep_freed_memory() is False
