"""Golden model: the C int8 kernel's exact integer arithmetic in numpy (batch-vectorized).

This is the reference the C int8 path must match bit for bit; every operation here has
a one-line counterpart in ``c_src/flapinv_s8.c`` (same names). Integer products are
exact: matrix products run in float64 (single-threaded torch BLAS, far faster than
numpy's threaded BLAS on a loaded machine), which is exact for the int32-bounded sums
proven by :mod:`flapinv.export.int8_model`, then become int64. Float appears only at the two
boundaries (input quantization and output dequantization), as float32 operations in the
same order as the C code (compile the C with ``-ffp-contract=off``).
"""

from __future__ import annotations

import numpy as np
import torch

from flapinv.export.int8_model import LUT_SHIFT, QFC, RQ_LIMIT, IntModel, QScale

I64 = np.int64


def rq(acc: np.ndarray, mult: np.ndarray | int, shift: np.ndarray | int) -> np.ndarray:
    """(acc·m + 2^(s−1)) >> s with a floor shift, saturated to [−2^28, 2^28 − 1] (one SSAT #29 on Arm)."""
    mult = np.asarray(mult, dtype=I64)
    shift = np.asarray(shift, dtype=I64)
    out = (acc.astype(I64) * mult + np.left_shift(I64(1), shift - 1)) >> shift
    return np.clip(out, -RQ_LIMIT, RQ_LIMIT - 1)


def rq_scale(acc: np.ndarray, s: QScale) -> np.ndarray:
    return rq(acc, s.mult, s.shift)


