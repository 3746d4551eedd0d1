"""Integer-only parameters of the C int8 kernel: int8 weights, int32 biases, fixed-point multipliers.

Scheme (Jacob et al. 2018 / TFLite and its 16x8 mode, see docs/quantization.md §2–§4, §6):

- weights int8 symmetric per output row (zero point 0, [−127, 127]); every activation int16
  symmetric per tensor (zero point 0), so every FC is a 16x8 layer (int16 activations × int8
  weights → int32), ``acc = bias + Σ w·x`` over raw integers, bias int32 in the accumulator scale;
- requantization ``rq(acc) = (acc·m + 2^(s−1)) >> s`` (exact product, floor shift, result
  saturated to [−2^28, 2^28 − 1], the range of one Arm SSAT #29) with m ∈ [2^30, 2^31) and
  s ∈ [1, 62], one (m, s) per row. For s ≥ 33 (every row but degenerate ones) it equals the
  32-bit form ((⌊acc·m / 2^32⌋ >> (s − 33)) + 1) >> 1 the fast C kernel uses;
- gate pre-activations are int16 Q3.12, gate outputs and hidden states Q0.15, from 2049-entry
  sigmoid/tanh tables with linear interpolation; softmax uses an exp table in Q0.20 and a
  Q0.20 reciprocal, the attention weights enter the context sum in Q0.15.

Why int16 activations: at int8 the input step was coarser than the force differences between
neighbouring steady templates, and each further int8 tensor added its own steps to the decoded
stroke amplitude; the controller's int8 model did not fly (docs/learned-policy.md §7).

Every accumulator is proven not to overflow int32 here (worst case Σ|w|·max|x| + |bias|);
a model that cannot be proven safe is rejected with a one-line error.
:mod:`flapinv.export.golden` runs this arithmetic in numpy; the C kernel must match it bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flapinv.errors import FlapinvError
from flapinv.export import calibrate as cal
from flapinv.export.cost_model import ModelDims
from flapinv.export.deploy_model import DeployedSeq2Seq, dft_bases

Q12 = 2.0**-12
Q15 = 2.0**-15
Q20 = 2.0**-20
RQ_LIMIT = 1 << 28
ACC_LIMIT = (1 << 31) - 1
LUT_SHIFT = 5
LUT_SIZE = (1 << (16 - LUT_SHIFT)) + 1  # 2049 points, step 1/128 over the Q3.12 range [−8, 8]
EXP_SIZE = 257
MAX_ABS = {"s16": 32767, "mag": 46341}


def quantize_multiplier(real: float) -> tuple[int, int]:
    """``real`` ≈ m·2^−s with m ∈ [2^30, 2^31), s ∈ [1, 62]; tiny multipliers become (0, 1)."""
    if not math.isfinite(real) or real < 0:
        raise FlapinvError(f"int8 export: requantization multiplier {real!r} is not a finite positive number")
    if real < 2.0**-32:
        return 0, 1
    frac, exp = math.frexp(real)
    m = int(round(frac * (1 << 31)))
    s = 31 - exp
    if m == 1 << 31:
        m //= 2
        s -= 1
    if s < 1:
        raise FlapinvError(
            f"int8 export: requantization multiplier {real:.3g} ≥ 2^30; the calibrated ranges "
            "are degenerate (calibrate on more windows)"
        )
    return m, min(s, 62)


@dataclass
class QFC:
    """Integer fully connected layer part: ``out[o] = rq(bias[o] + Σ_i w[o, i]·x[i], mult[o], shift[o])``."""

    name: str
    w: np.ndarray
    bias: np.ndarray
    mult: np.ndarray
    shift: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        rows, cols = self.w.shape
        return rows, cols

    @property
    def w_t64(self) -> np.ndarray:
        """Wᵀ as float64 (exact for int8), cached for the golden model's matrix products."""
        cached = self.__dict__.get("_w_t64")
        if cached is None:
            cached = self.__dict__["_w_t64"] = np.ascontiguousarray(self.w.astype(np.float64).T)
        return cached


def padded_rows(w: np.ndarray) -> np.ndarray:
    """int8 weights [out, in] as the C kernels store them: each row zero-padded to a multiple of 4
    bytes (one 32-bit word), so the fast path reads whole words and needs no tail loop."""
    out, n_in = w.shape
    pad = np.zeros((out, -n_in % 4), dtype=np.int8)
    return np.ascontiguousarray(np.concatenate([w.astype(np.int8), pad], axis=1))


