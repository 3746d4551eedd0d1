"""C artifacts: generated ``flapinv_model.h`` and weight arrays next to the portable kernel sources.

Output folder ``c/``:

- ``flapinv.h``, ``flapinv_f32.c``, ``flapinv_ring.c`` (and with int8 ``flapinv_s8.c``, the
  reference kernel, ``flapinv_s8_fast.c``, the DSP-optimized one, and ``flapinv_s8_ops.h``):
  the kernel, copied verbatim from the package's ``c_src/``; int8 weight rows are zero-padded
  to whole 32-bit words (``int8_model.padded_rows``);
- ``flapinv_model.h``: dimensions, flags and per-tensor multipliers as
  macros, ``extern`` declarations of every array, the input/output contract in a comment;
- ``flapinv_weights_f32.c`` (``flapinv_weights_s8.c``): ``const`` arrays (flash on an MCU),
  the first also the calibrated input range ``flapinv_in_lo``/``flapinv_in_hi`` that
  ``flapinv_check_window`` tests every window against (:func:`input_range`).

Text is generated deterministically (fixed order, shortest round-trip float literals).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from flapinv.errors import FlapinvError
from flapinv.export.cost_model import ModelDims
from flapinv.export.deploy_model import DeployedSeq2Seq
from flapinv.export.int8_model import LUT_SHIFT, IntModel, c_unsupported, padded_rows

KERNEL_FILES = ("README.md", "flapinv.h", "flapinv_f32.c", "flapinv_ring.c")
KERNEL_S8 = "flapinv_s8.c"
KERNEL_S8_FAST = ("flapinv_s8_fast.c", "flapinv_s8_ops.h")  # optimized int8 path and shared helpers
CTYPES = {
    np.dtype(np.float32): "float",
    np.dtype(np.int8): "int8_t",
    np.dtype(np.int16): "int16_t",
    np.dtype(np.int32): "int32_t",
}


@dataclass
class CArray:
    """One constant array: C name, element type and flat values."""

    name: str
    values: np.ndarray

    @property
    def ctype(self) -> str:
        return CTYPES[self.values.dtype]


def _fmt(v: Any, ctype: str) -> str:
    if ctype == "float":
        s = repr(float(v))
        if s in ("nan", "inf", "-inf"):
            raise FlapinvError("C export: a weight is not finite; the run's weights are corrupt")
        return s + "f"
    return str(int(v))


def _definition(arr: CArray, per_line: int = 12) -> str:
    vals = [_fmt(v, arr.ctype) for v in arr.values.ravel()]
    lines = [", ".join(vals[i : i + per_line]) for i in range(0, len(vals), per_line)]
    body = ",\n    ".join(lines)
    return f"const {arr.ctype} {arr.name}[{len(vals)}] = {{\n    {body}\n}};\n"


def _declaration(arr: CArray) -> str:
    return f"extern const {arr.ctype} {arr.name}[{arr.values.size}];\n"


def _f32(t: Any) -> np.ndarray:
    return np.ascontiguousarray(t.detach().numpy() if hasattr(t, "detach") else t, dtype=np.float32)


FLT_MAX = float(np.finfo(np.float32).max)


def input_range(forces: np.ndarray | None, n_channels: int, centred: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The calibrated input range per channel: the range of ``forces`` [N, F] (training samples,
    sensor units) widened by its span on each side (by the magnitude, or 1, for a constant
    channel); without ``forces`` every finite float32 (only NaN/Inf are refused). ``centred``:
    for windows less their mean (a ``remove_mean`` front end), whose values lie within ± the
    span, widened the same way."""
    if forces is None or not len(forces):
        return np.full(n_channels, -FLT_MAX, np.float32), np.full(n_channels, FLT_MAX, np.float32)
    lo, hi = np.min(forces, axis=0).astype(np.float64), np.max(forces, axis=0).astype(np.float64)
    span = hi - lo
    margin = np.where(span > 0, span, np.maximum(np.abs(hi), 1.0))
    if centred:
        lo, hi = -span, span
    return (
        np.clip(lo - margin, -FLT_MAX, FLT_MAX).astype(np.float32),
        np.clip(hi + margin, -FLT_MAX, FLT_MAX).astype(np.float32),
    )


def range_arrays(in_range: tuple[np.ndarray, np.ndarray]) -> list[CArray]:
    """The two arrays ``flapinv_check_window`` reads."""
    return [CArray("flapinv_in_lo", _f32(in_range[0])), CArray("flapinv_in_hi", _f32(in_range[1]))]


