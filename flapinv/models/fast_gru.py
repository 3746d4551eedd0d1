"""A GRU layer with a hand-written backward pass, numerically equivalent to ``torch.nn.GRU``.

Why: on the CPU, ``nn.GRU`` under autograd records about twenty autograd nodes per time step (the
cell's matmul, chunks and element-wise ops), and its backward replays them one by one: for the
paper's 512-step encoder at batch 64 the recurrence is mostly dispatch and allocation overhead.
Here the forward pass runs the same equations without autograd, in chunks of about
:data:`CHUNK_ROWS` (step × batch) rows whose buffers stay in cache, and turns each chunk's gate
activations into the coefficients that map dL/dh' of a step to the gradients of its
pre-activations, a few vectorised operations per chunk. Backpropagation through time then costs
four operations per step (one of them the step's ``dG · W_hh`` product), and the weight gradients
are one product per chunk. Two CPU costs shape the code: torch's ``tanh`` is about three times
slower than its ``sigmoid``, so the n gate is computed as tanh(a) = 2σ(2a) − 1 (same value to
float rounding); and element-wise operations that read or write strided gate slices are several
times slower than on contiguous memory, so a chunk's gate slices are copied contiguous once and
its coefficients stacked in one operation.

Equations (those of ``nn.GRU``; W and b hold the r, z, n blocks in that order)::

    r = σ(W_ir x + b_ir + W_hr h + b_hr)      z = σ(W_iz x + b_iz + W_hz h + b_hz)
    n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))
    h' = (1 − z) ⊙ n + z ⊙ h = n + z ⊙ (h − n)

:func:`gru_forward` reads its weights from an ``nn.GRU`` module, so a model keeps the module (its
state_dict keys, exporters and evaluation see a standard GRU) and only the training step takes
this path. Dropout between stacked layers uses ``F.dropout``: the same distribution as
``nn.GRU``'s, not the same random stream.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn
from torch.nn import functional as F

CHUNK_ROWS = 1024  # time steps × batch rows processed together: the chunk's buffers stay in cache


def _chunks(steps: int, batch: int) -> list[tuple[int, int]]:
    """Consecutive [start, stop) step ranges of about CHUNK_ROWS rows each."""
    size = max(1, CHUNK_ROWS // batch)
    return [(s, min(s + size, steps)) for s in range(0, steps, size)]


class _GRULayer(torch.autograd.Function):
    """One unidirectional GRU layer over a time-major sequence.

    The forward pass saves, per step, the input state h, the update gate z, and the coefficients
    that turn dL/dh' into the gradients of the three hidden-side pre-activations (r, z, n) and of
    the input-side n pre-activation (the input-side r and z ones equal the hidden-side ones).
    """

    @staticmethod
    def forward(
        ctx: Any, x: Tensor, h0: Tensor, w_ih: Tensor, w_hh: Tensor, b_ih: Tensor, b_hh: Tensor
    ) -> tuple[Tensor, Tensor]:
        """x [T, B, I], h0 [B, H] → outputs [T, B, H] and the last state [B, H]."""
        steps, batch, n_in = x.shape
        hid = h0.shape[1]
        states = x.new_empty(steps + 1, batch, hid)  # states[t] is the input state of step t
        states[0] = h0
        z_all = x.new_empty(steps, batch, hid)
        coef = x.new_empty(steps, batch, 3, hid)  # r, z, n blocks of the hidden side
        dn_all = x.new_empty(steps, batch, hid)  # n block of the input side
        # tanh(a) = 2σ(2a) − 1: torch's CPU sigmoid is about 3x faster than its tanh. The input side
        # of the n gate is doubled here and the hidden side in the step's addcmul (value=2); the
        # r and z biases of the hidden side join the input side's.
        w_ih_t = torch.cat((w_ih[: 2 * hid], 2.0 * w_ih[2 * hid :])).t()
        b_in = torch.cat((b_ih[: 2 * hid] + b_hh[: 2 * hid], 2.0 * b_ih[2 * hid :]))
        b_hn = b_hh[2 * hid :]
        w_hh_t = w_hh.t()
        size = max(1, CHUNK_ROWS // batch)
        gi = x.new_empty(size, batch, 3 * hid)
        gh = x.new_empty(size, batch, 3 * hid)  # W_hh h (+ b_hn on the n block)
        rz = x.new_empty(size, batch, 2 * hid)
        n = x.new_empty(size, batch, hid)
        hn = x.new_empty(size, batch, hid)  # h − n
        gi_rz, gi_n = gi[..., : 2 * hid].unbind(0), gi[..., 2 * hid :].unbind(0)
        gh_t, gh_rz, gh_n = gh.unbind(0), gh[..., : 2 * hid].unbind(0), gh[..., 2 * hid :].unbind(0)
        rz_t, r_t, zc_t = rz.unbind(0), rz[..., :hid].unbind(0), rz[..., hid:].unbind(0)
        n_t, hn_t, h_t = n.unbind(0), hn.unbind(0), states.unbind(0)
        for s0, s1 in _chunks(steps, batch):
            m = s1 - s0
            torch.addmm(b_in, x[s0:s1].reshape(m * batch, n_in), w_ih_t, out=gi[:m].view(m * batch, 3 * hid))
            for i in range(m):
                t = s0 + i
                torch.mm(h_t[t], w_hh_t, out=gh_t[i])
                gh_n[i].add_(b_hn)
                torch.add(gi_rz[i], gh_rz[i], out=rz_t[i]).sigmoid_()
                torch.addcmul(gi_n[i], r_t[i], gh_n[i], value=2.0, out=n_t[i]).sigmoid_()
                n_t[i].mul_(2.0).sub_(1.0)
                torch.sub(h_t[t], n_t[i], out=hn_t[i])
                torch.addcmul(n_t[i], zc_t[i], hn_t[i], out=h_t[t + 1])
            # The chunk's derivatives from contiguous copies of its gate slices: on the CPU,
            # element-wise operations reading or writing strided slices are several times slower.
            z = z_all[s0:s1]
            z.copy_(rz[:m, :, hid:])
            r = rz[:m, :, :hid].contiguous()
            nc, dn = n[:m], dn_all[s0:s1]
            omz = torch.rsub(z, 1.0)
            torch.addcmul(omz, omz, nc * nc, value=-1.0, out=dn)  # dh'/dn · dn/dn_pre = (1 − z)(1 − n²)
            c_n = dn * r
            dn_gh = c_n * gh[:m, :, 2 * hid :].contiguous()
            c_r = torch.addcmul(dn_gh, dn_gh, r, value=-1.0)  # · r(1 − r) · (W_hn h + b_hn)
            c_z = hn[:m] * (z * omz)  # (h − n) · z(1 − z)
            torch.stack((c_r, c_z, c_n), dim=2, out=coef[s0:s1])
        ctx.save_for_backward(x, w_ih, w_hh, states, z_all, coef, dn_all)
        return states[1:], states[steps].clone()

    @staticmethod
    def backward(ctx: Any, grad_out: Tensor | None, grad_last: Tensor | None) -> tuple[Tensor | None, ...]:
        x, w_ih, w_hh, states, z_all, coef, dn_all = ctx.saved_tensors
        steps, batch, n_in = x.shape
        hid = states.shape[2]
        carry = torch.zeros_like(states[0]) if grad_last is None else grad_last  # dL/dh of the last state
        size = max(1, CHUNK_ROWS // batch)
        total = x.new_empty(size, batch, hid)  # dL/dh' of each step: its output's gradient + the recurrent one
        dgh = x.new_empty(size, batch, 3, hid)  # gradients of the hidden-side pre-activations
        grad_x = x.new_empty(steps, batch, n_in)
        grad_x_t = x.new_empty(n_in, size * batch)
        # Weight gradients accumulate transposed, and dx is computed transposed: for these skinny shapes
        # MKL is several times faster that way on this machine (a 2048-row chunk of the paper's encoder:
        # x_cᵀ·dgi 0.28 ms against dgiᵀ·x_c 1.4 ms, W_ihᵀ·dgiᵀ 0.34 ms against dgi·W_ih 1.2 ms).
        grad_w_ih_t, grad_w_hh_t = w_ih.new_zeros(n_in, 3 * hid), w_hh.new_zeros(hid, 3 * hid)
        grad_b_ih = w_ih.new_zeros(3 * hid)
        grad_b_hh = w_ih.new_zeros(3 * hid)
        go_t = None if grad_out is None else grad_out.unbind(0)
        total_t, z_t = total.unbind(0), z_all.unbind(0)
        dgh_t, dgh_flat_t, coef_t = dgh.unbind(0), dgh.view(size, batch, 3 * hid).unbind(0), coef.unbind(0)
        for s0, s1 in reversed(_chunks(steps, batch)):
            m = s1 - s0
            for i in range(m - 1, -1, -1):
                t = s0 + i
                if go_t is None:
                    total_t[i].copy_(carry)
                else:
                    torch.add(go_t[t], carry, out=total_t[i])
                torch.mul(total_t[i].unsqueeze(1), coef_t[t], out=dgh_t[i])
                carry = torch.addmm(torch.mul(total_t[i], z_t[t]), dgh_flat_t[i], w_hh)
            rows = m * batch
            dgh_flat = dgh[:m].view(rows, 3 * hid)
            # the input side: r and z blocks as the hidden side's, the n block its own
            dgi_rz, dgi_n = dgh_flat[:, : 2 * hid], (total[:m] * dn_all[s0:s1]).view(rows, hid)
            x_c = x[s0:s1].reshape(rows, n_in)
            grad_w_hh_t.addmm_(states[s0:s1].reshape(rows, hid).t(), dgh_flat)
            grad_b_hh += dgh_flat.sum(0)
            grad_w_ih_t[:, : 2 * hid].addmm_(x_c.t(), dgi_rz)
            grad_w_ih_t[:, 2 * hid :].addmm_(x_c.t(), dgi_n)
            grad_b_ih[: 2 * hid] += dgi_rz.sum(0)
            grad_b_ih[2 * hid :] += dgi_n.sum(0)
            torch.mm(w_ih[: 2 * hid].t(), dgi_rz.t(), out=grad_x_t[:, :rows])
            grad_x_t[:, :rows].addmm_(w_ih[2 * hid :].t(), dgi_n.t())
            grad_x[s0:s1].view(rows, n_in).copy_(grad_x_t[:, :rows].t())
        return grad_x, carry, grad_w_ih_t.t().contiguous(), grad_w_hh_t.t().contiguous(), grad_b_ih, grad_b_hh


def gru_forward(module: nn.GRU, x: Tensor, h0: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """``module(x, h0)`` computed by :class:`_GRULayer` with ``module``'s weights (same outputs, same shapes).

    Supports stacked, bidirectional and batch-first GRUs with biases; ``x`` is batched
    ([B, T, I] or [T, B, I] per ``batch_first``).
    """
    if not module.bias or module.proj_size:
        raise ValueError("gru_forward: needs a GRU with biases and no projection")
    seq = x.transpose(0, 1) if module.batch_first else x
    steps, batch, _ = seq.shape
    dirs = 2 if module.bidirectional else 1
    if h0 is None:
        h0 = seq.new_zeros(module.num_layers * dirs, batch, module.hidden_size)
    last = []
    layer_in = seq.contiguous()
    for layer in range(module.num_layers):
        outs = []
        for d in range(dirs):
            sfx = f"_l{layer}{'_reverse' if d else ''}"
            inp = layer_in.flip(0) if d else layer_in
            out, h_n = _GRULayer.apply(
                inp,
                h0[layer * dirs + d],
                getattr(module, f"weight_ih{sfx}"),
                getattr(module, f"weight_hh{sfx}"),
                getattr(module, f"bias_ih{sfx}"),
                getattr(module, f"bias_hh{sfx}"),
            )
            outs.append(out.flip(0) if d else out)
            last.append(h_n)
        layer_in = outs[0] if dirs == 1 else torch.cat(outs, dim=-1)
        if module.dropout and module.training and layer < module.num_layers - 1:
            layer_in = F.dropout(layer_in, module.dropout, training=True)
    output = layer_in.transpose(0, 1) if module.batch_first else layer_in
    return output, torch.stack(last, dim=0)


def use_fast_recurrence(model: nn.Module, enabled: bool) -> int:
    """Switch every submodule of ``model`` with a ``fast_recurrence`` flag; returns how many there were."""
    found = 0
    for module in model.modules():
        if hasattr(module, "fast_recurrence"):
            module.fast_recurrence = enabled  # type: ignore[assignment]  # a plain attribute, not a submodule
            found += 1
    return found
