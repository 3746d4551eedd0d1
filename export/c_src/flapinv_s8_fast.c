/*
 * Optimized int8 path (FLAPINV_S8_FAST = 1, the default on cores with the Arm DSP extension;
 * see flapinv_s8_ops.h). Same integer arithmetic as the reference flapinv_s8.c and
 * export/golden.py, bit for bit, arranged for Cortex-M4F/M7:
 *
 * - Fully connected layers (all 16x8: int16 activations, int8 weights): the input vector is
 *   arranged once per call into 16-bit pairs, (x0, x2) and (x1, x3) for each group of 4
 *   (pairs_s16), so one 32-bit weight
 *   word w0..w3 gives (w0, w2) and (w1, w3) with SXTB16 and two SMLADs do 4 multiply-
 *   accumulates; 3 output rows per pass (GRU layers have 3·hidden rows) share each input
 *   load. Weight rows are zero-padded to whole words by the exporter, so there is no tail.
 * - Requantization in 32 bits: for shift s >= 33 (all but degenerate rows)
 *   floor((acc·m + 2^(s-1)) / 2^s) = ((hi >> (s - 33)) + 1) >> 1 with hi = floor(acc·m / 2^32)
 *   (SMULL's high word): adding 2^(s-1) cannot carry out of the discarded low word, and
 *   floor(floor(x / 2^(k-1) + 1) / 2) = floor((x + 2^(k-1)) / 2^k). Then SSAT #29. Rows with
 *   s <= 32 take the exact 64-bit form.
 * - Q0.15 products in int32 (|a·b| < 2^31 for every operand range here), saturations with SSAT,
 *   input flooring by conversion instead of floorf.
 * - Attention: keys projected once per window when the decoder runs several steps (as
 *   golden.attention); the context sum two columns at a time.
 * Right shifts of negative values are arithmetic (checked below; true of gcc, clang, armcc).
 */
#include <stdint.h>

#include "flapinv_s8_ops.h"

#if FLAPINV_HAS_INT8 && FLAPINV_S8_FAST

#define H FLAPINV_H
#define F FLAPINV_F
#define HE FLAPINV_HE
#define D FLAPINV_D
#define MAX2(a, b) ((a) > (b) ? (a) : (b))
/* Longest FC input: the pair scratch holds FLAPINV_ROW(n) / 2 words of it. */
#define XS_ASL (FLAPINV_HAS_ASL ? MAX2(H, MAX2(FLAPINV_NF * FLAPINV_P, 2 * FLAPINV_NF)) : 1)
#define XS_N MAX2(MAX2(MAX2(F, FLAPINV_E), MAX2(HE, D)), MAX2(MAX2(FLAPINV_DE, FLAPINV_O), XS_ASL))
#define CACHE_KEYS (FLAPINV_T > 1)

#if defined(__GNUC__)
#define HOT_INLINE static inline __attribute__((always_inline))
#define COLD static __attribute__((noinline, cold))
#define LIKELY(x) __builtin_expect(!!(x), 1)
#else
#define HOT_INLINE static inline
#define COLD static
#define LIKELY(x) (x)
#endif

typedef char flapinv_asr_check[((-9 >> 1) == -5 && ((int64_t)-9 >> 1) == -5) ? 1 : -1];

static int16_t xq[H * F];
static int16_t enc[H * HE];
static int16_t h_enc[HE];
static int16_t h_dec[D];
static int16_t e_buf[FLAPINV_E];
static int32_t gx[3 * FLAPINV_GMAX];
static int32_t gh[3 * FLAPINV_GMAX];
static int32_t tmp[FLAPINV_TMAX];
static int32_t res_t[HE];
static int32_t q_buf[D];
static int32_t score[H];
static int16_t ctx[HE];
static int16_t y_buf[FLAPINV_O];
static int32_t y_acc[FLAPINV_O];
static int16_t ed[FLAPINV_DE];
static uint32_t xs[FLAPINV_ROW(XS_N) / 2];
#if CACHE_KEYS
static int32_t keys[H * D];
#else
static int32_t kq[D];
#endif
#if FLAPINV_HAS_ASL
static int16_t a_buf[H * F];
static int16_t spec[2 * FLAPINV_NF];
static int16_t y_spec[2 * FLAPINV_NF];
static int32_t mag_k[FLAPINV_NF];
static uint32_t cs_k[FLAPINV_NF];
static int16_t hidden[FLAPINV_NF * FLAPINV_P];
#define A_IN a_buf
#else
#define A_IN xq
#endif

