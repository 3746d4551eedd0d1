/*
 * The export's fp32 reference path (flapinv_f32.c, and the front end of flapinv_ring.c) for
 * eight windows at once (L lanes): the host bridge's fast form of the same kernel.
 *
 * Every activation buffer has the lane (window) as its last, contiguous index, so each
 * multiply-add of the reference is one operation on a vector of lanes, in the reference's own
 * order: each lane accumulates exactly as the reference does (built with -ffp-contract=off,
 * and gcc reassociates nothing without -ffast-math), so each window gets the reference's bits.
 * The reference is latency-bound (one serial accumulator per output); here the lanes run side
 * by side. expf, tanhf and sqrtf stay libm's scalar calls, per lane, as the reference calls
 * them. The decimating front end runs all (row, channel) accumulators of a window side by side
 * (each still sums its taps oldest sample first, as flapinv_fir_output does).
 *
 * flapinv_batch_f32_lanes: n raw windows (FLAPINV_RAW_H x FLAPINV_F floats each, model order)
 * -> n outputs (FLAPINV_T x FLAPINV_O), status[i] as flapinv_infer_f32 returns it (0: written);
 * flapinv_batch_f32: the same through the reference, window by window.
 * A last group of 4 to 7 windows is padded with copies of its last window; fewer than 4 run
 * through the reference (the same bits).
 * Static buffers: not reentrant.
 */
#include <math.h>
#include <string.h>

#include "flapinv.h"

#define L 8 /* lanes: one 256-bit vector of floats */
#define H FLAPINV_H
#define F FLAPINV_F
#define HE FLAPINV_HE
#define D FLAPINV_D
#define O FLAPINV_O
#define NF FLAPINV_NF

/* one value of every lane: a gcc vector (element-wise IEEE operations, in registers) */
typedef float lanes __attribute__((vector_size(L * sizeof(float))));
#define SPLAT(v) {(v), (v), (v), (v), (v), (v), (v), (v)} /* L copies of v */

static lanes xn[H * F];
static lanes enc[H * HE];
static lanes h_enc[HE];
static lanes h_dec[D];
static lanes e_buf[FLAPINV_E];
static lanes gx[3 * FLAPINV_GMAX];
static lanes gh[3 * FLAPINV_GMAX];
static lanes res[HE];
static lanes q_buf[D];
static lanes keys[D]; /* attention keys of one encoder step */
static lanes score[H];
static lanes ctx[HE];
static lanes y_buf[O];
static lanes ed[FLAPINV_DE];
static lanes cat_buf[FLAPINV_DE + HE + D];
#if FLAPINV_HAS_ASL
static lanes a_buf[H * F];
static lanes spec[2 * NF];
static lanes hidden[NF * FLAPINV_P];
static lanes gate_w[NF];
static lanes column[H]; /* one channel's inverse DFT */
#define A_IN a_buf
#else
#define A_IN xn
#endif

static float sigmoid(float x)
{
    return 1.0f / (1.0f + expf(-x));
}

/* out[o][l] = b[o] + sum_i w[o * n_in + i] * x[i * stride][l]  (b may be NULL), each sum in the
 * reference's order; four outputs at a time, so that four accumulator chains are in flight. */
static void linear_strided(const float *w, const float *b, const lanes *x, int stride, int n_in, int n_out, lanes *out)
{
    const int n4 = n_out - n_out % 4;
    int o, i;
    for (o = 0; o < n4; o += 4) {
        const float *r0 = w + o * n_in, *r1 = r0 + n_in, *r2 = r1 + n_in, *r3 = r2 + n_in;
        lanes a0 = SPLAT(b ? b[o] : 0.0f), a1 = SPLAT(b ? b[o + 1] : 0.0f);
        lanes a2 = SPLAT(b ? b[o + 2] : 0.0f), a3 = SPLAT(b ? b[o + 3] : 0.0f);
        for (i = 0; i < n_in; ++i) {
            const lanes xi = x[i * stride];
            a0 += r0[i] * xi;
            a1 += r1[i] * xi;
            a2 += r2[i] * xi;
            a3 += r3[i] * xi;
        }
        out[o] = a0;
        out[o + 1] = a1;
        out[o + 2] = a2;
        out[o + 3] = a3;
    }
    for (o = n4; o < n_out; ++o) {
        const float *row = w + o * n_in;
        lanes acc = SPLAT(b ? b[o] : 0.0f);
        for (i = 0; i < n_in; ++i) {
            acc += row[i] * x[i * stride];
        }
        out[o] = acc;
    }
}

