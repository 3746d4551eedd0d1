"""Deployment form of Seq2Seq(+ASL): the trained model re-expressed with plain operations.

Why: ``torch.fft`` and complex tensors do not export reliably (and nothing on a
microcontroller consumes an ONNX DFT), so the Adaptive Spectrum Layer becomes matrix
products with constant cos/sin bases (orthonormal rfft/irfft of the retained bins),
|X| = sqrt(re² + im²) and cos/sin of the phase = re/|X|, im/|X| with the same zero guard
as the training layer. The encoder stays ``nn.GRU`` (exported as an ONNX GRU node that
onnxruntime runs), the decoder is unrolled for the fixed ``target_win``.

Input/output contract of :class:`DeployedSeq2Seq` (also the ONNX and C contract):

- input ``forces`` [B, H, F] float32: raw forces in the dataset's sensor units, one
  window in the order the model sees it. With ``reverse_input`` (the default) row 0 is
  the *newest* sample F(t+H−1) and row H−1 the oldest F(t); otherwise row i is F(t+i).
  With a decimating front end (``model_args.decimation``) H is still the raw window
  (``feature_win``); the model proper runs on ``model_win`` decimated rows, and the C
  kernel's inference functions take that decimated window (see ``docs/decimation.md``).
  A front end with ``remove_mean`` also subtracts each channel's window mean, and the C
  inference functions take that centred window (the folded feature shift is then zero).
- output ``kinematics`` [B, target_win, 3] float32 in radians (stroke φ, elevation θ,
  pitch ψ), step j being K(t + intersect − 1 + j).

The feature normalizer and the inverse target normalizer are folded in as constants.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from flapinv.data.normalize import Normalizer
from flapinv.errors import FlapinvError
from flapinv.models.asl import AdaptiveSpectrumLayer, PerBinLinear, safe_polar
from flapinv.models.decimation import DecimatingFrontEnd, unwrap
from flapinv.models.seq2seq import AdditiveAttention, Seq2Seq

Taps = dict[str, Tensor]


def dft_bases(history_size: int, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal real DFT bases of the first ``n_bins`` bins (float64).

    ``forward`` [H, 2·Nf] = [cos | −sin]/√H maps a length-H signal to (re, im) of
    ``torch.fft.rfft(norm='ortho')``; ``inverse`` [2·Nf, H] maps (re, im) of those bins (the
    rest zero) back like ``torch.fft.irfft(n=H, norm='ortho')``: weight 1 for DC and the
    Nyquist bin, 2 for the others; the imaginary parts of DC/Nyquist are ignored as irfft does.
    """
    t = np.arange(history_size, dtype=np.float64)[:, None]
    k = np.arange(n_bins, dtype=np.float64)[None, :]
    angle = 2.0 * math.pi * t * k / history_size
    root = math.sqrt(history_size)
    forward = np.concatenate([np.cos(angle), -np.sin(angle)], axis=1) / root
    weight = np.full(n_bins, 2.0)
    weight[0] = 1.0
    if history_size % 2 == 0 and n_bins == history_size // 2 + 1:
        weight[-1] = 1.0
    inv_re = (weight[None, :] * np.cos(angle)).T / root
    inv_im = -(weight[None, :] * np.sin(angle)).T / root
    inv_im[0, :] = 0.0
    if history_size % 2 == 0 and n_bins == history_size // 2 + 1:
        inv_im[-1, :] = 0.0
    return forward, np.concatenate([inv_re, inv_im], axis=0)


def check_deployable(model: nn.Module) -> Seq2Seq:
    """The Seq2Seq behind any front end of ``model``; a one-line error for model options the
    plain-op form does not implement."""
    model = unwrap(model)[1]
    if not isinstance(model, Seq2Seq):
        raise FlapinvError(f"export: unknown architecture {type(model).__name__}; supported: Seq2Seq")
    if model.asl is not None:
        c = model.asl.config
        if c.complexify:
            raise FlapinvError("model_args.asl.complexify = true has no export path; retrain with complexify = false")
        if c.phase_encoding != "sincos":
            raise FlapinvError(
                f"model_args.asl.phase_encoding = {c.phase_encoding!r} needs atan2, which ONNX "
                'lacks; retrain with phase_encoding = "sincos"'
            )
    return model


