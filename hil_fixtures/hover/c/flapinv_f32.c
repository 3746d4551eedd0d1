/*
 * fp32 reference path of the flapinv kernel: the deployment form of the model, op by op
 * (export/deploy_model.py), written for reading rather than speed.
 */
#include <math.h>

#include "flapinv.h"

#define H FLAPINV_H
#define F FLAPINV_F
#define HE FLAPINV_HE
#define D FLAPINV_D

static float xn[H * F];
static float enc[H * HE];
static float h_enc[HE];
static float h_dec[D];
static float e_buf[FLAPINV_E];
static float gx[3 * FLAPINV_GMAX];
static float gh[3 * FLAPINV_GMAX];
static float res[HE];
static float q_buf[D];
static float score[H];
static float ctx[HE];
static float y_buf[FLAPINV_O];
static float ed[FLAPINV_DE];
static float cat_buf[FLAPINV_DE + HE + D];
#if FLAPINV_HAS_ASL
static float a_buf[H * F];
static float spec[2 * FLAPINV_NF];
static float hidden[FLAPINV_NF * FLAPINV_P];
static float gate_w[FLAPINV_NF];
#define A_IN a_buf
#else
#define A_IN xn
#endif

static float sigmoid(float x)
{
    return 1.0f / (1.0f + expf(-x));
}

/* out[o] = b[o] + sum_i w[o * n_in + i] * x[i]  (b may be NULL) */
static void linear(const float *w, const float *b, const float *x, int n_in, int n_out, float *out)
{
    int o, i;
    for (o = 0; o < n_out; ++o) {
        const float *row = w + o * n_in;
        float acc = b ? b[o] : 0.0f;
        for (i = 0; i < n_in; ++i) {
            acc += row[i] * x[i];
        }
        out[o] = acc;
    }
}

/* PyTorch GRU cell (r, z, n gate order, reset applied after the recurrent product). */
static void gru_update(const float *gxv, const float *ghv, float *h, int n)
{
    int j;
    for (j = 0; j < n; ++j) {
        float r = sigmoid(gxv[j] + ghv[j]);
        float z = sigmoid(gxv[n + j] + ghv[n + j]);
        float nn = tanhf(gxv[2 * n + j] + r * ghv[2 * n + j]);
        h[j] = (1.0f - z) * nn + z * h[j];
    }
}

#if FLAPINV_HAS_ASL
/* Adaptive Spectrum Layer on channel c: DFT of the retained bins, gate, inverse DFT (+ x). */
static void asl_channel(int c)
{
    int r, t, k, o;
    const int nf = FLAPINV_NF;
    for (r = 0; r < 2 * nf; ++r) {
        const float *basis = flapinv_f32_dft + r * H;
        float acc = 0.0f;
        for (t = 0; t < H; ++t) {
            acc += basis[t] * xn[t * F + c];
        }
        spec[r] = acc;
    }
    for (k = 0; k < nf; ++k) {
        float re = spec[k], im = spec[nf + k];
        float power = re * re + im * im;
        float mag = 0.0f, cs = 1.0f, sn = 0.0f;
        const float *w = flapinv_f32_proj_w + (FLAPINV_PROJ_PER_BIN_W ? k : 0) * FLAPINV_P * 3;
        const float *b = flapinv_f32_proj_b + (FLAPINV_PROJ_PER_BIN_B ? k : 0) * FLAPINV_P;
        if (power > 1e-30f) {
            mag = sqrtf(power);
            cs = re / mag;
            sn = im / mag;
        }
        for (o = 0; o < FLAPINV_P; ++o) {
            float v = w[o * 3] * mag + w[o * 3 + 1] * cs + w[o * 3 + 2] * sn + b[o];
            hidden[k * FLAPINV_P + o] = v > 0.0f ? v : 0.0f;
        }
    }
    linear(flapinv_f32_gate_w, flapinv_f32_gate_b, hidden, nf * FLAPINV_P, nf, gate_w);
    for (k = 0; k < nf; ++k) {
        float z = gate_w[k];
        if (FLAPINV_ASL_GATE) {
            z = z * sigmoid(z);
        }
        z = sigmoid(z);
        spec[k] *= z;
        spec[nf + k] *= z;
    }
    for (t = 0; t < H; ++t) {
        const float *basis = flapinv_f32_idft + t * 2 * nf;
        float acc = 0.0f;
        for (r = 0; r < 2 * nf; ++r) {
            acc += basis[r] * spec[r];
        }
        a_buf[t * F + c] = FLAPINV_ASL_SKIP ? acc + xn[t * F + c] : acc;
    }
}
#endif