/* rq() for shift >= 1 with 64-bit arithmetic shifts (exact; no branch on the sign). */
HOT_INLINE int32_t rq_wide_inline(int32_t acc, int32_t mult, int shift)
{
    int64_t v = ((int64_t)acc * mult + ((int64_t)1 << (shift - 1))) >> shift;
    return (int32_t)(v > FLAPINV_RQ_MAX ? FLAPINV_RQ_MAX : (v < FLAPINV_RQ_MIN ? FLAPINV_RQ_MIN : v));
}

COLD int32_t rq_wide(int32_t acc, int32_t mult, int shift)
{
    return rq_wide_inline(acc, mult, shift);
}

/* rq() in 32 bits (see the file comment); equal to rq() for every input. */
HOT_INLINE int32_t rq_fast(int32_t acc, int32_t mult, int shift)
{
    if (LIKELY(shift > 32)) {
        int32_t hi = (int32_t)(((int64_t)acc * mult) >> 32);
        return dsp_ssat(((hi >> (shift - 33)) + 1) >> 1, 29);
    }
    return rq_wide(acc, mult, shift);
}

/* sat(v, 0, 32767) (a ReLU into int16): SSAT #16 and one compare. */
HOT_INLINE int32_t relu16(int32_t v)
{
    v = dsp_ssat(v, 16);
    return v < 0 ? 0 : v;
}

/* sat(v, 0, FLAPINV_QMAX_PROJ), the ASL projection's ReLU (its bound may be below 32767). */
HOT_INLINE int32_t relu_proj(int32_t v)
{
    v = relu16(v);
    return v > FLAPINV_QMAX_PROJ ? FLAPINV_QMAX_PROJ : v;
}

/* sat(v, -32767, 32767). */
HOT_INLINE int32_t sat16s(int32_t v)
{
    v = dsp_ssat(v, 16);
    return v < -32767 ? -32767 : v;
}

/* Q0.15 product with rounding; exact in int32 for |a| <= 32768, |b| <= 65534. */
HOT_INLINE int32_t q15mul(int32_t a, int32_t b)
{
    return (a * b + (1 << 14)) >> 15;
}

/* n int16 values -> xs as 16-bit pairs (x0, x2), (x1, x3) per group of 4, zero-padded. */
static void pairs_s16(const int16_t *x, int n)
{
    int g, ng = n >> 2, i;
    for (g = 0; g < ng; ++g) {
        xs[2 * g] = pack16(x[4 * g], x[4 * g + 2]);
        xs[2 * g + 1] = pack16(x[4 * g + 1], x[4 * g + 3]);
    }
    if (n & 3) {
        int32_t v[4] = {0, 0, 0, 0};
        for (i = 0; i < (n & 3); ++i) {
            v[i] = x[4 * ng + i];
        }
        xs[2 * ng] = pack16(v[0], v[2]);
        xs[2 * ng + 1] = pack16(v[1], v[3]);
    }
}

#if FLAPINV_FC_ASM
/*
 * fc_body's 3-row passes in Thumb-2 assembly: gcc spills its pointers around the inner loop and
 * spends about 22 instructions per row outside it, this about 12 (7 of them rq_fast).
 * Arguments: r0 = job, r1 = first weight row, r2 = end of the input pairs; returns the weight
 * pointer after the last pass. Registers: r3-r5 accumulators; r6/r7 rows 2 and 3, then the
 * mult and shift pointers; r8 input pairs, then out; r9/r10 input pair, then multipliers with
 * r11; r11 weight word; r12 extended weights, then with lr the 64-bit product. Rows with
 * s <= 32 take the exact 64-bit requantization (out of line, subsection 1).
 */