def matmul_exact(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact integer product of integer-valued arrays (|sums| < 2^53) via float64."""
    out = torch.matmul(
        torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64)),
        torch.from_numpy(np.ascontiguousarray(b, dtype=np.float64)),
    )
    return out.numpy().astype(I64)


def fc(q: QFC, x: np.ndarray) -> np.ndarray:
    """rq(bias + W·x) per row; x [..., in] integers."""
    return rq(matmul_exact(x, q.w_t64) + q.bias.astype(I64), q.mult, q.shift)


def sat(x: np.ndarray, lo: int, hi: int) -> np.ndarray:
    return np.clip(x, lo, hi)


def mulq15(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Q0.15 product with rounding: (a·b + 2^14) >> 15."""
    return (a.astype(I64) * b.astype(I64) + (1 << 14)) >> 15


def lut(table: np.ndarray, x: np.ndarray) -> np.ndarray:
    """σ or tanh of Q3.12 ``x`` by table lookup with linear interpolation → Q0.15."""
    t = table.astype(I64)
    u = x.astype(I64) + 32768
    idx = u >> LUT_SHIFT
    frac = u & ((1 << LUT_SHIFT) - 1)
    return t[idx] + (((t[idx + 1] - t[idx]) * frac + (1 << (LUT_SHIFT - 1))) >> LUT_SHIFT)


def exp_lut(table: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """exp of Q.12 ``xs`` ∈ [−16, 0] → Q0.20."""
    t = table.astype(I64)
    u = -xs.astype(I64)
    idx = np.minimum(u >> 8, len(t) - 1)
    nxt = np.minimum(idx + 1, len(t) - 1)
    frac = np.where(idx >= len(t) - 1, 0, u & 255)
    return t[idx] - (((t[idx] - t[nxt]) * frac + 128) >> 8)


def isqrt(p: np.ndarray) -> np.ndarray:
    """floor(√p) exactly for 0 ≤ p < 2^31."""
    m = np.floor(np.sqrt(p.astype(np.float64))).astype(I64)
    m -= (m * m > p).astype(I64)
    m += ((m + 1) * (m + 1) <= p).astype(I64)
    return m


def div_round(n: np.ndarray, d: np.ndarray) -> np.ndarray:
    """n / d rounded half away from zero (d > 0)."""
    q = (np.abs(n) + d // 2) // d
    return np.where(n < 0, -q, q)


def quantize_input(int_model: IntModel, x: np.ndarray) -> np.ndarray:
    """Raw forces → int16 model input: v = x·mul; v += add; v += 0.5; clamp to ±limit; floor (float32 steps)."""
    f32 = np.float32
    lim = f32(int_model.limits["x"])
    v = (x.astype(f32) * int_model.in_mul.astype(f32)).astype(f32)
    v = (v + int_model.in_add.astype(f32)).astype(f32)
    v = (v + f32(0.5)).astype(f32)
    v = np.where(v >= -lim, v, -lim)
    v = np.where(v <= lim, v, lim)
    return np.floor(v).astype(I64)


def gru_gates(int_model: IntModel, gx: np.ndarray, gh: np.ndarray, h: np.ndarray) -> np.ndarray:
    """PyTorch GRU (linear_before_reset) in Q3.12 / Q0.15: r, z, n and the new state."""
    n_h = h.shape[-1]
    sig, tanh = int_model.tables["sigmoid"], int_model.tables["tanh"]
    r = lut(sig, sat(gx[..., :n_h] + gh[..., :n_h], -32768, 32767))
    z = lut(sig, sat(gx[..., n_h : 2 * n_h] + gh[..., n_h : 2 * n_h], -32768, 32767))
    n = lut(tanh, sat(gx[..., 2 * n_h :] + mulq15(r, sat(gh[..., 2 * n_h :], -32768, 32767)), -32768, 32767))
    return sat(n + mulq15(z, h - n), -32767, 32767)


def asl(int_model: IntModel, xq: np.ndarray) -> np.ndarray:
    """int16 window [B, H, F] → int16 ASL output [B, H, F]."""
    d, p = int_model.dims, int_model.proj
    nf = d["NF"]
    spec = sat(fc(int_model.fc["dft"], xq.transpose(0, 2, 1)), -32767, 32767)  # [B, F, 2Nf]
    re, imag = spec[..., :nf], spec[..., nf:]
    mag = isqrt(re * re + imag * imag)
    safe = np.where(mag > 0, mag, 1)
    cos = np.where(mag > 0, sat(div_round(re * 32768, safe), -32767, 32767), 32767)
    sin = np.where(mag > 0, sat(div_round(imag * 32768, safe), -32767, 32767), 0)
    wm, wcs = p["w_mag"].astype(I64), p["w_cs"].astype(I64)
    part_m = rq(wm * mag[..., None], p["mult_mag"], p["shift_mag"])
    part_c = rq(wcs[..., 0] * cos[..., None] + wcs[..., 1] * sin[..., None], p["mult_cs"], p["shift_cs"])
    hidden = sat(part_m + part_c + p["bias"].astype(I64), 0, int_model.limits["proj"])  # [B, F, Nf, P] with ReLU
    logits = sat(fc(int_model.fc["gate"], hidden.reshape(*hidden.shape[:2], -1)), -32768, 32767)
    if int_model.flags["gate"]:
        logits = mulq15(logits, lut(int_model.tables["sigmoid"], logits))
    w = lut(int_model.tables["sigmoid"], logits)
    y = mulq15(spec, np.concatenate([w, w], axis=-1))
    acc = fc(int_model.fc["idft"], y).transpose(0, 2, 1)  # [B, H, F]
    if int_model.flags["skip"]:
        acc = acc + rq_scale(xq, int_model.scales["skip"])
    return sat(acc, -32767, 32767)


def attention(int_model: IntModel, keys: np.ndarray, enc: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Context int16 [B, HE] from Q3.12 keys [B, H, D], int16 encoder outputs and Q0.15 state."""
    q = fc(int_model.fc["query"], h)
    th = lut(int_model.tables["tanh"], sat(keys + q[:, None, :], -32768, 32767))
    score = matmul_exact(th, int_model.v.astype(np.float64)[:, None])[..., 0]  # [B, H]
    diff = score - score.max(axis=1, keepdims=True)
    xs = np.maximum(rq_scale(diff, int_model.scales["softmax"]), -65536)
    e = exp_lut(int_model.tables["exp"], xs)
    total = e.sum(axis=1, keepdims=True)
    inv = ((I64(1) << 51) + total // 2) // total
    alpha = (e * inv + (I64(1) << 35)) >> 36  # Q0.15
    cacc = matmul_exact(alpha[:, None, :], enc)[:, 0, :]
    return sat(rq_scale(cacc, int_model.scales["ctx"]), -32767, 32767)


def run_int8(int_model: IntModel, windows: np.ndarray, chunk: int = 256) -> np.ndarray:
    """Raw windows [N, H, F] → kinematics [N, T, O] float32 (rad), exactly as the C int8 kernel."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        outs = [_run_chunk(int_model, windows[s : s + chunk]) for s in range(0, len(windows), chunk)]
    finally:
        torch.set_num_threads(threads)
    return np.concatenate(outs)


def _run_chunk(int_model: IntModel, windows: np.ndarray) -> np.ndarray:
    d = int_model.dims
    xq = quantize_input(int_model, windows)
    a = asl(int_model, xq) if int_model.flags["asl"] else xq
    e_all = sat(fc(int_model.fc["emb"], a), 0, 32767)
    gx_all = fc(int_model.fc["enc_ih"], e_all)
    res_all = fc(int_model.fc["res"], a)
    batch = len(windows)
    h = np.zeros((batch, d["HE"]), dtype=I64)
    enc = np.empty((batch, d["H"], d["HE"]), dtype=I64)
    for t in range(d["H"]):
        h = gru_gates(int_model, gx_all[:, t], fc(int_model.fc["enc_hh"], h), h)
        enc[:, t] = sat(rq_scale(h, int_model.scales["enc_h"]) + res_all[:, t], 0, 32767)
    hd = lut(int_model.tables["tanh"], sat(fc(int_model.fc["h0"], h), -32768, 32767))
    y = sat(fc(int_model.fc["y0"], a[:, -1, :]), -32767, 32767)
    keys = fc(int_model.fc["key"], enc)
    outs = []
    for _ in range(d["T"]):
        ed = sat(fc(int_model.fc["demb"], y), -32767, 32767)
        c = attention(int_model, keys, enc, hd)
        gx = fc(int_model.fc["dec_ih_e"], ed) + fc(int_model.fc["dec_ih_c"], c)
        hd = gru_gates(int_model, gx, fc(int_model.fc["dec_hh"], hd), hd)
        y = sat(
            fc(int_model.fc["out_h"], hd) + fc(int_model.fc["out_c"], c) + fc(int_model.fc["out_e"], ed), -32767, 32767
        )
        outs.append(y)
    q = np.stack(outs, axis=1).astype(np.float32)
    v = (q * int_model.out_mul.astype(np.float32)).astype(np.float32)
    return (v + int_model.out_add.astype(np.float32)).astype(np.float32)


def window_status(windows: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``flapinv_check_window`` of each window [N, H, F]: 0 ok, 1 a value not finite, 2 a value
    outside [lo[c], hi[c]] of its channel (1 takes precedence)."""
    w = np.asarray(windows, dtype=np.float32)
    flat = w.reshape(len(w), -1, w.shape[-1])
    nonfinite = ~np.isfinite(flat).all(axis=(1, 2))
    with np.errstate(invalid="ignore"):
        outside = ((flat < lo) | (flat > hi)).any(axis=(1, 2))
    return np.where(nonfinite, 1, np.where(outside, 2, 0)).astype(np.int32)


def held_outputs(outputs: np.ndarray, status: np.ndarray) -> np.ndarray:
    """What the C API leaves in ``out`` over a stream of windows: a refused window (status != 0)
    repeats the last accepted output (zeros before the first)."""
    held = np.array(outputs, copy=True)
    last = np.zeros_like(held[0]) if len(held) else None
    for i, s in enumerate(status):
        if s:
            held[i] = last
        else:
            last = held[i]
    return held
