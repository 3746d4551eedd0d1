/*
 * Integer-only int8 path of the flapinv kernel: the portable reference. Each step mirrors
 * export/golden.py (same names); the golden model is the specification and the tests check
 * bit equality. The optimized kernels for cores with the Arm DSP extension are in
 * flapinv_s8_fast.c (FLAPINV_S8_FAST, see flapinv_s8_ops.h); flapinv_infer_s8 runs one of
 * the two, chosen at compile time, and both give the same bits.
 *
 * Formats: activations int16, symmetric per tensor (the 16x8 scheme: int16 activations times
 * int8 weights into int32); gate pre-activations Q3.12, gate outputs and states Q0.15; attention
 * weights Q0.20 (Q0.15 in the context sum). rq() is the fixed-point requantization (acc * m + 2^(s-1)) >> s, saturated
 * to [-2^28, 2^28 - 1]. Weight rows are stored padded to FLAPINV_ROW(n_in) bytes.
 * Float is used only to quantize the input window and to dequantize the output.
 */
#include <stdint.h>

#include "flapinv_s8_ops.h"

#if FLAPINV_HAS_INT8

#if !FLAPINV_S8_FAST

#define H FLAPINV_H
#define F FLAPINV_F
#define HE FLAPINV_HE
#define D FLAPINV_D

static int16_t xq[H * F];
static int16_t enc[H * HE];
static int16_t h_enc[HE];
static int16_t h_dec[D];
static int16_t e_buf[FLAPINV_E];
static int32_t gx[3 * FLAPINV_GMAX];
static int32_t gh[3 * FLAPINV_GMAX];
static int32_t tmp[FLAPINV_TMAX];
static int32_t q_buf[D];
static int32_t kq[D];
static int32_t score[H];
static int32_t ctx_acc[HE];
static int16_t ctx[HE];
static int16_t y_buf[FLAPINV_O];
static int16_t ed[FLAPINV_DE];
#if FLAPINV_HAS_ASL
static int16_t a_buf[H * F];
static int16_t col[H];
static int16_t spec[2 * FLAPINV_NF];
static int16_t y_spec[2 * FLAPINV_NF];
static int16_t hidden[FLAPINV_NF * FLAPINV_P];
#define A_IN a_buf
#else
#define A_IN xq
#endif

/* Q0.15 product with rounding. */
static int32_t mulq15(int32_t a, int32_t b)
{
    return (int32_t)floor_shift((int64_t)a * b + (1 << 14), 15);
}

/* out[o] (+)= rq(bias[o] + sum_i w[o][i] * x[i]) for int16 inputs x. */
FLAPINV_NOINLINE static void fc_s16(const int16_t *x, int n_in, const int8_t *w, const int32_t *bias,
                                    const int32_t *mult, const int8_t *shift, int n_out, int32_t *out, int add)
{
    int o, i;
    for (o = 0; o < n_out; ++o) {
        const int8_t *row = w + o * FLAPINV_ROW(n_in);
        int32_t acc = bias[o];
        for (i = 0; i < n_in; ++i) {
            acc += (int32_t)row[i] * x[i];
        }
        out[o] = (add ? out[o] : 0) + rq(acc, mult[o], shift[o]);
    }
}

#define FC_S16(name, x, n_in, n_out, out, add) \
    fc_s16(x, n_in, flapinv_s8_##name##_w, flapinv_s8_##name##_b, flapinv_s8_##name##_m, flapinv_s8_##name##_s, \
           n_out, out, add)

/* GRU gates in Q3.12 -> new Q0.15 state (golden.gru_gates). */
static void gru_gates(const int32_t *gxv, const int32_t *ghv, int16_t *h, int n)
{
    int j;
    for (j = 0; j < n; ++j) {
        int32_t r = lut(flapinv_s8_sigmoid_table, sat(gxv[j] + ghv[j], -32768, 32767));
        int32_t z = lut(flapinv_s8_sigmoid_table, sat(gxv[n + j] + ghv[n + j], -32768, 32767));
        int32_t hn = sat(ghv[2 * n + j], -32768, 32767);
        int32_t nn = lut(flapinv_s8_tanh_table, sat(gxv[2 * n + j] + mulq15(r, hn), -32768, 32767));
        h[j] = (int16_t)sat(nn + mulq15(z, h[j] - nn), -32767, 32767);
    }
}