struct fc_job {
    const int32_t *mult;  /* +0 */
    const int8_t *shift;  /* +4 */
    int32_t *out;         /* +8 */
    const int32_t *bias;  /* +12 */
    int32_t *out_end;     /* +16: out + 3 * passes */
    int32_t stride;       /* +20: bytes per weight row */
    const uint32_t *xs;   /* +24 */
};
const int8_t *flapinv_s8_fc3_set(struct fc_job *job, const int8_t *w, const uint32_t *xe);
const int8_t *flapinv_s8_fc3_add(struct fc_job *job, const int8_t *w, const uint32_t *xe);

__asm__(
    ".syntax unified\n"
    ".thumb\n"
    /* A = rq(A) with multiplier M, shift from [r7], post-increment; clobbers M, r12, lr */
    ".macro FLAPINV_RQ A, M\n"
    "    smull   r12, lr, \\A, \\M\n"
    "    ldrsb   \\M, [r7], #1\n"
    "    subs    \\M, \\M, #33\n"
    "    bmi     8f\n"
    "    asr     lr, lr, \\M\n"
    "    add     lr, lr, #1\n"
    "    ssat    \\A, #29, lr, asr #1\n"
    "9:\n"
    "  .subsection 1\n"
    /* s <= 32: exact 64-bit rq of the product lr:r12, saturated (rare, out of line) */
    "8:  push    {r1, r2}\n"
    "    add     \\M, \\M, #33\n"
    "    sub     r1, \\M, #1\n"
    "    movs    r2, #1\n"
    "    lsl     r2, r2, r1\n"
    "    adds    r12, r12, r2\n"
    "    adc     lr, lr, #0\n"
    "    rsb     r1, \\M, #32\n"
    "    lsl     r2, lr, r1\n"
    "    lsr     r12, r12, \\M\n"
    "    orr     r12, r12, r2\n"
    "    asr     lr, lr, \\M\n"
    "    cmp     lr, r12, asr #31\n"
    "    bne     7f\n"
    "    ssat    \\A, #29, r12\n"
    "    pop     {r1, r2}\n"
    "    b       9b\n"
    "7:  asr     lr, lr, #31\n"
    "    eor     \\A, lr, #0xF0000000\n"
    "    mvn     \\A, \\A\n"
    "    pop     {r1, r2}\n"
    "    b       9b\n"
    "  .subsection 0\n"
    ".endm\n"
    ".macro FLAPINV_FC3 add\n"
    "    push    {r4-r11, lr}\n"
    "1:  ldr     r12, [r0, #20]\n"
    "    add     r6, r1, r12\n"
    "    add     r7, r6, r12\n"
    "    ldr     r8, [r0, #24]\n"
    "    tst     r12, #4\n" /* odd number of words per row: enter at the second copy */
    "    ldr     r12, [r0, #12]\n"
    "    ldm     r12!, {r3, r4, r5}\n"
    "    str     r12, [r0, #12]\n"
    "    bne     3f\n"
    "2:\n"
    "    ldrd    r9, r10, [r8], #8\n"
    "    ldr     r11, [r1], #4\n"
    "    sxtb16  r12, r11\n"
    "    smlad   r3, r12, r9, r3\n"
    "    sxtb16  r12, r11, ror #8\n"
    "    smlad   r3, r12, r10, r3\n"
    "    ldr     r11, [r6], #4\n"
    "    sxtb16  r12, r11\n"
    "    smlad   r4, r12, r9, r4\n"
    "    sxtb16  r12, r11, ror #8\n"
    "    smlad   r4, r12, r10, r4\n"
    "    ldr     r11, [r7], #4\n"
    "    sxtb16  r12, r11\n"
    "    smlad   r5, r12, r9, r5\n"
    "    sxtb16  r12, r11, ror #8\n"
    "    smlad   r5, r12, r10, r5\n"
    "3:\n"
    "    ldrd    r9, r10, [r8], #8\n"
    "    ldr     r11, [r1], #4\n"
    "    sxtb16  r12, r11\n"
    "    smlad   r3, r12, r9, r3\n"
    "    sxtb16  r12, r11, ror #8\n"
    "    smlad   r3, r12, r10, r3\n"
    "    ldr     r11, [r6], #4\n"
    "    sxtb16  r12, r11\n"
    "    smlad   r4, r12, r9, r4\n"
    "    sxtb16  r12, r11, ror #8\n"
    "    smlad   r4, r12, r10, r4\n"
    "    ldr     r11, [r7], #4\n"
    "    sxtb16  r12, r11\n"
    "    smlad   r5, r12, r9, r5\n"
    "    sxtb16  r12, r11, ror #8\n"
    "    smlad   r5, r12, r10, r5\n"
    "    cmp     r8, r2\n"
    "    bne     2b\n"
    "    mov     r1, r7\n"
    "    ldm     r0, {r6, r7, r8}\n"
    "    ldm     r6!, {r9, r10, r11}\n"
    "    FLAPINV_RQ r3, r9\n"
    "    FLAPINV_RQ r4, r10\n"
    "    FLAPINV_RQ r5, r11\n"
    "  .if \\add\n"
    "    ldm     r8, {r9, r10, r11}\n"
    "    add     r3, r3, r9\n"
    "    add     r4, r4, r10\n"
    "    add     r5, r5, r11\n"
    "  .endif\n"
    "    stm     r8!, {r3, r4, r5}\n"
    "    stm     r0, {r6, r7, r8}\n"
    "    ldr     r12, [r0, #16]\n"
    "    cmp     r8, r12\n"
    "    bne     1b\n"
    "    mov     r0, r1\n"
    "    pop     {r4-r11, pc}\n"
    ".endm\n"
    ".pushsection .text.flapinv_s8_fc3_set,\"ax\",%progbits\n"
    ".align 2\n"
    ".global flapinv_s8_fc3_set\n"
    ".type flapinv_s8_fc3_set, %function\n"
    ".thumb_func\n"
    "flapinv_s8_fc3_set:\n"
    "    FLAPINV_FC3 0\n"
    ".size flapinv_s8_fc3_set, .-flapinv_s8_fc3_set\n"
    ".popsection\n"
    ".pushsection .text.flapinv_s8_fc3_add,\"ax\",%progbits\n"
    ".align 2\n"
    ".global flapinv_s8_fc3_add\n"
    ".type flapinv_s8_fc3_add, %function\n"
    ".thumb_func\n"
    "flapinv_s8_fc3_add:\n"
    "    FLAPINV_FC3 1\n"
    ".size flapinv_s8_fc3_add, .-flapinv_s8_fc3_add\n"
    ".popsection\n"
    ".purgem FLAPINV_RQ\n"
    ".purgem FLAPINV_FC3\n");