/* Additive attention over the encoder outputs for decoder state h_dec -> ctx. */
static void attend(void)
{
    int t, a, j;
    float m = -INFINITY, sum = 0.0f;
    linear(flapinv_f32_query_w, 0, h_dec, D, D, q_buf);
    for (t = 0; t < H; ++t) {
        float s = 0.0f;
        for (a = 0; a < D; ++a) {
            const float *row = flapinv_f32_key_w + a * HE;
            float k = flapinv_f32_key_b[a];
            for (j = 0; j < HE; ++j) {
                k += row[j] * enc[t * HE + j];
            }
            s += flapinv_f32_att_v[a] * tanhf(k + q_buf[a]);
        }
        score[t] = s;
        if (s > m) {
            m = s;
        }
    }
    for (t = 0; t < H; ++t) {
        score[t] = expf(score[t] - m);
        sum += score[t];
    }
    for (j = 0; j < HE; ++j) {
        ctx[j] = 0.0f;
    }
    for (t = 0; t < H; ++t) {
        float alpha = score[t] / sum;
        for (j = 0; j < HE; ++j) {
            ctx[j] += alpha * enc[t * HE + j];
        }
    }
}

int flapinv_infer_f32(const float *window, float *out)
{
    int t, c, j, step;
    int status = flapinv_check_window(window);
    if (status != FLAPINV_OK) {
        return status;
    }
    for (t = 0; t < H; ++t) {
        for (c = 0; c < F; ++c) {
            xn[t * F + c] = window[t * F + c] * flapinv_f32_in_scale[c] + flapinv_f32_in_shift[c];
        }
    }
#if FLAPINV_HAS_ASL
    for (c = 0; c < F; ++c) {
        asl_channel(c);
    }
#endif
    for (j = 0; j < HE; ++j) {
        h_enc[j] = 0.0f;
    }
    for (t = 0; t < H; ++t) {
        const float *a = A_IN + t * F;
        linear(flapinv_f32_emb_w, flapinv_f32_emb_b, a, F, FLAPINV_E, e_buf);
        for (j = 0; j < FLAPINV_E; ++j) {
            e_buf[j] = e_buf[j] > 0.0f ? e_buf[j] : 0.0f;
        }
        linear(flapinv_f32_enc_wih, flapinv_f32_enc_bih, e_buf, FLAPINV_E, 3 * HE, gx);
        linear(flapinv_f32_enc_whh, flapinv_f32_enc_bhh, h_enc, HE, 3 * HE, gh);
        gru_update(gx, gh, h_enc, HE);
        linear(flapinv_f32_res_w, flapinv_f32_res_b, a, F, HE, res);
        for (j = 0; j < HE; ++j) {
            float v = h_enc[j] + res[j];
            enc[t * HE + j] = v > 0.0f ? v : 0.0f;
        }
    }
    linear(flapinv_f32_h0_w, flapinv_f32_h0_b, h_enc, HE, D, h_dec);
    for (j = 0; j < D; ++j) {
        h_dec[j] = tanhf(h_dec[j]);
    }
    linear(flapinv_f32_y0_w, flapinv_f32_y0_b, A_IN + (H - 1) * F, F, FLAPINV_O, y_buf);
    for (step = 0; step < FLAPINV_T; ++step) {
        linear(flapinv_f32_demb_w, flapinv_f32_demb_b, y_buf, FLAPINV_O, FLAPINV_DE, ed);
        attend();
        for (j = 0; j < FLAPINV_DE; ++j) {
            cat_buf[j] = ed[j];
        }
        for (j = 0; j < HE; ++j) {
            cat_buf[FLAPINV_DE + j] = ctx[j];
        }
        linear(flapinv_f32_dec_wih, flapinv_f32_dec_bih, cat_buf, FLAPINV_DE + HE, 3 * D, gx);
        linear(flapinv_f32_dec_whh, flapinv_f32_dec_bhh, h_dec, D, 3 * D, gh);
        gru_update(gx, gh, h_dec, D);
        for (j = 0; j < D; ++j) {
            cat_buf[j] = h_dec[j];
        }
        for (j = 0; j < HE; ++j) {
            cat_buf[D + j] = ctx[j];
        }
        for (j = 0; j < FLAPINV_DE; ++j) {
            cat_buf[D + HE + j] = ed[j];
        }
        linear(flapinv_f32_out_w, flapinv_f32_out_b, cat_buf, D + HE + FLAPINV_DE, FLAPINV_O, y_buf);
        for (j = 0; j < FLAPINV_O; ++j) {
            out[step * FLAPINV_O + j] = y_buf[j] * flapinv_f32_out_scale[j] + flapinv_f32_out_shift[j];
        }
    }
    return FLAPINV_OK;
}