#if FLAPINV_HAS_ASL
/* golden.asl for channel c. */
static void asl_channel(int c)
{
    const int nf = FLAPINV_NF;
    int t, k, o;
    for (t = 0; t < H; ++t) {
        col[t] = xq[t * F + c];
    }
    FC_S16(dft, col, H, 2 * nf, tmp, 0);
    for (k = 0; k < 2 * nf; ++k) {
        spec[k] = (int16_t)sat(tmp[k], -32767, 32767);
    }
    for (k = 0; k < nf; ++k) {
        int32_t re = spec[k], im = spec[nf + k];
        int32_t mag = (int32_t)isqrt((uint32_t)(re * re + im * im));
        int32_t cs = 32767, sn = 0;
        int kb = FLAPINV_PROJ_PER_BIN_W ? k : 0;
        int kbb = FLAPINV_PROJ_PER_BIN_B ? k : 0;
        if (mag > 0) {
            cs = sat(div_round(re * 32768, mag), -32767, 32767);
            sn = sat(div_round(im * 32768, mag), -32767, 32767);
        }
        for (o = 0; o < FLAPINV_P; ++o) {
            int i = kb * FLAPINV_P + o;
            int32_t pm = rq(flapinv_s8_proj_w_mag[i] * mag, flapinv_s8_proj_m_mag[i], flapinv_s8_proj_s_mag[i]);
            int32_t acc = flapinv_s8_proj_w_cs[2 * i] * cs + flapinv_s8_proj_w_cs[2 * i + 1] * sn;
            int32_t pc = rq(acc, flapinv_s8_proj_m_cs[i], flapinv_s8_proj_s_cs[i]);
            int32_t v = pm + pc + flapinv_s8_proj_b[kbb * FLAPINV_P + o];
            hidden[k * FLAPINV_P + o] = (int16_t)sat(v, 0, FLAPINV_QMAX_PROJ);
        }
    }
    FC_S16(gate, hidden, nf * FLAPINV_P, nf, tmp, 0);
    for (k = 0; k < nf; ++k) {
        int32_t z = sat(tmp[k], -32768, 32767);
        int32_t w;
        if (FLAPINV_ASL_GATE) {
            z = mulq15(z, lut(flapinv_s8_sigmoid_table, z));
        }
        w = lut(flapinv_s8_sigmoid_table, z);
        y_spec[k] = (int16_t)mulq15(spec[k], w);
        y_spec[nf + k] = (int16_t)mulq15(spec[nf + k], w);
    }
    FC_S16(idft, y_spec, 2 * nf, H, tmp, 0);
    for (t = 0; t < H; ++t) {
        int32_t acc = tmp[t];
        if (FLAPINV_ASL_SKIP) {
            acc += rq(xq[t * F + c], FLAPINV_SKIP_MULT, FLAPINV_SKIP_SHIFT);
        }
        a_buf[t * F + c] = (int16_t)sat(acc, -32767, 32767);
    }
}
#endif

/* golden.attention: context ctx from the Q0.15 decoder state h_dec. */
static void attend(void)
{
    int t, a, j;
    int32_t m = INT32_MIN, total = 0;
    int64_t inv;
    FC_S16(query, h_dec, D, D, q_buf, 0);
    for (t = 0; t < H; ++t) {
        int32_t s = 0;
        FC_S16(key, enc + t * HE, HE, D, kq, 0);
        for (a = 0; a < D; ++a) {
            s += flapinv_s8_att_v[a] * lut(flapinv_s8_tanh_table, sat(kq[a] + q_buf[a], -32768, 32767));
        }
        score[t] = s;
        if (s > m) {
            m = s;
        }
    }
    for (t = 0; t < H; ++t) {
        int32_t xs = rq(score[t] - m, FLAPINV_SOFTMAX_MULT, FLAPINV_SOFTMAX_SHIFT);
        score[t] = exp_lut(xs < -65536 ? -65536 : xs);
        total += score[t];
    }
    inv = (((int64_t)1 << 51) + total / 2) / total;
    for (j = 0; j < HE; ++j) {
        ctx_acc[j] = 0;
    }
    for (t = 0; t < H; ++t) {
        int32_t alpha = (int32_t)(((int64_t)score[t] * inv + ((int64_t)1 << 35)) >> 36); /* Q0.15 */
        for (j = 0; j < HE; ++j) {
            ctx_acc[j] += alpha * enc[t * HE + j];
        }
    }
    for (j = 0; j < HE; ++j) {
        ctx[j] = (int16_t)sat(rq(ctx_acc[j], FLAPINV_CTX_MULT, FLAPINV_CTX_SHIFT), -32767, 32767);
    }
}