#endif

/* out[o] (+)= rq(bias[o] + sum_i w[o][i] * x[i]) with x in xs (pairs_*); 3 rows per pass.
 * Rows are contiguous, so the third row's pointer ends where the next pass starts. */
HOT_INLINE void fc_body(int n_in, const int8_t *w, const int32_t *bias, const int32_t *mult, const int8_t *shift,
                        int n_out, int32_t *out, int add)
{
    const int stride = FLAPINV_ROW(n_in);
    const uint32_t *xe = xs + (stride >> 1);
    int blocks = n_out / 3, rest = n_out - 3 * (n_out / 3);
#if FLAPINV_FC_ASM
    if (blocks > 0) {
        struct fc_job job;
        job.mult = mult;
        job.shift = shift;
        job.out = out;
        job.bias = bias;
        job.out_end = out + 3 * blocks;
        job.stride = stride;
        job.xs = xs;
        w = add ? flapinv_s8_fc3_add(&job, w, xe) : flapinv_s8_fc3_set(&job, w, xe);
        bias += 3 * blocks;
        mult += 3 * blocks;
        shift += 3 * blocks;
        out += 3 * blocks;
        blocks = 0;
    }
#endif
    while (blocks-- > 0) {
        const int8_t *p1 = w + stride, *p2 = p1 + stride;
        const uint32_t *xp = xs;
        int32_t a0 = bias[0], a1 = bias[1], a2 = bias[2];
        do {
            uint32_t x02 = xp[0], x13 = xp[1], v;
            xp += 2;
            v = load_w32(w);
            w += 4;
            a0 = dsp_smlad(dsp_sxtb16(v), x02, a0);
            a0 = dsp_smlad(dsp_sxtb16_ror8(v), x13, a0);
            v = load_w32(p1);
            p1 += 4;
            a1 = dsp_smlad(dsp_sxtb16(v), x02, a1);
            a1 = dsp_smlad(dsp_sxtb16_ror8(v), x13, a1);
            v = load_w32(p2);
            p2 += 4;
            a2 = dsp_smlad(dsp_sxtb16(v), x02, a2);
            a2 = dsp_smlad(dsp_sxtb16_ror8(v), x13, a2);
        } while (xp != xe);
        w = p2;
        a0 = rq_fast(a0, mult[0], shift[0]);
        a1 = rq_fast(a1, mult[1], shift[1]);
        a2 = rq_fast(a2, mult[2], shift[2]);
        out[0] = add ? out[0] + a0 : a0;
        out[1] = add ? out[1] + a1 : a1;
        out[2] = add ? out[2] + a2 : a2;
        bias += 3;
        mult += 3;
        shift += 3;
        out += 3;
    }
    while (rest-- > 0) {
        const uint32_t *xp = xs;
        int32_t a0 = *bias++;
        do {
            uint32_t v = load_w32(w);
            w += 4;
            a0 = dsp_smlad(dsp_sxtb16(v), xp[0], a0);
            a0 = dsp_smlad(dsp_sxtb16_ror8(v), xp[1], a0);
            xp += 2;
        } while (xp != xe);
        a0 = rq_fast(a0, *mult++, *shift++);
        *out = add ? *out + a0 : a0;
        ++out;
    }
}