class PlainASL(nn.Module):
    """The ASL with DFT matmuls; works in [B, F, bins] layout internally, [B, H, F] at the edges."""

    dft_forward: Tensor  # buffers: the orthonormal DFT bases and the kept bins' frequencies
    dft_inverse: Tensor
    bin_frequencies: Tensor
    projection: nn.Module
    gate_fc: nn.Linear

    def __init__(self, asl: AdaptiveSpectrumLayer) -> None:
        super().__init__()
        self.config = asl.config
        self.n_bins = asl.n_bins
        self.hidden_size = asl.hidden_size
        self.n_features = asl.n_features
        fwd, inv = dft_bases(asl.history_size, asl.n_bins)
        if asl.centred_input:
            fwd[:, 0] = 0.0  # the DC bin of a centred window is exactly 0 (as the training layer)
        self.register_buffer("dft_forward", torch.tensor(fwd, dtype=torch.float32))
        self.register_buffer("dft_inverse", torch.tensor(inv, dtype=torch.float32))
        self.register_buffer("bin_frequencies", asl.bin_frequencies.clone())
        self.projection = copy.deepcopy(asl.projection)
        self.gate_fc = copy.deepcopy(asl.gate_fc)

    def _project(self, feats: Tensor) -> Tensor:
        """feats [B, F, Nf, n_ff] → [B, F, Nf, hid] (shared Linear or per-bin weights)."""
        if isinstance(self.projection, PerBinLinear):
            w, b = self.projection.weight, self.projection.bias  # [Nf, n_ff, hid], [Nf, hid]
            return torch.matmul(feats.unsqueeze(-2), w).squeeze(-2) + b
        return self.projection(feats)

    def forward(self, x: Tensor, taps: Taps | None = None) -> Tensor:
        """x [B, H, F] (normalized) → [B, H, F]."""
        batch = x.shape[0]
        nf = self.n_bins
        spec = torch.matmul(x.transpose(1, 2), self.dft_forward)  # [B, F, 2Nf]
        re, im = spec[..., :nf], spec[..., nf:]
        if self.config.cross_spectral_density:
            re = re + (re.mean(dim=1, keepdim=True) ** 2 + im.mean(dim=1, keepdim=True) ** 2)
        mag, cos, sin, _ = safe_polar(re, im)
        feats = [mag, cos, sin]
        if self.config.use_freqs:
            feats.append(self.bin_frequencies[None, None, :].expand_as(mag))
        hidden = F.relu(self._project(torch.stack(feats, dim=-1)))  # [B, F, Nf, hid]
        logits = self.gate_fc(hidden.reshape(batch, self.n_features, nf * self.hidden_size))
        if self.config.gate:
            logits = logits * torch.sigmoid(logits)
        weights = torch.sigmoid(logits)  # [B, F, Nf]
        y = torch.cat([weights * re, weights * im], dim=-1)
        out = torch.matmul(y, self.dft_inverse).transpose(1, 2)  # [B, H, F]
        if self.config.skip:
            out = out + x
        if taps is not None:
            taps.update(
                asl_spectrum=torch.cat([re, im], dim=-1),
                asl_mag=mag,
                asl_hidden=hidden,
                asl_logits=logits,
                asl_weights=weights,
                asl_y=y,
                asl_out=out,
            )
        return out


