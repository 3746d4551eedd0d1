"""Cost of one inference: multiply-accumulates per stage and the C kernels' static RAM.

MACs count the products of the deployment form (the DFT as matrix products, O(H·Nf));
the C kernels compute the attention keys inside each decoder step, so for
``target_win`` > 1 they do ``target_win`` times the key projection (``c_macs``).
RAM mirrors the static buffers of ``c_src/flapinv_f32.c`` / ``flapinv_s8.c`` / ``flapinv_ring.c``.
With a decimating front end the model runs on ``model_win`` rows; ``decimation_fir`` counts
the FIR products of a whole raw window (the batch front end); the streaming ring computes
the same outputs one per ``factor`` raw samples, so per inference it pays only for the rows
that arrived since the last one.
"""

from __future__ import annotations

from typing import Any

from flapinv.export.deploy_model import DeployedSeq2Seq


def macs(model: DeployedSeq2Seq) -> dict[str, Any]:
    """MACs per stage for one window (batch 1)."""
    c = model.config
    h, f, t_out = model.model_win, model.n_features, model.target_win
    dirs = 2 if c.enc_bidirectional else 1
    f_in = 2 * f if c.concat_asl else f
    he, d, heads = c.enc_hidden_size, c.dec_hidden_size, c.attention_heads
    hout = he * dirs
    stages: dict[str, int] = {}
    if model.frontend is not None:
        stages["decimation_fir"] = h * model.frontend.taps * f
    if model.asl is not None:
        nf, p = model.asl.n_bins, model.asl.hidden_size
        n_ff = 4 if model.asl.config.use_freqs else 3
        stages["asl_dft"] = f * h * 2 * nf
        stages["asl_projection"] = f * nf * n_ff * p
        stages["asl_gate"] = f * nf * nf * p
        stages["asl_inverse_dft"] = f * 2 * nf * h
    stages["encoder_embedding"] = h * f_in * c.enc_embedding_size
    gru = 0
    for layer in range(c.enc_num_layers):
        i = c.enc_embedding_size if layer == 0 else hout
        gru += dirs * h * 3 * he * (i + he)
    stages["encoder_gru"] = gru
    stages["encoder_residual"] = h * f_in * hout
    stages["decoder_init"] = c.enc_num_layers * dirs * he * d + f_in * c.dec_output_size
    stages["attention_keys"] = h * hout * heads * d
    per_step = (
        c.dec_output_size * c.dec_embedding_size
        + d * heads * d
        + h * heads * d
        + h * heads * hout
        + (heads * hout * hout if heads > 1 else 0)
        + 3 * d * (c.dec_embedding_size + hout + d)
        + (d + hout + c.dec_embedding_size) * c.dec_output_size
    )
    stages["decoder_steps"] = t_out * per_step
    total = sum(stages.values())
    return {"stages": stages, "total": total, "c_total": total + (t_out - 1) * stages["attention_keys"]}


def ram_bytes(model: DeployedSeq2Seq) -> dict[str, int]:
    """Static RAM of the C kernels' buffers (activations and states), per path."""
    c = model.config
    h, f = model.model_win, model.n_features
    he, d, e, de, o = (
        c.enc_hidden_size,
        c.dec_hidden_size,
        c.enc_embedding_size,
        c.dec_embedding_size,
        c.dec_output_size,
    )
    g = max(he, d)
    nf = model.asl.n_bins if model.asl is not None else 0
    p = model.asl.hidden_size if model.asl is not None else 0
    tmax = max(h, 2 * nf, e, he, d, de, o)
    ring = 4 * h * f + (4 * model.frontend.taps * f if model.frontend is not None else 0)
    f32 = 4 * (h * f + h * he + he + d + e + 6 * g + he + d + h + he + o + de + (de + he + d))
    s8 = h * f + h * he + 2 * he + 2 * d + e + 4 * 6 * g + 4 * tmax + 4 * 2 * d + 4 * h + 4 * he + he + 2 * o + de
    if nf:
        f32 += 4 * (h * f + 2 * nf + nf * p + nf)
        s8 += h * f + h + 2 * 2 * nf * 2 + nf * p
    return {"f32": f32, "s8": s8, "ring_buffer": ring}
