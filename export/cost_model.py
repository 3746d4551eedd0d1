"""Analytic cost of the int8 C kernels: MACs, constant bytes, static RAM, predicted instructions.

Everything here follows from the model's dimensions (:class:`ModelDims`, from a config, a
deployed model, an ``IntModel`` or an export's ``flapinv_model.h``), so a configuration can be
costed before it is trained:

- MACs by layer, as :func:`flapinv.export.budget.macs` counts them (the DFT as matrix products;
  the ASL projection as 3 products per element, |X|, cos and sin: the int8 kernels fold a
  frequency feature into the bias). ``total_ref`` is what the reference C does (attention keys
  projected again in every decoder step), ``total_fast`` the fast path (keys once per window).
  The decimating front end adds ``frontend_macs`` (output rows × taps × channels when a raw
  window is filtered in batch; 0 without decimation), listed separately.
- Constant bytes of the int8 path (equal to ``IntModel.byte_counts()``) and the static RAM of
  the kernels' buffers (``flapinv_s8.c`` / ``flapinv_s8_fast.c``, what ``arm-none-eabi-size``
  reports for their ``.bss``).
- Instructions of one control tick (window copy + int8 inference) on the emulated Cortex-M4F
  and M7, reference and fast kernel: a linear model over counted work items (padded MAC words
  and rows of the FC layers, GRU units, attention and ASL elements, input samples), with the
  coefficients in :data:`COEFFICIENTS` fitted once against QEMU's exact counts
  (:func:`fit`; ``python -m flapinv.export.cost_model fit``).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flapinv.errors import FlapinvError

if TYPE_CHECKING:
    from flapinv.export.int8_model import IntModel

PATHS = ("ref", "fast")
TARGETS = ("cortex-m4", "cortex-m7")
LUT_BYTES = 2 * 2049 * 2 + 257 * 4  # sigmoid and tanh (int16, 2049 entries), exp (int32, 257)


def row_bytes(n_in: int) -> int:
    """Bytes of one int8 weight row as emitted (zero-padded to a 32-bit word)."""
    return (n_in + 3) & ~3


HEADER_KEYS = (
    "H",
    "F",
    "T",
    "E",
    "HE",
    "D",
    "DE",
    "O",
    "NF",
    "P",
    "HAS_ASL",
    "ASL_GATE",
    "ASL_SKIP",
    "PROJ_PER_BIN_W",
    "PROJ_PER_BIN_B",
)


@dataclass(frozen=True)
class ModelDims:
    """What the kernels' cost depends on. ``H`` is the window the model sees (after decimation)."""

    H: int
    F: int
    T: int
    E: int
    HE: int
    D: int
    DE: int
    O: int = 3  # noqa: E741 -- the kernel's FLAPINV_O (outputs), like every field here
    NF: int = 0
    P: int = 0
    asl: bool = False
    gate: bool = True
    skip: bool = True
    per_bin_w: bool = False
    per_bin_b: bool = False
    frontend_macs: int = 0

    @property
    def GMAX(self) -> int:
        return max(self.HE, self.D)

    @property
    def TMAX(self) -> int:
        return max(self.H, 2 * self.NF, self.E, self.HE, self.D, self.DE, self.O)

    def sizes(self) -> dict[str, int]:
        """The layer sizes by their kernel names (``H``, ``F``, … ``NF``, ``P``)."""
        return {k: getattr(self, k) for k in ("H", "F", "T", "E", "HE", "D", "DE", "O", "NF", "P")}

    def layer_flags(self) -> dict[str, bool]:
        """Which optional ASL parts the kernel runs: ``asl``, ``gate``, ``skip``, per-bin weights/bias."""
        return {
            "asl": self.asl,
            "gate": self.gate,
            "skip": self.skip,
            "per_bin_weights": self.per_bin_w,
            "per_bin_bias": self.per_bin_b,
        }

    @classmethod
    def from_deployed(cls, model: Any, frontend_macs: int | None = None) -> ModelDims:
        """Dimensions of a :class:`~flapinv.export.deploy_model.DeployedSeq2Seq`.

        ``frontend_macs`` defaults to the batch FIR of a decimating front end if the model has one."""
        c = model.config
        h = int(getattr(model, "model_win", model.feature_win))
        asl = model.asl
        fe = getattr(model, "frontend", None)
        if frontend_macs is None:
            frontend_macs = fir_macs(h, int(fe.taps), model.n_features) if fe is not None else 0
        return cls(
            H=h,
            F=model.n_features,
            T=model.target_win,
            E=c.enc_embedding_size,
            HE=c.enc_hidden_size,
            D=c.dec_hidden_size,
            DE=c.dec_embedding_size,
            O=c.dec_output_size,
            NF=asl.n_bins if asl is not None else 0,
            P=asl.hidden_size if asl is not None else 0,
            asl=asl is not None,
            gate=bool(asl is not None and asl.config.gate),
            skip=bool(asl is not None and asl.config.skip),
            per_bin_w=bool(asl is not None and asl.config.per_freq_layer),
            per_bin_b=bool(asl is not None and (asl.config.per_freq_layer or asl.config.use_freqs)),
            frontend_macs=int(frontend_macs),
        )

    @classmethod
    def from_int_model(cls, int_model: IntModel, frontend_macs: int = 0) -> ModelDims:
        f = int_model.flags
        return cls(
            **int_model.dims,
            asl=bool(f["asl"]),
            gate=bool(f["gate"]),
            skip=bool(f["skip"]),
            per_bin_w=bool(f["per_bin_weights"]),
            per_bin_b=bool(f["per_bin_bias"]),
            frontend_macs=frontend_macs,
        )

    @classmethod
    def from_header(cls, path: Path) -> ModelDims:
        """Dimensions from an export's ``c/flapinv_model.h`` (``#define FLAPINV_*``); a header that is
        not UTF-8 or lacks a dimension is a one-line error."""
        from flapinv import schema

        fix = "re-export the run with flapinv-export"
        text = schema.read_text(path, "model header", fix)
        v = {m.group(1): int(m.group(2)) for m in re.finditer(r"^#define FLAPINV_(\w+) \(?(-?\d+)\)?\s*$", text, re.M)}
        missing = [k for k in HEADER_KEYS if k not in v]
        if missing:
            raise FlapinvError(f"{path}: model header defines no FLAPINV_{missing[0]}; {fix}")
        h, f = v["H"], v["F"]
        fe = fir_macs(h, v.get("TAPS", 1), f) if v.get("DECIMATE", 1) > 1 else 0
        return cls(
            H=h,
            F=f,
            T=v["T"],
            E=v["E"],
            HE=v["HE"],
            D=v["D"],
            DE=v["DE"],
            O=v["O"],
            NF=v["NF"],
            P=v["P"],
            asl=bool(v["HAS_ASL"]),
            gate=bool(v["ASL_GATE"]),
            skip=bool(v["ASL_SKIP"]),
            per_bin_w=bool(v["PROJ_PER_BIN_W"]),
            per_bin_b=bool(v["PROJ_PER_BIN_B"]),
            frontend_macs=fe,
        )

    @classmethod
    def from_config(cls, cfg: Any, n_features: int, fs: float, frontend_macs: int | None = None) -> ModelDims:
        """Dimensions of a training config (``TrainConfig`` or its dict) for a dataset of
        ``n_features`` channels at ``fs`` Hz, without training: the model is built untrained
        and its deployment form read (Seq2Seq only)."""
        from flapinv.data.normalize import Normalizer
        from flapinv.export.deploy_model import deploy
        from flapinv.models.registry import build_model

        raw = cfg if isinstance(cfg, dict) else asdict(cfg)
        model = build_model(
            raw.get("model_name", "seq2seq"),
            raw.get("model_args", {}),
            n_features,
            int(raw["feature_win"]),
            int(raw.get("target_win", 1)),
            float(fs),
        ).eval()
        ident = [np.zeros((2, n_features)), np.ones((2, n_features))]
        feats = Normalizer("zscore").fit(ident)
        targets = Normalizer("zscore").fit([np.zeros((2, 3)), np.ones((2, 3))])
        return cls.from_deployed(deploy(model, feats, targets), frontend_macs)