class DeployedSeq2Seq(nn.Module):
    """Raw force window → radians with plain ops; see the module docstring for the contract."""

    in_scale: Tensor  # buffers: the folded feature and target normalizers
    in_shift: Tensor
    out_scale: Tensor
    out_shift: Tensor
    pos_encoding: Tensor | None
    frontend: DecimatingFrontEnd | None
    asl: PlainASL | None
    enc_embedding: nn.Linear
    encoder: nn.GRU
    enc_residual: nn.Linear
    enc_to_dec: nn.Linear
    attention: AdditiveAttention
    dec_init: nn.Linear
    dec_embedding: nn.Linear
    decoder: nn.GRUCell
    dec_output: nn.Linear

    def __init__(self, model: nn.Module, features: Normalizer, targets: Normalizer) -> None:
        super().__init__()
        seq2seq = check_deployable(model)
        frontend = unwrap(model)[0]
        # the training front end is already plain ops (a constant depthwise strided Conv)
        self.frontend = copy.deepcopy(frontend) if frontend is not None else None
        for role, norm in (("features", features), ("targets", targets)):
            if norm.per_event or norm.shift is None or norm.scale is None:
                raise FlapinvError(
                    f"normalizers.json {role}: per-event normalization cannot be folded into "
                    "a deployed model; retrain with a global normalizer"
                )
        model = copy.deepcopy(seq2seq).eval()
        c = model.config
        self.config = c
        self.model_win = model.feature_win
        self.feature_win = frontend.feature_win if frontend is not None else model.feature_win
        self.target_win = model.target_win
        self.n_features = model.n_features
        self.remove_mean = frontend is not None and frontend.config.remove_mean
        inv = 1.0 / np.asarray(features.scale, dtype=np.float64)
        self.register_buffer("in_scale", torch.tensor(inv, dtype=torch.float32))
        shift = -np.asarray(features.shift) * inv
        if self.remove_mean:
            shift = np.zeros_like(shift)  # a constant per channel leaves with the window mean
        self.register_buffer("in_shift", torch.tensor(shift, dtype=torch.float32))
        self.register_buffer("out_scale", torch.tensor(np.asarray(targets.scale), dtype=torch.float32))
        self.register_buffer("out_shift", torch.tensor(np.asarray(targets.shift), dtype=torch.float32))
        self.asl = PlainASL(model.asl) if model.asl is not None else None
        self.concat_asl = c.concat_asl
        if model.pos_encoding is not None:
            self.register_buffer("pos_encoding", model.pos_encoding.clone())
        else:
            self.pos_encoding = None
        self.enc_embedding = model.enc_embedding
        self.encoder = model.encoder
        self.enc_residual = model.enc_residual
        self.enc_to_dec = model.enc_to_dec
        self.attention = model.attention
        self.dec_init = model.dec_init
        self.dec_embedding = model.dec_embedding
        self.decoder = model.decoder
        self.dec_output = model.dec_output

    def normalize(self, forces: Tensor) -> Tensor:
        """Raw forces → the normalized model input (folded feature normalizer)."""
        return forces * self.in_scale + self.in_shift

    def _attend(self, keys: Tensor, enc_out: Tensor, h: Tensor) -> Tensor:
        """Additive attention as MatMul/Tanh/Softmax (no Einsum, so every product quantizes)."""
        att = self.attention
        batch = h.shape[0]
        q = att.query_proj(h).view(batch, 1, att.heads, att.attention_size)
        t = torch.tanh(keys + q).transpose(1, 2)  # [B, heads, T, A]
        scores = torch.matmul(t, att.v.unsqueeze(-1)).squeeze(-1)  # [B, heads, T]
        context = torch.matmul(torch.softmax(scores, dim=-1), enc_out)  # [B, heads, key]
        if att.out_proj is None:
            return context[:, 0, :]
        return att.out_proj(context.reshape(batch, -1))

    def forward(self, forces: Tensor, taps: Taps | None = None) -> Tensor:
        """forces [B, H, F] raw → kinematics [B, target_win, 3] rad; ``taps`` collects intermediates."""
        xn = self.normalize(forces)
        if self.frontend is not None:
            xn = self.frontend(xn)
        x = xn
        if self.asl is not None:
            a = self.asl(xn, taps)
            x = torch.cat([xn, a], dim=-1) if self.concat_asl else a
        if self.pos_encoding is not None:
            x = x + self.pos_encoding
        emb = F.relu(self.enc_embedding(x))
        gru_out, h_n = self.encoder(emb)
        enc_out = F.relu(gru_out + self.enc_residual(x))
        h = torch.tanh(self.enc_to_dec(h_n.transpose(0, 1).reshape(x.shape[0], -1)))
        keys = self.attention.project_keys(enc_out)
        h_dec0 = h
        y = y0 = self.dec_init(x[:, -1, :])
        outputs, contexts, embeds = [], [], []
        for _ in range(self.target_win):
            e = self.dec_embedding(y)
            context = self._attend(keys, enc_out, h)
            h = self.decoder(torch.cat([e, context], dim=-1), h)
            y = self.dec_output(torch.cat([h, context, e], dim=-1))
            outputs.append(y)
            contexts.append(context)
            embeds.append(e)
        out = torch.stack(outputs, dim=1)
        if taps is not None:
            taps.update(
                input_norm=xn,
                model_input=x,
                enc_embedding=emb,
                gru_out=gru_out,
                enc_out=enc_out,
                dec_h0=h_dec0,
                y0=y0,
                dec_y=out,
                dec_context=torch.stack(contexts, dim=1),
                dec_embed=torch.stack(embeds, dim=1),
            )
        return out * self.out_scale + self.out_shift