def _row_scales(w: np.ndarray) -> np.ndarray:
    amax = np.abs(w).max(axis=-1)
    return np.where(amax > 0, amax / 127.0, 1.0)


def _check_bound(name: str, w8: np.ndarray, bias: np.ndarray, in_max: int) -> None:
    bound = np.abs(w8.astype(np.int64)).sum(axis=-1) * in_max + np.abs(bias.astype(np.int64))
    if bound.max() > ACC_LIMIT:
        raise FlapinvError(
            f"int8 export: the int32 accumulator of {name} could overflow (bound "
            f"{int(bound.max())}); this layer is too wide for the int8 kernel"
        )


def headroom(r: float, layers: list[tuple[np.ndarray, np.ndarray | None]]) -> int:
    """The largest integer magnitude (≤ 32767) of an int16 activation of range ±``r`` whose consumer
    FC layers (float weights [out, in], biases) keep their int32 accumulators provably in range:
    full 16 bits for all but very wide layers (the ASL gate over all bins, the DFT of a long window)."""
    q = MAX_ABS["s16"]
    for w, b in layers:
        w = np.asarray(w, dtype=np.float64)
        ws = _row_scales(w)
        per_step = np.abs(np.clip(np.round(w / ws[:, None]), -127, 127)).sum(axis=1)
        if b is not None and r > 0:
            per_step = per_step + np.abs(np.asarray(b, dtype=np.float64)) / (r * ws)
        q = min(q, int((ACC_LIMIT - 1) // (float(per_step.max()) + 1.0)))
    return q


def quant_fc(
    name: str, w: np.ndarray, b: np.ndarray | None, in_scale: float, out_scale: float, in_max: int = MAX_ABS["s16"]
) -> QFC:
    """Quantize float ``w`` [out, in] (+ ``b``) for int16 inputs of ``in_scale`` (symmetric, |x| ≤
    ``in_max``) to ``out_scale``."""
    w = np.asarray(w, dtype=np.float64)
    ws = _row_scales(w)
    w8 = np.clip(np.round(w / ws[:, None]), -127, 127).astype(np.int8)
    acc_scale = in_scale * ws
    bias = np.zeros(w.shape[0]) if b is None else np.round(np.asarray(b, dtype=np.float64) / acc_scale)
    bias = bias.astype(np.int64)
    _check_bound(name, w8, bias, in_max)
    ms = [quantize_multiplier(float(a / out_scale)) for a in acc_scale]
    return QFC(
        name,
        w8,
        bias.astype(np.int32),
        np.array([m for m, _ in ms], dtype=np.int32),
        np.array([s for _, s in ms], dtype=np.int32),
    )


@dataclass
class QScale:
    """Per-tensor elementwise requantization (one multiplier for a whole tensor)."""

    mult: int
    shift: int

    @classmethod
    def of(cls, real: float) -> QScale:
        return cls(*quantize_multiplier(real))


def sigmoid_table() -> np.ndarray:
    """σ on the Q3.12 grid [−8, 8] (LUT_SIZE points) in Q0.15."""
    x = (np.arange(LUT_SIZE) * (1 << LUT_SHIFT) - 32768) / 4096.0
    return np.clip(np.round(32768.0 / (1.0 + np.exp(-x))), 0, 32767).astype(np.int16)


def tanh_table() -> np.ndarray:
    """tanh on the Q3.12 grid [−8, 8] (LUT_SIZE points) in Q0.15."""
    x = (np.arange(LUT_SIZE) * (1 << LUT_SHIFT) - 32768) / 4096.0
    return np.clip(np.round(np.tanh(x) * 32768.0), -32767, 32767).astype(np.int16)


def exp_table() -> np.ndarray:
    """exp(−j/16), j = 0…256 (argument 0 … −16) in Q0.20."""
    return np.round(np.exp(-np.arange(EXP_SIZE) / 16.0) * (1 << 20)).astype(np.int32)


@dataclass
class IntModel:
    """Everything the integer kernel needs; dims, activation quantization and layers. ``act``: the
    scale of each int16 activation; ``limits``: the saturation bound of the input window ("x") and
    of the ASL projection ("proj"), below 32767 where a consumer layer is too wide (:func:`headroom`)."""

    dims: dict[str, int]
    flags: dict[str, bool]
    act: dict[str, float]
    limits: dict[str, int]
    in_mul: np.ndarray
    in_add: np.ndarray
    out_mul: np.ndarray
    out_add: np.ndarray
    fc: dict[str, QFC]
    scales: dict[str, QScale]
    proj: dict[str, np.ndarray] = field(default_factory=dict)
    v: np.ndarray | None = None
    tables: dict[str, np.ndarray] = field(default_factory=dict)
    calibration_method: str = "minmax"

    def byte_counts(self) -> dict[str, int]:
        """Constant bytes of the int8 path by kind (what the C arrays hold)."""
        pr = self.proj
        w8 = sum(padded_rows(q.w).nbytes for q in self.fc.values()) + self.v.nbytes  # type: ignore[union-attr]
        bias = sum(q.bias.nbytes for q in self.fc.values())
        rq = sum(q.mult.nbytes + q.shift.size for q in self.fc.values())
        if pr:
            nb = self.dims["NF"] if self.flags["per_bin_weights"] else 1
            nbb = self.dims["NF"] if self.flags["per_bin_bias"] else 1
            w8 += pr["w_mag"][:nb].nbytes + pr["w_cs"][:nb].nbytes
            bias += pr["bias"][:nbb].nbytes
            rq += pr["mult_mag"][:nb].nbytes + pr["mult_cs"][:nb].nbytes + 2 * pr["shift_mag"][:nb].size
        tables = sum(t.nbytes for t in self.tables.values())
        boundary = 4 * (self.in_mul.size + self.in_add.size + self.out_mul.size + self.out_add.size)
        return {
            "int8_weights": int(w8),
            "int32_biases": int(bias),
            "requant_mult_shift": int(rq),
            "lookup_tables": int(tables),
            "float_boundary": int(boundary),
            "total": int(w8 + bias + rq + tables + boundary),
        }


def c_unsupported(model: DeployedSeq2Seq) -> list[str]:
    """Model options the C kernels do not implement (empty when the model is supported)."""
    c = model.config
    out = []
    if c.concat_asl:
        out.append("model_args.concat_asl = true")
    if model.pos_encoding is not None:
        out.append("model_args.positional_encoding = true")
    if c.enc_num_layers != 1:
        out.append(f"model_args.enc_num_layers = {c.enc_num_layers}")
    if c.enc_bidirectional:
        out.append("model_args.enc_bidirectional = true")
    if c.attention_heads != 1:
        out.append(f"model_args.attention_heads = {c.attention_heads}")
    if model.asl is not None and model.asl.config.cross_spectral_density:
        out.append("model_args.asl.cross_spectral_density = true")
    return out


def _np(t: Any) -> np.ndarray:
    return t.detach().double().numpy()


def _range(taps: dict[str, np.ndarray], name: str, method: str) -> float:
    """The calibrated range (``method``) of an activation as one symmetric bound r (|x| ≤ r)."""
    return float(np.abs(cal.tensor_range(taps[name], method)).max())


def _act(taps: dict[str, np.ndarray], name: str, method: str) -> float:
    """Symmetric int16 scale of an activation from its calibrated range (``method``)."""
    return cal.int16_scale(np.asarray([_range(taps, name, method)]))


def build_int_model(model: DeployedSeq2Seq, taps: dict[str, np.ndarray], method: str) -> IntModel:
    """Quantize ``model`` with activation ranges from calibration ``taps`` (see :func:`capture_taps`)."""
    bad = c_unsupported(model)
    if bad:
        raise FlapinvError(f"C export: {', '.join(bad)} is not supported by the C kernel; retrain without it")
    if model.model_win >= 2048:
        raise FlapinvError(
            f"C export: a model window of {model.model_win} steps (feature_win after decimation) ≥ 2048 "
            "overflows the int8 softmax sum; "
            "use a shorter window"
        )
    c = model.config
    hid_e, hid_d = c.enc_hidden_size, c.dec_hidden_size
    shape = ModelDims.from_deployed(model)
    dims, flags = shape.sizes(), shape.layer_flags()
    first: list[tuple[np.ndarray, np.ndarray | None]] = (  # the layers that read the input window
        [(dft_bases(model.model_win, model.asl.n_bins)[0].T, None)]
        if model.asl is not None
        else [(_np(lin.weight), _np(lin.bias)) for lin in (model.enc_embedding, model.enc_residual, model.dec_init)]
    )
    r_x = _range(taps, "input_norm", method)
    limits = {"x": headroom(r_x, first)}
    act: dict[str, float] = {"x": r_x / limits["x"] if r_x > 0 else 1.0}
    fc: dict[str, QFC] = {}
    scales: dict[str, QScale] = {}
    proj: dict[str, np.ndarray] = {}
    sx = act["x"]
    in_mul = (model.in_scale.double().numpy() / sx).astype(np.float32)
    in_add = (model.in_shift.double().numpy() / sx).astype(np.float32)
    a_name = "x"
    if model.asl is not None:
        asl = model.asl
        nf, hid_p = asl.n_bins, asl.hidden_size
        act["spec"] = cal.int16_scale(taps["asl_spectrum"])
        fwd, inv_basis = dft_bases(model.model_win, nf)
        fc["dft"] = quant_fc("ASL DFT", fwd.T, None, sx, act["spec"], limits["x"])
        gw, gb = _np(asl.gate_fc.weight), _np(asl.gate_fc.bias)
        r_p = _range(taps, "asl_hidden", method)
        limits["proj"] = headroom(r_p, [(gw, gb)])
        act["proj"] = r_p / limits["proj"] if r_p > 0 else 1.0
        proj.update(_quant_projection(asl, act["spec"], act["proj"], nf, hid_p))
        fc["gate"] = quant_fc("ASL gate", gw, gb, act["proj"], Q12, limits["proj"])
        act["asl"] = _act(taps, "asl_out", method)
        fc["idft"] = quant_fc("ASL inverse DFT", inv_basis.T, None, act["spec"], act["asl"])
        scales["skip"] = QScale.of(sx / act["asl"])
        a_name = "asl"
    sa = act[a_name]
    act["emb"] = se = _act(taps, "enc_embedding", method)
    la = limits.get(a_name, MAX_ABS["s16"])
    fc["emb"] = quant_fc(
        "encoder embedding", _np(model.enc_embedding.weight), _np(model.enc_embedding.bias), sa, se, la
    )
    gru = model.encoder
    fc["enc_ih"] = quant_fc("encoder GRU input", _np(gru.weight_ih_l0), _np(gru.bias_ih_l0), se, Q12)
    fc["enc_hh"] = quant_fc("encoder GRU recurrent", _np(gru.weight_hh_l0), _np(gru.bias_hh_l0), Q15, Q12)
    act["enc"] = so = _act(taps, "enc_out", method)
    fc["res"] = quant_fc("encoder residual", _np(model.enc_residual.weight), _np(model.enc_residual.bias), sa, so, la)
    scales["enc_h"] = QScale.of(Q15 / so)
    fc["h0"] = quant_fc("decoder init state", _np(model.enc_to_dec.weight), _np(model.enc_to_dec.bias), Q15, Q12)
    att = model.attention
    fc["key"] = quant_fc("attention keys", _np(att.key_proj.weight), _np(att.key_proj.bias), so, Q12)
    fc["query"] = quant_fc("attention query", _np(att.query_proj.weight), None, Q15, Q12)
    v = _np(att.v)[0]
    sv = float(np.abs(v).max()) / 127.0 or 1.0
    v8 = np.clip(np.round(v / sv), -127, 127).astype(np.int8)
    if 2 * int(np.abs(v8.astype(np.int64)).sum()) * MAX_ABS["s16"] > ACC_LIMIT:
        raise FlapinvError(
            "int8 export: attention score differences could overflow int32; dec_hidden_size "
            "is too large for the int8 kernel"
        )
    scales["softmax"] = QScale.of(sv * Q15 / Q12)
    act["ctx"] = sc = _act(taps, "dec_context", method)
    scales["ctx"] = QScale.of(so * Q15 / sc)
    act["y"] = sy = cal.int16_scale(np.concatenate([taps["y0"].ravel(), taps["dec_y"].ravel()]))
    fc["y0"] = quant_fc("decoder init output", _np(model.dec_init.weight), _np(model.dec_init.bias), sa, sy, la)
    act["demb"] = sde = _act(taps, "dec_embed", method)
    fc["demb"] = quant_fc("decoder embedding", _np(model.dec_embedding.weight), _np(model.dec_embedding.bias), sy, sde)
    cell = model.decoder
    wih, de = _np(cell.weight_ih), dims["DE"]
    fc["dec_ih_e"] = quant_fc("decoder GRU input (embedding)", wih[:, :de], _np(cell.bias_ih), sde, Q12)
    fc["dec_ih_c"] = quant_fc("decoder GRU input (context)", wih[:, de:], None, sc, Q12)
    fc["dec_hh"] = quant_fc("decoder GRU recurrent", _np(cell.weight_hh), _np(cell.bias_hh), Q15, Q12)
    wo = _np(model.dec_output.weight)
    fc["out_h"] = quant_fc("decoder output (state)", wo[:, :hid_d], _np(model.dec_output.bias), Q15, sy)
    fc["out_c"] = quant_fc("decoder output (context)", wo[:, hid_d : hid_d + hid_e], None, sc, sy)
    fc["out_e"] = quant_fc("decoder output (embedding)", wo[:, hid_d + hid_e :], None, sde, sy)
    out_mul = (model.out_scale.double().numpy() * sy).astype(np.float32)
    out_add = model.out_shift.double().numpy().astype(np.float32)
    tables = {"sigmoid": sigmoid_table(), "tanh": tanh_table(), "exp": exp_table()}
    return IntModel(dims, flags, act, limits, in_mul, in_add, out_mul, out_add, fc, scales, proj, v8, tables, method)


def _quant_projection(asl: Any, s_spec: float, sp: float, nf: int, hid: int) -> dict[str, np.ndarray]:
    """Per-bin projection [mag, cos, sin] → hid: two partial products with their own row scales.

    ``mag`` (integer |X| in spectrum units) and cos/sin (Q0.15) have different scales, so
    the |X| column and the (cos, sin) columns are separate partials, each with per-(bin,
    row) scales; the bias (plus the constant frequency feature, which can be large) is
    rounded once into output units and added after requantization.
    """
    from flapinv.models.asl import PerBinLinear

    if isinstance(asl.projection, PerBinLinear):
        w = _np(asl.projection.weight).transpose(0, 2, 1)  # [Nf, hid, n_ff]
        b = _np(asl.projection.bias)
    else:
        w = np.broadcast_to(_np(asl.projection.weight), (nf, hid, asl.projection.in_features)).copy()
        b = np.broadcast_to(_np(asl.projection.bias), (nf, hid)).copy()
    if asl.config.use_freqs:
        b = b + w[..., 3] * _np(asl.bin_frequencies)[:, None]
    wm = w[..., 0]
    sm = np.where(np.abs(wm) > 0, np.abs(wm) / 127.0, 1.0)
    wm8 = np.clip(np.round(wm / sm), -127, 127).astype(np.int8)
    wcs = w[..., 1:3]
    scs = np.where(np.abs(wcs).max(-1) > 0, np.abs(wcs).max(-1) / 127.0, 1.0)
    wcs8 = np.clip(np.round(wcs / scs[..., None]), -127, 127).astype(np.int8)
    bias = np.round(b / sp).astype(np.int64)
    if np.abs(bias).max() >= RQ_LIMIT:
        raise FlapinvError(
            "int8 export: the ASL projection bias is out of range for its calibrated scale; calibrate on more windows"
        )
    zero = np.zeros(bias.shape, np.int64)
    _check_bound("ASL projection |X|", wm8[..., None], zero, MAX_ABS["mag"])
    _check_bound("ASL projection cos/sin", wcs8, zero, MAX_ABS["s16"])
    mm = [quantize_multiplier(float(x)) for x in (sm * s_spec / sp).ravel()]
    mc = [quantize_multiplier(float(x)) for x in (scs * Q15 / sp).ravel()]
    shape = (nf, hid)
    return {
        "w_mag": wm8,
        "w_cs": wcs8,
        "bias": bias.astype(np.int32),
        "mult_mag": np.array([m for m, _ in mm], np.int32).reshape(shape),
        "shift_mag": np.array([s for _, s in mm], np.int32).reshape(shape),
        "mult_cs": np.array([m for m, _ in mc], np.int32).reshape(shape),
        "shift_cs": np.array([s for _, s in mc], np.int32).reshape(shape),
    }