def fir_macs(model_win: int, taps: int, channels: int) -> int:
    """MACs of a decimating FIR that filters a raw window in batch: one output row per model row."""
    return int(model_win) * int(taps) * int(channels)


@dataclass(frozen=True)
class FcLayer:
    """One fully connected layer of the int8 kernels: ``calls`` per inference in each path."""

    name: str
    n_in: int
    n_out: int
    calls_ref: int
    calls_fast: int


def fc_layers(d: ModelDims) -> list[FcLayer]:
    """The FC layers with their call counts (see ``flapinv_s8.c`` / ``flapinv_s8_fast.c``)."""
    h, t = d.H, d.T
    keys_fast = h
    out = []
    if d.asl:
        out += [
            FcLayer("dft", h, 2 * d.NF, d.F, d.F),
            FcLayer("gate", d.NF * d.P, d.NF, d.F, d.F),
            FcLayer("idft", 2 * d.NF, h, d.F, d.F),
        ]
    out += [
        FcLayer("emb", d.F, d.E, h, h),
        FcLayer("enc_ih", d.E, 3 * d.HE, h, h),
        FcLayer("enc_hh", d.HE, 3 * d.HE, h, h),
        FcLayer("res", d.F, d.HE, h, h),
        FcLayer("h0", d.HE, d.D, 1, 1),
        FcLayer("y0", d.F, d.O, 1, 1),
        FcLayer("key", d.HE, d.D, t * h, keys_fast),
        FcLayer("query", d.D, d.D, t, t),
        FcLayer("demb", d.O, d.DE, t, t),
        FcLayer("dec_ih_e", d.DE, 3 * d.D, t, t),
        FcLayer("dec_ih_c", d.HE, 3 * d.D, t, t),
        FcLayer("dec_hh", d.D, 3 * d.D, t, t),
        FcLayer("out_h", d.D, d.O, t, t),
        FcLayer("out_c", d.HE, d.O, t, t),
        FcLayer("out_e", d.DE, d.O, t, t),
    ]
    return out