def deploy(model: torch.nn.Module, features: Normalizer, targets: Normalizer) -> DeployedSeq2Seq:
    """The deployment form of a trained model (raises a one-line error if it has none)."""
    check_deployable(model)
    return DeployedSeq2Seq(model, features, targets).eval()


def reference_predict(
    model: torch.nn.Module, features: Normalizer, targets: Normalizer, windows: np.ndarray, batch_size: int = 256
) -> np.ndarray:
    """The *training* model on raw windows [N, H, F] → radians [N, T, 3] (the parity reference).

    Normalizes in float64 exactly as training/evaluation does.
    """
    outs = []
    with torch.inference_mode():
        for s in range(0, len(windows), batch_size):
            xn = features.transform(windows[s : s + batch_size]).astype(np.float32)
            out = model(torch.from_numpy(xn)).numpy()
            outs.append(targets.inverse_transform(out.reshape(-1, out.shape[-1])).reshape(out.shape))
    return np.concatenate(outs).astype(np.float32)


def run_deployed(model: DeployedSeq2Seq, windows: np.ndarray, batch_size: int = 256) -> np.ndarray:
    """The deployment form on raw windows [N, H, F] → radians [N, T, 3]."""
    outs = []
    with torch.inference_mode():
        for s in range(0, len(windows), batch_size):
            outs.append(model(torch.from_numpy(np.ascontiguousarray(windows[s : s + batch_size]))).numpy())
    return np.concatenate(outs)


def capture_taps(model: DeployedSeq2Seq, windows: np.ndarray, batch_size: int = 128) -> dict[str, np.ndarray]:
    """Intermediate tensors of the deployment form for calibration, concatenated over windows."""
    parts: dict[str, list[np.ndarray]] = {}
    with torch.inference_mode():
        for s in range(0, len(windows), batch_size):
            taps: Taps = {}
            model(torch.from_numpy(np.ascontiguousarray(windows[s : s + batch_size])), taps)
            for k, v in taps.items():
                parts.setdefault(k, []).append(v.numpy())
    return {k: np.concatenate(v) for k, v in parts.items()}


def describe(model: DeployedSeq2Seq) -> dict[str, Any]:
    """Shapes of the deployment form for reports and metadata."""
    c = model.config
    fe = model.frontend
    return {
        "feature_win": model.feature_win,
        "target_win": model.target_win,
        "n_features": model.n_features,
        "model_win": model.model_win,
        "decimate": fe.factor if fe is not None else 1,
        "decimate_taps": fe.taps if fe is not None else 1,
        "asl_bins": model.asl.n_bins if model.asl is not None else 0,
        "enc_hidden_size": c.enc_hidden_size,
        "enc_embedding_size": c.enc_embedding_size,
        "dec_hidden_size": c.dec_hidden_size,
        "dec_embedding_size": c.dec_embedding_size,
        "enc_num_layers": c.enc_num_layers,
        "enc_bidirectional": c.enc_bidirectional,
        "attention_heads": c.attention_heads,
    }