static void fc_set(int n_in, const int8_t *w, const int32_t *bias, const int32_t *mult, const int8_t *shift,
                   int n_out, int32_t *out)
{
    fc_body(n_in, w, bias, mult, shift, n_out, out, 0);
}

static void fc_add(int n_in, const int8_t *w, const int32_t *bias, const int32_t *mult, const int8_t *shift,
                   int n_out, int32_t *out)
{
    fc_body(n_in, w, bias, mult, shift, n_out, out, 1);
}

#define FC(name, n_in, n_out, out) \
    fc_set(n_in, flapinv_s8_##name##_w, flapinv_s8_##name##_b, flapinv_s8_##name##_m, flapinv_s8_##name##_s, n_out, out)
#define FC_ADD(name, n_in, n_out, out) \
    fc_add(n_in, flapinv_s8_##name##_w, flapinv_s8_##name##_b, flapinv_s8_##name##_m, flapinv_s8_##name##_s, n_out, out)

/* golden.gru_gates. Its final clamp to +-32767 is a no-op, left out: with z in [0, 32767],
 * q15mul(z, h - nn) lies between 0 and h - nn, so the update lies between nn and h, and both
 * are within +-32767 (tanh table values, and states made here or by the tanh table). */
static void gru_gates(const int32_t *gxv, const int32_t *ghv, int16_t *h, int n)
{
    int j;
    for (j = 0; j < n; ++j) {
        int32_t r = lut(flapinv_s8_sigmoid_table, dsp_ssat(gxv[j] + ghv[j], 16));
        int32_t z = lut(flapinv_s8_sigmoid_table, dsp_ssat(gxv[n + j] + ghv[n + j], 16));
        int32_t hn = dsp_ssat(ghv[2 * n + j], 16);
        int32_t nn = lut(flapinv_s8_tanh_table, dsp_ssat(gxv[2 * n + j] + q15mul(r, hn), 16));
        h[j] = (int16_t)(nn + q15mul(z, h[j] - nn));
    }
}

static void quantize_input_fast(const float *window)
{
    int i;
    for (i = 0; i < H * F; ++i) {
        int c = i % F;
        float v = window[i] * flapinv_s8_in_mul[c];
        int32_t q;
        v = v + flapinv_s8_in_add[c];
        v = v + 0.5f;
        if (!(v >= -(float)FLAPINV_QMAX_X)) {
            v = -(float)FLAPINV_QMAX_X;
        }
        if (v > (float)FLAPINV_QMAX_X) {
            v = (float)FLAPINV_QMAX_X;
        }
        q = (int32_t)v; /* truncation; floor below for the negative non-integers */
        xq[i] = (int16_t)((float)q > v ? q - 1 : q);
    }
}

#if FLAPINV_HAS_ASL
/* floor(sqrt(n)) for n < 2^31: the float square root is within 0.01 of the true root (n is
 * rounded by at most 2^-24 relative, the root by half an ulp), so one step each way makes it exact. */
static int32_t isqrt_fast(uint32_t n)
{
    uint32_t m = (uint32_t)sqrtf((float)n);
    if (m * m > n) {
        m -= 1;
    } else if ((m + 1) * (m + 1) <= n) {
        m += 1;
    }
    return (int32_t)m;
}

/* golden.asl for channel c. */
static void asl_channel(int c)
{
    const int nf = FLAPINV_NF, np = FLAPINV_P;
    int t, k, o;
    int32_t v[4] = {0, 0, 0, 0};
    for (t = 0; t + 4 <= H; t += 4) {
        xs[t >> 1] = pack16(xq[t * F + c], xq[(t + 2) * F + c]);
        xs[(t >> 1) + 1] = pack16(xq[(t + 1) * F + c], xq[(t + 3) * F + c]);
    }
    for (k = 0; t + k < H; ++k) {
        v[k] = xq[(t + k) * F + c];
    }
    if (H & 3) {
        xs[t >> 1] = pack16(v[0], v[2]);
        xs[(t >> 1) + 1] = pack16(v[1], v[3]);
    }
    FC(dft, H, 2 * nf, tmp);
    for (k = 0; k < 2 * nf; ++k) {
        spec[k] = (int16_t)sat16s(tmp[k]);
    }
    for (k = 0; k < nf; ++k) {
        int32_t re = spec[k], im = spec[nf + k];
        int32_t mag = isqrt_fast((uint32_t)(re * re + im * im));
        int32_t cs = 32767, sn = 0;
        if (mag > 0) {
            cs = sat16s(div_round(re * 32768, mag));
            sn = sat16s(div_round(im * 32768, mag));
        }
        mag_k[k] = mag;
        cs_k[k] = pack16(cs, sn);
    }
    for (o = 0; o < np; ++o) {
        if (!FLAPINV_PROJ_PER_BIN_W && !FLAPINV_PROJ_PER_BIN_B && flapinv_s8_proj_s_mag[o] > 32 &&
            flapinv_s8_proj_s_cs[o] > 32) {
            /* shared projection: the row's constants stay in registers over the bins */
            const int32_t wm = flapinv_s8_proj_w_mag[o], mm = flapinv_s8_proj_m_mag[o];
            const int32_t km = flapinv_s8_proj_s_mag[o] - 33, mc = flapinv_s8_proj_m_cs[o];
            const int32_t kc = flapinv_s8_proj_s_cs[o] - 33, bz = flapinv_s8_proj_b[o];
            const uint32_t wcs = pack16(flapinv_s8_proj_w_cs[2 * o], flapinv_s8_proj_w_cs[2 * o + 1]);
            int16_t *hp = hidden + o;
            for (k = 0; k < nf; ++k, hp += np) {
                int32_t pm = (int32_t)(((int64_t)(wm * mag_k[k]) * mm) >> 32);
                int32_t pc = (int32_t)(((int64_t)dsp_smuad(wcs, cs_k[k]) * mc) >> 32);
                pm = dsp_ssat(((pm >> km) + 1) >> 1, 29);
                pc = dsp_ssat(((pc >> kc) + 1) >> 1, 29);
                *hp = (int16_t)relu_proj(pm + pc + bz);
            }
            continue;
        }
        for (k = 0; k < nf; ++k) {
            int i = (FLAPINV_PROJ_PER_BIN_W ? k : 0) * np + o;
            int32_t pm = rq_fast(flapinv_s8_proj_w_mag[i] * mag_k[k], flapinv_s8_proj_m_mag[i],
                                 flapinv_s8_proj_s_mag[i]);
            int32_t acc = dsp_smuad(pack16(flapinv_s8_proj_w_cs[2 * i], flapinv_s8_proj_w_cs[2 * i + 1]), cs_k[k]);
            int32_t pc = rq_fast(acc, flapinv_s8_proj_m_cs[i], flapinv_s8_proj_s_cs[i]);
            int32_t val = pm + pc + flapinv_s8_proj_b[(FLAPINV_PROJ_PER_BIN_B ? k : 0) * np + o];
            hidden[k * np + o] = (int16_t)relu_proj(val);
        }
    }
    pairs_s16(hidden, nf * np);
    FC(gate, nf * np, nf, tmp);
    for (k = 0; k < nf; ++k) {
        int32_t z = dsp_ssat(tmp[k], 16);
        int32_t w;
        if (FLAPINV_ASL_GATE) {
            z = q15mul(z, lut(flapinv_s8_sigmoid_table, z));
        }
        w = lut(flapinv_s8_sigmoid_table, z);
        y_spec[k] = (int16_t)q15mul(spec[k], w);
        y_spec[nf + k] = (int16_t)q15mul(spec[nf + k], w);
    }
    pairs_s16(y_spec, 2 * nf);
    FC(idft, 2 * nf, H, tmp);
    for (t = 0; t < H; ++t) {
        int32_t acc = tmp[t];
        if (FLAPINV_ASL_SKIP) {
            int32_t x = xq[t * F + c];
            acc += FLAPINV_SKIP_SHIFT > 32 ? rq_fast(x, FLAPINV_SKIP_MULT, FLAPINV_SKIP_SHIFT)
                                           : rq_wide_inline(x, FLAPINV_SKIP_MULT, FLAPINV_SKIP_SHIFT);
        }
        a_buf[t * F + c] = (int16_t)sat16s(acc);
    }
}
#endif

/* golden.attention: context ctx from the Q0.15 decoder state h_dec. */
static void attend(void)
{
    int t, a, j;
    int32_t m = INT32_MIN, total = 0;
    int64_t inv;
    pairs_s16(h_dec, D);
    FC(query, D, D, q_buf);
    for (t = 0; t < H; ++t) {
        int32_t s = 0;
#if CACHE_KEYS
        const int32_t *kt = keys + t * D;
#else
        const int32_t *kt = kq;
        pairs_s16(enc + t * HE, HE);
        FC(key, HE, D, kq);
#endif
        for (a = 0; a < D; ++a) {
            s += flapinv_s8_att_v[a] * lut(flapinv_s8_tanh_table, dsp_ssat(kt[a] + q_buf[a], 16));
        }
        score[t] = s;
        if (s > m) {
            m = s;
        }
    }
    for (t = 0; t < H; ++t) {
        int32_t xsft = rq_fast(score[t] - m, FLAPINV_SOFTMAX_MULT, FLAPINV_SOFTMAX_SHIFT);
        score[t] = exp_lut(xsft < -65536 ? -65536 : xsft);
        total += score[t];
    }
    inv = (((int64_t)1 << 51) + total / 2) / total;
    for (t = 0; t < H; ++t) {
        score[t] = (int32_t)(((int64_t)score[t] * inv + ((int64_t)1 << 35)) >> 36); /* alpha, Q0.15 */
    }
    /* sum_t alpha_t enc_tj, exact in int32 (sum_t alpha_t <= 2^15 + H / 2, |enc| <= 32767) */
    for (j = 0; j + 2 <= HE; j += 2) {
        const int16_t *e = enc + j;
        int32_t c0 = 0, c1 = 0;
        for (t = 0; t < H; ++t, e += HE) {
            c0 += score[t] * e[0];
            c1 += score[t] * e[1];
        }
        ctx[j] = (int16_t)sat16s(rq_fast(c0, FLAPINV_CTX_MULT, FLAPINV_CTX_SHIFT));
        ctx[j + 1] = (int16_t)sat16s(rq_fast(c1, FLAPINV_CTX_MULT, FLAPINV_CTX_SHIFT));
    }
    for (; j < HE; ++j) {
        const int16_t *e = enc + j;
        int32_t c0 = 0;
        for (t = 0; t < H; ++t, e += HE) {
            c0 += score[t] * e[0];
        }
        ctx[j] = (int16_t)sat16s(rq_fast(c0, FLAPINV_CTX_MULT, FLAPINV_CTX_SHIFT));
    }
}

int flapinv_infer_s8_fast(const float *window, float *out)
{
    int t, j, step;
    quantize_input_fast(window);
#if FLAPINV_HAS_ASL
    for (t = 0; t < F; ++t) {
        asl_channel(t);
    }
#endif
    for (j = 0; j < HE; ++j) {
        h_enc[j] = 0;
    }
    for (t = 0; t < H; ++t) {
        pairs_s16(A_IN + t * F, F);
        FC(res, F, HE, res_t);
        FC(emb, F, FLAPINV_E, tmp);
        for (j = 0; j < FLAPINV_E; ++j) {
            e_buf[j] = (int16_t)relu16(tmp[j]);
        }
        pairs_s16(e_buf, FLAPINV_E);
        FC(enc_ih, FLAPINV_E, 3 * HE, gx);
        pairs_s16(h_enc, HE);
        FC(enc_hh, HE, 3 * HE, gh);
        gru_gates(gx, gh, h_enc, HE);
        for (j = 0; j < HE; ++j) {
            int32_t v = rq_fast(h_enc[j], FLAPINV_ENC_H_MULT, FLAPINV_ENC_H_SHIFT) + res_t[j];
            enc[t * HE + j] = (int16_t)relu16(v);
        }
    }
#if CACHE_KEYS
    for (t = 0; t < H; ++t) {
        pairs_s16(enc + t * HE, HE);
        FC(key, HE, D, keys + t * D);
    }
#endif
    pairs_s16(h_enc, HE);
    FC(h0, HE, D, tmp);
    for (j = 0; j < D; ++j) {
        h_dec[j] = (int16_t)lut(flapinv_s8_tanh_table, dsp_ssat(tmp[j], 16));
    }
    pairs_s16(A_IN + (H - 1) * F, F);
    FC(y0, F, FLAPINV_O, tmp);
    for (j = 0; j < FLAPINV_O; ++j) {
        y_buf[j] = (int16_t)sat16s(tmp[j]);
    }
    for (step = 0; step < FLAPINV_T; ++step) {
        pairs_s16(y_buf, FLAPINV_O);
        FC(demb, FLAPINV_O, FLAPINV_DE, tmp);
        for (j = 0; j < FLAPINV_DE; ++j) {
            ed[j] = (int16_t)sat16s(tmp[j]);
        }
        attend();
        /* the three output partials are summed in another order than the reference (exact) */
        pairs_s16(ed, FLAPINV_DE);
        FC(dec_ih_e, FLAPINV_DE, 3 * D, gx);
        FC(out_e, FLAPINV_DE, FLAPINV_O, y_acc);
        pairs_s16(ctx, HE);
        FC_ADD(dec_ih_c, HE, 3 * D, gx);
        FC_ADD(out_c, HE, FLAPINV_O, y_acc);
        pairs_s16(h_dec, D);
        FC(dec_hh, D, 3 * D, gh);
        gru_gates(gx, gh, h_dec, D);
        pairs_s16(h_dec, D);
        FC_ADD(out_h, D, FLAPINV_O, y_acc);
        for (j = 0; j < FLAPINV_O; ++j) {
            float val;
            y_buf[j] = (int16_t)sat16s(y_acc[j]);
            val = (float)y_buf[j] * flapinv_s8_out_mul[j];
            out[step * FLAPINV_O + j] = val + flapinv_s8_out_add[j];
        }
    }
    return 0;
}

#endif /* FLAPINV_HAS_INT8 && FLAPINV_S8_FAST */