static void linear(const float *w, const float *b, const lanes *x, int n_in, int n_out, lanes *out)
{
    linear_strided(w, b, x, 1, n_in, n_out, out);
}

/* PyTorch GRU cell (r, z, n gate order, reset applied after the recurrent product). */
static void gru_update(const lanes *gxv, const lanes *ghv, lanes *h, int n)
{
    int j, l;
    for (j = 0; j < n; ++j) {
        for (l = 0; l < L; ++l) {
            float r = sigmoid(gxv[j][l] + ghv[j][l]);
            float z = sigmoid(gxv[n + j][l] + ghv[n + j][l]);
            float nn = tanhf(gxv[2 * n + j][l] + r * ghv[2 * n + j][l]);
            h[j][l] = (1.0f - z) * nn + z * h[j][l];
        }
    }
}

#if FLAPINV_HAS_ASL
/* Adaptive Spectrum Layer on channel c: DFT of the retained bins, gate, inverse DFT (+ x). */
static void asl_channel(int c)
{
    int t, k, o, l;
    linear_strided(flapinv_f32_dft, 0, xn + c, F, H, 2 * NF, spec);
    for (k = 0; k < NF; ++k) {
        const float *w = flapinv_f32_proj_w + (FLAPINV_PROJ_PER_BIN_W ? k : 0) * FLAPINV_P * 3;
        const float *b = flapinv_f32_proj_b + (FLAPINV_PROJ_PER_BIN_B ? k : 0) * FLAPINV_P;
        for (l = 0; l < L; ++l) {
            float re = spec[k][l], im = spec[NF + k][l];
            float power = re * re + im * im;
            float mag = 0.0f, cs = 1.0f, sn = 0.0f;
            if (power > 1e-30f) {
                mag = sqrtf(power);
                cs = re / mag;
                sn = im / mag;
            }
            for (o = 0; o < FLAPINV_P; ++o) {
                float v = w[o * 3] * mag + w[o * 3 + 1] * cs + w[o * 3 + 2] * sn + b[o];
                hidden[k * FLAPINV_P + o][l] = v > 0.0f ? v : 0.0f;
            }
        }
    }
    linear(flapinv_f32_gate_w, flapinv_f32_gate_b, hidden, NF * FLAPINV_P, NF, gate_w);
    for (k = 0; k < NF; ++k) {
        for (l = 0; l < L; ++l) {
            float z = gate_w[k][l];
            if (FLAPINV_ASL_GATE) {
                z = z * sigmoid(z);
            }
            z = sigmoid(z);
            spec[k][l] *= z;
            spec[NF + k][l] *= z;
        }
    }
    linear(flapinv_f32_idft, 0, spec, 2 * NF, H, column);
    for (t = 0; t < H; ++t) {
        for (l = 0; l < L; ++l) {
            a_buf[t * F + c][l] = FLAPINV_ASL_SKIP ? column[t][l] + xn[t * F + c][l] : column[t][l];
        }
    }
}
#endif