def macs(d: ModelDims) -> dict[str, Any]:
    """MACs per inference by layer; ``total_ref`` / ``total_fast`` per int8 kernel (with the front end)."""
    layers = {fc.name: fc.n_in * fc.n_out * fc.calls_fast for fc in fc_layers(d)}
    if d.asl:
        layers["asl_projection"] = d.F * d.NF * 3 * d.P
    layers["attention_scores"] = d.T * d.H * d.D
    layers["attention_context"] = d.T * d.H * d.HE
    total_fast = sum(layers.values())
    total_ref = total_fast + (d.T - 1) * d.H * d.HE * d.D
    out: dict[str, Any] = {
        "layers": layers,
        "frontend_fir": d.frontend_macs,
        "model": total_fast,
        "total_fast": total_fast + d.frontend_macs,
        "total_ref": total_ref + d.frontend_macs,
    }
    return out


def const_bytes(d: ModelDims) -> dict[str, int]:
    """Constant bytes of the int8 path by kind, as ``IntModel.byte_counts()``."""
    fcs = fc_layers(d)
    w8 = sum(fc.n_out * row_bytes(fc.n_in) for fc in fcs) + d.D
    bias = sum(4 * fc.n_out for fc in fcs)
    rq = sum(5 * fc.n_out for fc in fcs)
    if d.asl:
        nb = d.NF if d.per_bin_w else 1
        nbb = d.NF if d.per_bin_b else 1
        w8 += 3 * nb * d.P
        bias += 4 * nbb * d.P
        rq += 10 * nb * d.P
    boundary = 4 * (2 * d.F + 2 * d.O)
    return {
        "int8_weights": w8,
        "int32_biases": bias,
        "requant_mult_shift": rq,
        "lookup_tables": LUT_BYTES,
        "float_boundary": boundary,
        "total": w8 + bias + rq + LUT_BYTES + boundary,
    }


def ram_bytes(d: ModelDims) -> dict[str, int]:
    """Static RAM of the int8 kernels' buffers (sum of their arrays), per path."""
    h, f, he, dd, nf, p = d.H, d.F, d.HE, d.D, d.NF, d.P
    ref = (
        2 * h * f
        + 2 * h * he
        + 2 * he
        + 2 * dd
        + 2 * d.E
        + 2 * 12 * d.GMAX
        + 4 * d.TMAX
        + 4 * dd
        + 4 * dd
        + 4 * h
        + 4 * he
        + 2 * he
        + 2 * d.O
        + 2 * d.DE
    )
    xs_n = max(f, d.E, he, dd, d.DE, d.O, max(h, nf * p, 2 * nf) if d.asl else 1)
    fast = (
        2 * h * f
        + 2 * h * he
        + 2 * he
        + 2 * dd
        + 2 * d.E
        + 2 * 12 * d.GMAX
        + 4 * d.TMAX
        + 4 * he
        + 4 * dd
        + 4 * h
        + 2 * he
        + 2 * d.O
        + 4 * d.O
        + 2 * d.DE
        + 2 * row_bytes(xs_n)
        + (4 * h * dd if d.T > 1 else 4 * dd)
    )
    if d.asl:
        ref += 2 * h * f + 2 * h + 8 * nf + 2 * nf * p
        fast += 2 * h * f + 16 * nf + 2 * nf * p
    return {"ref": ref, "fast": fast}