static int infer_reference(const float *window, float *out)
{
    int t, j, step;
    quantize_input(window, xq);
#if FLAPINV_HAS_ASL
    for (t = 0; t < F; ++t) {
        asl_channel(t);
    }
#endif
    for (j = 0; j < HE; ++j) {
        h_enc[j] = 0;
    }
    for (t = 0; t < H; ++t) {
        const int16_t *a = A_IN + t * F;
        FC_S16(emb, a, F, FLAPINV_E, tmp, 0);
        for (j = 0; j < FLAPINV_E; ++j) {
            e_buf[j] = (int16_t)sat(tmp[j], 0, 32767);
        }
        FC_S16(enc_ih, e_buf, FLAPINV_E, 3 * HE, gx, 0);
        FC_S16(enc_hh, h_enc, HE, 3 * HE, gh, 0);
        gru_gates(gx, gh, h_enc, HE);
        FC_S16(res, a, F, HE, tmp, 0);
        for (j = 0; j < HE; ++j) {
            int32_t v = rq(h_enc[j], FLAPINV_ENC_H_MULT, FLAPINV_ENC_H_SHIFT) + tmp[j];
            enc[t * HE + j] = (int16_t)sat(v, 0, 32767);
        }
    }
    FC_S16(h0, h_enc, HE, D, tmp, 0);
    for (j = 0; j < D; ++j) {
        h_dec[j] = (int16_t)lut(flapinv_s8_tanh_table, sat(tmp[j], -32768, 32767));
    }
    FC_S16(y0, A_IN + (H - 1) * F, F, FLAPINV_O, tmp, 0);
    for (j = 0; j < FLAPINV_O; ++j) {
        y_buf[j] = (int16_t)sat(tmp[j], -32767, 32767);
    }
    for (step = 0; step < FLAPINV_T; ++step) {
        FC_S16(demb, y_buf, FLAPINV_O, FLAPINV_DE, tmp, 0);
        for (j = 0; j < FLAPINV_DE; ++j) {
            ed[j] = (int16_t)sat(tmp[j], -32767, 32767);
        }
        attend();
        FC_S16(dec_ih_e, ed, FLAPINV_DE, 3 * D, gx, 0);
        FC_S16(dec_ih_c, ctx, HE, 3 * D, gx, 1);
        FC_S16(dec_hh, h_dec, D, 3 * D, gh, 0);
        gru_gates(gx, gh, h_dec, D);
        FC_S16(out_h, h_dec, D, FLAPINV_O, tmp, 0);
        FC_S16(out_c, ctx, HE, FLAPINV_O, tmp, 1);
        FC_S16(out_e, ed, FLAPINV_DE, FLAPINV_O, tmp, 1);
        for (j = 0; j < FLAPINV_O; ++j) {
            float v;
            y_buf[j] = (int16_t)sat(tmp[j], -32767, 32767);
            v = (float)y_buf[j] * flapinv_s8_out_mul[j];
            out[step * FLAPINV_O + j] = v + flapinv_s8_out_add[j];
        }
    }
    return 0;
}

#endif /* !FLAPINV_S8_FAST */

int flapinv_infer_s8(const float *window, float *out)
{
    int status = flapinv_check_window(window);
    if (status != FLAPINV_OK) {
        return status;
    }
#if FLAPINV_S8_FAST
    return flapinv_infer_s8_fast(window, out);
#else
    return infer_reference(window, out);
#endif
}

#endif /* FLAPINV_HAS_INT8 */