/* Additive attention over the encoder outputs for decoder state h_dec -> ctx. */
static void attend(void)
{
    int t, a, j, l;
    lanes m, sum, alpha;
    linear(flapinv_f32_query_w, 0, h_dec, D, D, q_buf);
    for (l = 0; l < L; ++l) {
        m[l] = -INFINITY;
        sum[l] = 0.0f;
    }
    for (t = 0; t < H; ++t) {
        lanes s = {0.0f};
        linear(flapinv_f32_key_w, flapinv_f32_key_b, enc + t * HE, HE, D, keys);
        for (a = 0; a < D; ++a) {
            for (l = 0; l < L; ++l) {
                s[l] += flapinv_f32_att_v[a] * tanhf(keys[a][l] + q_buf[a][l]);
            }
        }
        for (l = 0; l < L; ++l) {
            score[t][l] = s[l];
            if (s[l] > m[l]) {
                m[l] = s[l];
            }
        }
    }
    for (t = 0; t < H; ++t) {
        for (l = 0; l < L; ++l) {
            score[t][l] = expf(score[t][l] - m[l]);
            sum[l] += score[t][l];
        }
    }
    for (j = 0; j < HE; ++j) {
        for (l = 0; l < L; ++l) {
            ctx[j][l] = 0.0f;
        }
    }
    for (t = 0; t < H; ++t) {
        for (l = 0; l < L; ++l) {
            alpha[l] = score[t][l] / sum[l];
        }
        for (j = 0; j < HE; ++j) {
            for (l = 0; l < L; ++l) {
                ctx[j][l] += alpha[l] * enc[t * HE + j][l];
            }
        }
    }
}

/* flapinv_frontend_window of one raw window: every (row, channel) accumulator advanced tap by
 * tap, each summing its taps in the reference's order (tap 0 first); then the same mean removal. */
static void frontend_window(const float *raw, float *window)
{
#if FLAPINV_DECIMATE > 1
    static float acc[H * F];
    int k, m, c;
    memset(acc, 0, sizeof acc);
    for (m = 0; m < FLAPINV_TAPS; ++m) {
        const float tap = flapinv_fir[m];
        const int row = FLAPINV_REVERSE_INPUT ? FLAPINV_TAPS - 1 - m : m;
        for (k = 0; k < H; ++k) {
            const float *x = raw + (k * FLAPINV_DECIMATE + row) * F;
            for (c = 0; c < F; ++c) {
                acc[k * F + c] += tap * x[c];
            }
        }
    }
    memcpy(window, acc, sizeof acc);
#if FLAPINV_REMOVE_MEAN
    flapinv_remove_window_mean(window);
#endif
#else
    memcpy(window, raw, sizeof(float) * H * F);
#endif
}