# --- instruction model -------------------------------------------------------------------------


def features(d: ModelDims, path: str) -> dict[str, float]:
    """Counted work items of one control tick for ``path`` (the regressors of the instruction model).

    FC layers: ``fc_calls``; the reference's ``fc_rows`` and ``fc_macs`` (its loops run over
    the real inputs); the fast path's 3-row passes (``fc_passes``, ``fc_pass_words``: passes ×
    32-bit words of a padded row) and the 1-2 leftover rows of a layer (``fc_rest_rows``,
    ``fc_rest_words``). Elementwise work: GRU units (encoder steps and decoder steps), encoder
    embedding outputs, attention scores (tanh + product) and context products, per-(step, key)
    overheads, ASL projection elements (shared or per-bin weights), bins, samples, and the input
    samples (window copy and quantization).
    """
    if path not in PATHS:
        raise ValueError(f"path {path!r}: one of {PATHS}")
    x: dict[str, float] = {k: 0.0 for k in FEATURES[path]}
    for fc in fc_layers(d):
        calls = fc.calls_ref if path == "ref" else fc.calls_fast
        x["fc_calls"] += calls
        if path == "ref":
            x["fc_rows"] += calls * fc.n_out
            x["fc_macs"] += calls * fc.n_out * fc.n_in
        else:
            words = row_bytes(fc.n_in) // 4
            x["fc_passes"] += calls * (fc.n_out // 3)
            x["fc_pass_words"] += calls * (fc.n_out // 3) * words
            x["fc_rest_rows"] += calls * (fc.n_out % 3)
            x["fc_rest_words"] += calls * (fc.n_out % 3) * words
    x["enc_units"] = d.H * d.HE
    x["enc_emb"] = d.H * d.E
    x["dec_units"] = d.T * d.D
    x["att_scores"] = d.T * d.H * d.D
    x["att_context"] = d.T * d.H * d.HE
    x["att_keys"] = d.T * d.H
    if d.asl:
        x["asl_proj_shared" if not (d.per_bin_w or d.per_bin_b) else "asl_proj_per_bin"] = d.F * d.NF * d.P
        x["asl_bins"] = d.F * d.NF
        x["asl_samples"] = d.F * d.H
    x["inputs"] = d.H * d.F
    x["fixed"] = 1.0
    return x


_ELEMENTWISE = (
    "enc_units",
    "enc_emb",
    "dec_units",
    "att_scores",
    "att_context",
    "att_keys",
    "asl_proj_shared",
    "asl_proj_per_bin",
    "asl_bins",
    "asl_samples",
    "inputs",
    "fixed",
)
FEATURES = {
    "ref": ("fc_calls", "fc_rows", "fc_macs") + _ELEMENTWISE,
    "fast": ("fc_calls", "fc_passes", "fc_pass_words", "fc_rest_rows", "fc_rest_words") + _ELEMENTWISE,
}

# Instructions per work item, per (path, target). Obtained once with
# `python -m flapinv.export.cost_model fit --work DIR` (fit(): non-negative least squares on the
# relative error) from QEMU -icount counts (1 window each) of the 40 untrained models of
# fit_configs() built as firmware with arm-none-eabi-gcc 12.2 -O2 (Debian 12), kernels of this
# commit; the fit's worst relative error is FIT_ERROR. Untrained weights cost what trained ones
# do: the integer work does not depend on their values. Refit after changing the kernels.
COEFFICIENTS: dict[tuple[str, str], dict[str, float]] = {
    ("ref", "cortex-m4"): {
        "fc_calls": 6.182,
        "fc_rows": 0,
        "fc_macs": 5.036,
        "enc_units": 406.5,
        "enc_emb": 42.17,
        "dec_units": 557,
        "att_scores": 68.35,
        "att_context": 0.3342,
        "att_keys": 332.9,
        "asl_proj_shared": 83.74,
        "asl_proj_per_bin": 84.12,
        "asl_bins": 485.4,
        "asl_samples": 48.42,
        "inputs": 70.86,
        "fixed": 0,
    },
    ("fast", "cortex-m4"): {
        "fc_calls": 72.67,
        "fc_passes": 42.45,
        "fc_pass_words": 16.99,
        "fc_rest_rows": 0,
        "fc_rest_words": 12.05,
        "enc_units": 91.94,
        "enc_emb": 2.997,
        "dec_units": 57.12,
        "att_scores": 22.52,
        "att_context": 7.408,
        "att_keys": 21.83,
        "asl_proj_shared": 33.39,
        "asl_proj_per_bin": 51.48,
        "asl_bins": 83.98,
        "asl_samples": 17.08,
        "inputs": 47.18,
        "fixed": 3296,
    },
    ("ref", "cortex-m7"): {
        "fc_calls": 25.46,
        "fc_rows": 0,
        "fc_macs": 5.059,
        "enc_units": 384,
        "enc_emb": 36,
        "dec_units": 487.9,
        "att_scores": 65.16,
        "att_context": 0,
        "att_keys": 335.7,
        "asl_proj_shared": 80.56,
        "asl_proj_per_bin": 82.39,
        "asl_bins": 439.6,
        "asl_samples": 35.7,
        "inputs": 46.97,
        "fixed": 0,
    },
    ("fast", "cortex-m7"): {
        "fc_calls": 77.62,
        "fc_passes": 30.73,
        "fc_pass_words": 17.15,
        "fc_rest_rows": 0,
        "fc_rest_words": 11.26,
        "enc_units": 116.9,
        "enc_emb": 10.85,
        "dec_units": 135.1,
        "att_scores": 25.26,
        "att_context": 6.349,
        "att_keys": 3.669,
        "asl_proj_shared": 33.65,
        "asl_proj_per_bin": 52.73,
        "asl_bins": 63.26,
        "asl_samples": 32.06,
        "inputs": 43.02,
        "fixed": 3107,
    },
}
FIT_ERROR: dict[tuple[str, str], float] = {
    ("ref", "cortex-m4"): 0.0144,
    ("fast", "cortex-m4"): 0.0181,
    ("ref", "cortex-m7"): 0.0145,
    ("fast", "cortex-m7"): 0.021,
}
# Instructions per front-end FIR MAC: not fitted (the streaming front end is timed apart from the
# inference by the firmware); a float multiply-add with two loads, about 4 instructions.
FRONTEND_INSN_PER_MAC = 4.0


def predict_instructions(d: ModelDims, path: str, target: str, include_frontend: bool = False) -> int:
    """Predicted instructions of one control tick (window copy + int8 inference) on ``target``."""
    coef = COEFFICIENTS.get((path, target))
    if coef is None:
        raise ValueError(f"no cost-model coefficients for the {path} kernel on {target}")
    x = features(d, path)
    insn = sum(coef.get(k, 0.0) * v for k, v in x.items())
    if include_frontend:
        insn += FRONTEND_INSN_PER_MAC * d.frontend_macs
    return int(round(insn))


def estimate(d: ModelDims, budgets: dict[str, Any] | None = None) -> dict[str, Any]:
    """Everything about ``d``: MACs, bytes, RAM and per target and kernel the predicted instructions,
    instructions per MAC and ms (instructions × CPI at the clock of ``firmware_sim/budgets.toml``)."""
    if budgets is None:
        from flapinv.firmware_sim.build import load_budgets

        budgets = load_budgets()
    m = macs(d)
    out: dict[str, Any] = {
        "dims": asdict(d),
        "macs": m,
        "const_bytes": const_bytes(d),
        "ram_bytes": ram_bytes(d),
        "targets": {},
    }
    for target in TARGETS:
        b = budgets["targets"][target]
        for path in PATHS:
            if (path, target) not in COEFFICIENTS:
                continue
            insn = predict_instructions(d, path, target)
            out["targets"].setdefault(target, {})[path] = {
                "instructions": insn,
                "instructions_per_mac": insn / max(m[f"total_{path}"] - d.frontend_macs, 1),
                "ms": 1e3 * insn * b["cpi"] / b["clock_hz"],
            }
    return out


# --- measuring and fitting ---------------------------------------------------------------------


def build_untrained_export(
    out_dir: Path,
    model_args: dict[str, Any],
    feature_win: int,
    n_features: int = 4,
    target_win: int = 1,
    fs: float = 1000.0,
    seed: int = 0,
    n_windows: int = 8,
) -> tuple[Any, Any, np.ndarray]:
    """An untrained Seq2Seq exported to ``out_dir/c`` (int8 and fp32 C), for instruction counts.

    The integer work of the kernels does not depend on the weights' values, so an untrained
    model costs what the trained one will. Returns (deployed model, IntModel, windows [N, H, F]).
    """
    import torch

    from flapinv.data.normalize import Normalizer
    from flapinv.export import c_emitter
    from flapinv.export.deploy_model import capture_taps, deploy
    from flapinv.export.int8_model import build_int_model
    from flapinv.models.registry import build_model

    rng = np.random.default_rng(seed)
    fnorm = Normalizer("zscore").fit([rng.normal(3.0, 2.0, (200, n_features))])
    tnorm = Normalizer("zscore").fit([rng.normal(0.1, 0.5, (200, 3))])
    torch.manual_seed(seed)
    model = build_model("seq2seq", model_args, n_features, feature_win, target_win, fs).eval()
    deployed = deploy(model, fnorm, tnorm)
    t = np.arange(feature_win)[None, :, None] / fs
    n = max(n_windows, 16)
    phase = rng.uniform(0, 2 * np.pi, (n, 1, n_features))
    windows = (
        3.0 + 2.0 * np.sin(2 * np.pi * 0.1 * fs * t + phase) + 0.5 * rng.normal(size=(n, feature_win, n_features))
    ).astype(np.float32)
    int_model = build_int_model(deployed, capture_taps(deployed, windows[:16]), "minmax")
    c_emitter.emit_c(Path(out_dir) / "c", deployed, {"reverse_input": True}, int_model)
    return deployed, int_model, windows[:n_windows]


def measure(export_dir: Path, windows: np.ndarray, target: str, path: str, work: Path) -> np.ndarray:
    """Exact instructions per control tick of the int8 firmware (QEMU -icount) for each window."""
    from flapinv.firmware_sim.build import build_firmware
    from flapinv.firmware_sim.run import run_firmware

    img = build_firmware(Path(export_dir), target, Path(work) / f"{target}-{path}", "int8", s8_kernel=path)
    run = run_firmware(img, windows, timeout_s=300)
    return run.instructions


def fit_configs(n: int = 40, seed: int = 1) -> list[tuple[dict[str, Any], int, float, int, int]]:
    """The fitting set: ``n`` (model_args, feature_win, fs, target_win, n_features) drawn from a
    fixed seed: window 12-100, widths 4-64, 2-6 channels at 500-5000 Hz, with and without the ASL
    (some with per-bin weights, gate or skip off), 1-3 decoder steps."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        he, d = (int(v) for v in rng.choice([4, 6, 8, 12, 16, 20, 24, 32, 40, 48, 64], 2))
        args: dict[str, Any] = {
            "enc_embedding_size": int(rng.integers(3, 17)),
            "enc_hidden_size": he,
            "dec_embedding_size": int(rng.integers(3, 17)),
            "dec_hidden_size": d,
        }
        win = int(rng.integers(12, 101))
        fs = float(rng.choice([500.0, 1000.0, 5000.0]))
        if i % 4 == 3:
            args["use_asl"] = False
        else:
            asl = {
                "freq_threshold": float(rng.uniform(0.03, 0.5)) * fs,
                "gate": bool(rng.random() > 0.2),
                "skip": bool(rng.random() > 0.2),
            }
            if i % 8 == 2:
                asl["per_freq_layer"] = True
            args["asl"] = asl
        out.append((args, win, fs, int(rng.choice([1, 1, 1, 2, 3])), int(rng.choice([2, 3, 4, 4, 6]))))
    return out


def fit(samples: list[tuple[ModelDims, float]], path: str) -> tuple[dict[str, float], float]:
    """Non-negative least-squares coefficients (on relative error) for ``path`` from (dims,
    instructions) samples; returns (coefficients, worst relative error over the samples).

    Some work items are tied to others by the kernel's structure (an encoder step has 7·HE + E FC
    rows per HE GRU units), so single coefficients are not unique; non-negativity keeps them
    physical and the predictions hold wherever the structure does."""
    from scipy.optimize import nnls

    names = FEATURES[path]
    x = np.array([[features(d, path)[k] for k in names] for d, _ in samples], dtype=np.float64)
    y = np.array([v for _, v in samples], dtype=np.float64)
    coef, _ = nnls(x / y[:, None], np.ones(len(y)))
    coef = np.array([float(f"{c:.4g}") for c in coef])
    pred = x @ coef
    return dict(zip(names, (float(c) for c in coef))), float(np.max(np.abs(pred / y - 1)))


def _fit_main(work: Path) -> dict[str, Any]:
    samples: dict[tuple[str, str], list[tuple[ModelDims, float]]] = {}
    for i, (args, win, fs, t_out, n_features) in enumerate(fit_configs()):
        root = work / f"fit{i}"
        deployed, int_model, windows = build_untrained_export(root, args, win, n_features, t_out, fs, n_windows=1)
        dims = ModelDims.from_int_model(int_model)
        for target in TARGETS:
            for path in PATHS:
                insn = float(measure(root, windows, target, path, root / "fw").max())
                samples.setdefault((path, target), []).append((dims, insn))
                print(f"fit config {i} {target} {path}: {insn:,.0f} instructions", file=sys.stderr, flush=True)
    out: dict[str, Any] = {}
    for key, rows in samples.items():
        coef, err = fit(rows, key[0])
        out[f"{key[0]}/{key[1]}"] = {
            "coefficients": coef,
            "max_rel_error": err,
            "samples": [dict(asdict(d), instructions=v) for d, v in rows],
        }
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m flapinv.export.cost_model estimate|measure CONFIG.toml --fs HZ`` or ``fit --work DIR``."""
    p = argparse.ArgumentParser(prog="python -m flapinv.export.cost_model", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("estimate", help="MACs, bytes, RAM and predicted instructions of a config")
    e.add_argument("config", type=Path)
    e.add_argument("--preset", default=None)
    e.add_argument("--features", type=int, default=4, help="force channels of the dataset (default 4)")
    e.add_argument("--fs", type=float, required=True, help="sampling rate of the dataset [Hz]")
    ms = sub.add_parser(
        "measure",
        help="export an untrained model of a config and count its instructions on "
        "QEMU, both int8 kernels, against the prediction",
    )
    ms.add_argument("config", type=Path)
    ms.add_argument("--preset", default=None)
    ms.add_argument("--features", type=int, default=4, help="force channels of the dataset (default 4)")
    ms.add_argument("--fs", type=float, required=True, help="sampling rate of the dataset [Hz]")
    ms.add_argument("--target", action="append", choices=TARGETS, help="default: both")
    ms.add_argument("--work", type=Path, required=True, help="folder for the export and the images")
    f = sub.add_parser("fit", help="refit COEFFICIENTS on QEMU (needs arm-none-eabi-gcc, qemu-system-arm)")
    f.add_argument("--work", type=Path, required=True, help="scratch folder for the exports and images")
    args = p.parse_args(argv)
    if args.cmd in ("estimate", "measure"):
        from flapinv.train.config import load_config

        cfg = load_config(args.config, preset=args.preset)
        dims = ModelDims.from_config(cfg, args.features, args.fs)
        if args.cmd == "estimate":
            print(json.dumps(estimate(dims), indent=1))
            return 0
        _, int_model, windows = build_untrained_export(
            args.work, cfg.model_args, cfg.feature_win, args.features, cfg.target_win, args.fs, n_windows=1
        )
        total = macs(dims)
        for target in args.target or TARGETS:
            for path in PATHS:
                insn = int(measure(args.work, windows, target, path, args.work / "fw").max())
                per_mac = insn / (total[f"total_{path}"] - dims.frontend_macs)
                print(
                    f"{target} {path}: {insn:,} instructions ({per_mac:.2f} per MAC), "
                    f"cost model {predict_instructions(dims, path, target):,}"
                )
    else:
        print(json.dumps(_fit_main(args.work), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