def f32_arrays(model: DeployedSeq2Seq) -> list[CArray]:
    """The fp32 weights in the layouts ``flapinv_f32.c`` indexes."""
    from flapinv.models.asl import PerBinLinear

    p = "flapinv_f32_"
    fir = model.frontend.fir if model.frontend is not None else np.ones(1, np.float32)
    out = [
        CArray("flapinv_fir", _f32(fir)),
        CArray(p + "in_scale", _f32(model.in_scale)),
        CArray(p + "in_shift", _f32(model.in_shift)),
        CArray(p + "out_scale", _f32(model.out_scale)),
        CArray(p + "out_shift", _f32(model.out_shift)),
    ]
    asl = model.asl
    if asl is not None:
        nf, hid = asl.n_bins, asl.hidden_size
        if isinstance(asl.projection, PerBinLinear):
            w = asl.projection.weight.detach().double().numpy().transpose(0, 2, 1)  # [Nf, hid, n_ff]
            b = asl.projection.bias.detach().double().numpy()
        else:
            w = asl.projection.weight.detach().double().numpy()[None]
            b = asl.projection.bias.detach().double().numpy()[None]
        if asl.config.use_freqs:
            freqs = asl.bin_frequencies.double().numpy()
            b = np.broadcast_to(b, (nf, hid)) + np.broadcast_to(w[..., 3], (nf, hid)) * freqs[:, None]
        out += [
            CArray(p + "dft", _f32(asl.dft_forward.T)),
            CArray(p + "idft", _f32(asl.dft_inverse.T)),
            CArray(p + "proj_w", _f32(w[..., :3])),
            CArray(p + "proj_b", _f32(b)),
            CArray(p + "gate_w", _f32(asl.gate_fc.weight)),
            CArray(p + "gate_b", _f32(asl.gate_fc.bias)),
        ]
    gru, cell, att = model.encoder, model.decoder, model.attention
    for name, lin in (
        ("emb", model.enc_embedding),
        ("res", model.enc_residual),
        ("h0", model.enc_to_dec),
        ("key", att.key_proj),
        ("y0", model.dec_init),
        ("demb", model.dec_embedding),
        ("out", model.dec_output),
    ):
        out += [CArray(f"{p}{name}_w", _f32(lin.weight)), CArray(f"{p}{name}_b", _f32(lin.bias))]
    out += [
        CArray(p + "enc_wih", _f32(gru.weight_ih_l0)),
        CArray(p + "enc_bih", _f32(gru.bias_ih_l0)),
        CArray(p + "enc_whh", _f32(gru.weight_hh_l0)),
        CArray(p + "enc_bhh", _f32(gru.bias_hh_l0)),
        CArray(p + "query_w", _f32(att.query_proj.weight)),
        CArray(p + "att_v", _f32(att.v[0])),
        CArray(p + "dec_wih", _f32(cell.weight_ih)),
        CArray(p + "dec_bih", _f32(cell.bias_ih)),
        CArray(p + "dec_whh", _f32(cell.weight_hh)),
        CArray(p + "dec_bhh", _f32(cell.bias_hh)),
    ]
    return out


def s8_arrays(int_model: IntModel) -> list[CArray]:
    """The integer constants in the layouts ``flapinv_s8.c`` indexes."""
    p = "flapinv_s8_"
    out = [
        CArray(p + "in_mul", int_model.in_mul.astype(np.float32)),
        CArray(p + "in_add", int_model.in_add.astype(np.float32)),
        CArray(p + "out_mul", int_model.out_mul.astype(np.float32)),
        CArray(p + "out_add", int_model.out_add.astype(np.float32)),
    ]
    for name, q in int_model.fc.items():
        out += [
            CArray(f"{p}{name}_w", padded_rows(q.w)),
            CArray(f"{p}{name}_b", q.bias.astype(np.int32)),
            CArray(f"{p}{name}_m", q.mult.astype(np.int32)),
            CArray(f"{p}{name}_s", q.shift.astype(np.int8)),
        ]
    if int_model.flags["asl"]:
        pr = int_model.proj
        nb = int_model.dims["NF"] if int_model.flags["per_bin_weights"] else 1
        nbb = int_model.dims["NF"] if int_model.flags["per_bin_bias"] else 1
        out += [
            CArray(p + "proj_w_mag", pr["w_mag"][:nb].astype(np.int8)),
            CArray(p + "proj_w_cs", pr["w_cs"][:nb].astype(np.int8)),
            CArray(p + "proj_b", pr["bias"][:nbb].astype(np.int32)),
            CArray(p + "proj_m_mag", pr["mult_mag"][:nb].astype(np.int32)),
            CArray(p + "proj_s_mag", pr["shift_mag"][:nb].astype(np.int8)),
            CArray(p + "proj_m_cs", pr["mult_cs"][:nb].astype(np.int32)),
            CArray(p + "proj_s_cs", pr["shift_cs"][:nb].astype(np.int8)),
        ]
    out += [
        CArray(p + "att_v", int_model.v.astype(np.int8)),
        CArray(p + "sigmoid_table", int_model.tables["sigmoid"]),
        CArray(p + "tanh_table", int_model.tables["tanh"]),
        CArray(p + "exp_table", int_model.tables["exp"]),
    ]
    return out