/* The reference's network on L model windows [L][H * F] -> y [L][T * O]. */
static void infer_lanes(const float (*window)[H * F], float (*y)[FLAPINV_T * O])
{
    int t, c, j, step, l;
    for (t = 0; t < H; ++t) {
        for (c = 0; c < F; ++c) {
            for (l = 0; l < L; ++l) {
                xn[t * F + c][l] = window[l][t * F + c] * flapinv_f32_in_scale[c] + flapinv_f32_in_shift[c];
            }
        }
    }
#if FLAPINV_HAS_ASL
    for (c = 0; c < F; ++c) {
        asl_channel(c);
    }
#endif
    memset(h_enc, 0, sizeof h_enc);
    for (t = 0; t < H; ++t) {
        const lanes *a = A_IN + t * F;
        linear(flapinv_f32_emb_w, flapinv_f32_emb_b, a, F, FLAPINV_E, e_buf);
        for (j = 0; j < FLAPINV_E; ++j) {
            for (l = 0; l < L; ++l) {
                e_buf[j][l] = e_buf[j][l] > 0.0f ? e_buf[j][l] : 0.0f;
            }
        }
        linear(flapinv_f32_enc_wih, flapinv_f32_enc_bih, e_buf, FLAPINV_E, 3 * HE, gx);
        linear(flapinv_f32_enc_whh, flapinv_f32_enc_bhh, h_enc, HE, 3 * HE, gh);
        gru_update(gx, gh, h_enc, HE);
        linear(flapinv_f32_res_w, flapinv_f32_res_b, a, F, HE, res);
        for (j = 0; j < HE; ++j) {
            for (l = 0; l < L; ++l) {
                float v = h_enc[j][l] + res[j][l];
                enc[t * HE + j][l] = v > 0.0f ? v : 0.0f;
            }
        }
    }
    linear(flapinv_f32_h0_w, flapinv_f32_h0_b, h_enc, HE, D, h_dec);
    for (j = 0; j < D; ++j) {
        for (l = 0; l < L; ++l) {
            h_dec[j][l] = tanhf(h_dec[j][l]);
        }
    }
    linear(flapinv_f32_y0_w, flapinv_f32_y0_b, A_IN + (H - 1) * F, F, O, y_buf);
    for (step = 0; step < FLAPINV_T; ++step) {
        linear(flapinv_f32_demb_w, flapinv_f32_demb_b, y_buf, O, FLAPINV_DE, ed);
        attend();
        memcpy(cat_buf, ed, sizeof ed);
        memcpy(cat_buf + FLAPINV_DE, ctx, sizeof ctx);
        linear(flapinv_f32_dec_wih, flapinv_f32_dec_bih, cat_buf, FLAPINV_DE + HE, 3 * D, gx);
        linear(flapinv_f32_dec_whh, flapinv_f32_dec_bhh, h_dec, D, 3 * D, gh);
        gru_update(gx, gh, h_dec, D);
        memcpy(cat_buf, h_dec, sizeof h_dec);
        memcpy(cat_buf + D, ctx, sizeof ctx);
        memcpy(cat_buf + D + HE, ed, sizeof ed);
        linear(flapinv_f32_out_w, flapinv_f32_out_b, cat_buf, D + HE + FLAPINV_DE, O, y_buf);
        for (j = 0; j < O; ++j) {
            for (l = 0; l < L; ++l) {
                y[l][step * O + j] = y_buf[j][l] * flapinv_f32_out_scale[j] + flapinv_f32_out_shift[j];
            }
        }
    }
}

void flapinv_batch_f32_lanes(const float *raw, long n, float *out, int *status)
{
    static float window[L][H * F];
    static float y[L][FLAPINV_T * O];
    long i0;
    int l;
    for (i0 = 0; i0 < n; i0 += L) {
        const int used = n - i0 < L ? (int)(n - i0) : L;
        if (used < L / 2) { /* a few windows: the reference is cheaper than eight lanes */
            for (l = 0; l < used; ++l) {
                frontend_window(raw + (i0 + l) * (long)(FLAPINV_RAW_H * F), window[0]);
                status[i0 + l] = flapinv_infer_f32(window[0], out + (i0 + l) * (long)(FLAPINV_T * O));
            }
            break;
        }
        for (l = 0; l < L; ++l) {
            const long i = i0 + (l < used ? l : used - 1);
            frontend_window(raw + i * (long)(FLAPINV_RAW_H * F), window[l]);
        }
        infer_lanes((const float (*)[H * F])window, y);
        for (l = 0; l < used; ++l) {
            status[i0 + l] = flapinv_check_window(window[l]);
            if (status[i0 + l] == FLAPINV_OK) {
                memcpy(out + (i0 + l) * (long)(FLAPINV_T * O), y[l], sizeof y[l]);
            }
        }
    }
}

/* The reference itself, window by window (the export's own front end and flapinv_infer_f32): what
 * the lanes are tested against, and the C backend's path when asked for the reference. */
void flapinv_batch_f32(const float *raw, long n, float *out, int *status)
{
    static float window[H * F];
    long i;
    for (i = 0; i < n; ++i) {
        flapinv_frontend_window(raw + i * (long)(FLAPINV_RAW_H * F), window);
        status[i] = flapinv_infer_f32(window, out + i * (long)(FLAPINV_T * O));
    }
}