# ModelDims.layer_flags() key → the kernel's FLAPINV_* compile-time flag
C_FLAG_NAMES = {
    "asl": "HAS_ASL",
    "gate": "ASL_GATE",
    "skip": "ASL_SKIP",
    "per_bin_weights": "PROJ_PER_BIN_W",
    "per_bin_bias": "PROJ_PER_BIN_B",
}


def _dims(shape: ModelDims, model: DeployedSeq2Seq) -> dict[str, int]:
    """The ``FLAPINV_*`` dimension macros: the raw window and front end, then the layer sizes."""
    fe = model.frontend
    return {
        "RAW_H": model.feature_win,
        "DECIMATE": fe.factor if fe is not None else 1,
        "TAPS": fe.taps if fe is not None else 1,
        **shape.sizes(),
        "GMAX": shape.GMAX,
        "TMAX": shape.TMAX,
    }


def model_header(model: DeployedSeq2Seq, info: dict[str, Any], arrays: list[CArray], int_model: IntModel | None) -> str:
    """Text of ``flapinv_model.h``."""
    lines = [
        "/* Generated by flapinv-export: model dimensions, constants and weight declarations. */",
        "#ifndef FLAPINV_MODEL_H_",
        "#define FLAPINV_MODEL_H_",
        "",
        "#include <stdint.h>",
        "",
        "/*",
    ]
    lines += [f" * {k}: {v}" for k, v in info.items()]
    lines += [" */", ""]
    shape = ModelDims.from_deployed(model)
    for k, v in _dims(shape, model).items():
        lines.append(f"#define FLAPINV_{k} {v}")
    flags = {C_FLAG_NAMES[k]: v for k, v in shape.layer_flags().items()}
    flags.update(
        REVERSE_INPUT=bool(info.get("reverse_input", True)),
        HAS_INT8=int_model is not None,
        REMOVE_MEAN=model.remove_mean,
    )
    lines += [f"#define FLAPINV_{k} {int(v)}" for k, v in flags.items()]
    if int_model is not None:
        lines.append("")
        for key, tensor in (("X", "x"), ("PROJ", "proj")):
            lines.append(f"#define FLAPINV_QMAX_{key} ({int_model.limits.get(tensor, 32767)})")
        lines.append(f"#define FLAPINV_LUT_SHIFT {LUT_SHIFT}")
        for key, name in (("SKIP", "skip"), ("ENC_H", "enc_h"), ("SOFTMAX", "softmax"), ("CTX", "ctx")):
            s = int_model.scales.get(name)
            lines.append(f"#define FLAPINV_{key}_MULT ((int32_t){s.mult if s else 0})")
            lines.append(f"#define FLAPINV_{key}_SHIFT ({s.shift if s else 1})")
    lines.append("")
    lines += [_declaration(a).rstrip() for a in arrays]
    lines += ["", "#endif /* FLAPINV_MODEL_H_ */", ""]
    return "\n".join(lines)


def weights_source(arrays: list[CArray], what: str) -> str:
    """Text of a ``flapinv_weights_*.c`` file."""
    head = f'/* Generated by flapinv-export: {what} constants. */\n#include "flapinv_model.h"\n\n'
    return head + "\n".join(_definition(a) for a in arrays)


def emit_c(
    out_dir: Path,
    model: DeployedSeq2Seq,
    info: dict[str, Any],
    int_model: IntModel | None,
    in_range: tuple[np.ndarray, np.ndarray] | None = None,
) -> list[Path]:
    """Write the C artifacts into ``out_dir`` (created); returns the written paths. ``in_range``:
    the calibrated input range (:func:`input_range`; default: any finite value)."""
    bad = c_unsupported(model)
    if bad:
        raise FlapinvError(f"C export: {', '.join(bad)} is not supported by the C kernel; retrain without it")
    out_dir.mkdir(parents=True, exist_ok=True)
    f32 = range_arrays(in_range or input_range(None, model.n_features)) + f32_arrays(model)
    s8 = s8_arrays(int_model) if int_model is not None else []
    written = []
    src = resources.files("flapinv.export") / "c_src"
    for name in KERNEL_FILES + ((KERNEL_S8, *KERNEL_S8_FAST) if int_model is not None else ()):
        with resources.as_file(src / name) as path:
            shutil.copyfile(path, out_dir / name)
        written.append(out_dir / name)
    files = {
        "flapinv_model.h": model_header(model, info, f32 + s8, int_model),
        "flapinv_weights_f32.c": weights_source(f32, "fp32 weight"),
    }
    if int_model is not None:
        files["flapinv_weights_s8.c"] = weights_source(s8, "int8 weight, bias, multiplier and table")
    for name, text in files.items():
        (out_dir / name).write_text(text, encoding="utf-8")
        written.append(out_dir / name)
    return written


def array_bytes(arrays: list[CArray]) -> int:
    """Total bytes of constant arrays."""
    return int(sum(a.values.nbytes for a in arrays))
