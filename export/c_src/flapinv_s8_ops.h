/*
 * Integer helpers shared by the two int8 paths, the compile-time choice between them, and the
 * Arm DSP-extension operations the optimized path is written with.
 *
 * Path: FLAPINV_S8_FAST = 0 runs the portable reference kernels of flapinv_s8.c, 1 the
 * optimized kernels of flapinv_s8_fast.c; both are bit-identical to export/golden.py. The
 * default is 1 where the compiler targets the DSP extension (__ARM_FEATURE_DSP: Cortex-M4/M7,
 * M33, M55...) and 0 elsewhere; -DFLAPINV_S8_FAST=0 or =1 forces either. Without the DSP
 * extension (a host, a Cortex-M0/M3) the fast path runs on portable C emulations of SMLAD,
 * SXTB16 and SSAT with the same data layout, so host tests exercise the code that runs on the MCU.
 */
#ifndef FLAPINV_S8_OPS_H_
#define FLAPINV_S8_OPS_H_

#include <math.h>
#include <stdint.h>
#include <string.h>

#include "flapinv.h"

#ifndef FLAPINV_S8_FAST
#if defined(__ARM_FEATURE_DSP) && __ARM_FEATURE_DSP
#define FLAPINV_S8_FAST 1
#else
#define FLAPINV_S8_FAST 0
#endif
#endif

/* Native DSP instructions (ACLE intrinsics, little-endian), and the Thumb-2 assembly FC passes. */
#if defined(__ARM_FEATURE_DSP) && __ARM_FEATURE_DSP && defined(__GNUC__) && !defined(__ARM_BIG_ENDIAN)
#define FLAPINV_DSP_NATIVE 1
#include <arm_acle.h>
#else
#define FLAPINV_DSP_NATIVE 0
#endif
#if FLAPINV_DSP_NATIVE && defined(__thumb2__)
#define FLAPINV_FC_ASM 1
#else
#define FLAPINV_FC_ASM 0
#endif

/* Out-of-line hint for the reference's FC loops: inlined into the large driver function, gcc's
 * register allocation spills inside their inner loops (about 20 % more instructions). */
#if defined(__GNUC__)
#define FLAPINV_NOINLINE __attribute__((noinline))
#else
#define FLAPINV_NOINLINE
#endif

/* Weight rows of the int8 FC layers are padded with zeros to a multiple of 4 (one 32-bit word). */
#define FLAPINV_ROW(n) (((n) + 3) & ~3)
#define FLAPINV_RQ_MAX ((1L << 28) - 1)
#define FLAPINV_RQ_MIN (-(1L << 28))

#if FLAPINV_HAS_INT8

int flapinv_infer_s8_fast(const float *window, float *out);

/* floor(v / 2^s) for any sign (a plain >> of a negative value is implementation-defined). */
static inline int64_t floor_shift(int64_t v, int s)
{
    return v >= 0 ? (v >> s) : -(((-v) - 1) >> s) - 1;
}

/* Requantization: floor((acc * m + 2^(s-1)) / 2^s), saturated to [-2^28, 2^28 - 1] (SSAT #29). */
static inline int32_t rq(int32_t acc, int32_t mult, int shift)
{
    int64_t v = floor_shift((int64_t)acc * mult + ((int64_t)1 << (shift - 1)), shift);
    if (v > FLAPINV_RQ_MAX) {
        v = FLAPINV_RQ_MAX;
    }
    if (v < FLAPINV_RQ_MIN) {
        v = FLAPINV_RQ_MIN;
    }
    return (int32_t)v;
}

static inline int32_t sat(int32_t v, int32_t lo, int32_t hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* sigmoid/tanh of a Q3.12 value from a Q0.15 table with one entry every 2^FLAPINV_LUT_SHIFT
 * (flapinv_model.h: int8_model.LUT_SHIFT), with linear interpolation. */
static inline int32_t lut(const int16_t *table, int32_t x)
{
    int32_t u = x + 32768;
    int32_t idx = u >> FLAPINV_LUT_SHIFT;
    int32_t frac = u & ((1 << FLAPINV_LUT_SHIFT) - 1);
    int32_t lo = table[idx];
    return lo + (((table[idx + 1] - lo) * frac + (1 << (FLAPINV_LUT_SHIFT - 1))) >> FLAPINV_LUT_SHIFT);
}

/* exp of a Q.12 value in [-16, 0] -> Q0.20. */
static inline int32_t exp_lut(int32_t xs)
{
    int32_t u = -xs;
    int32_t idx = u >> 8;
    int32_t lo;
    if (idx >= 256) {
        return flapinv_s8_exp_table[256];
    }
    lo = flapinv_s8_exp_table[idx];
    return lo - (((lo - flapinv_s8_exp_table[idx + 1]) * (u & 255) + 128) >> 8);
}

/* floor(sqrt(n)). */
static inline uint32_t isqrt(uint32_t n)
{
    uint32_t root = 0, bit = (uint32_t)1 << 30;
    while (bit > n) {
        bit >>= 2;
    }
    while (bit) {
        if (n >= root + bit) {
            n -= root + bit;
            root = (root >> 1) + bit;
        } else {
            root >>= 1;
        }
        bit >>= 2;
    }
    return root;
}

/* n / d rounded half away from zero, d > 0. */
static inline int32_t div_round(int32_t n, int32_t d)
{
    int32_t q = ((n < 0 ? -n : n) + d / 2) / d;
    return n < 0 ? -q : q;
}

/* Raw forces -> int16 model input, |x| <= FLAPINV_QMAX_X (float32 steps in the golden model's
 * order; -ffp-contract=off). */
static inline void quantize_input(const float *window, int16_t *xq)
{
    int t, c;
    for (t = 0; t < FLAPINV_H; ++t) {
        for (c = 0; c < FLAPINV_F; ++c) {
            float v = window[t * FLAPINV_F + c] * flapinv_s8_in_mul[c];
            v = v + flapinv_s8_in_add[c];
            v = v + 0.5f;
            if (!(v >= -(float)FLAPINV_QMAX_X)) {
                v = -(float)FLAPINV_QMAX_X;
            }
            if (v > (float)FLAPINV_QMAX_X) {
                v = (float)FLAPINV_QMAX_X;
            }
            xq[t * FLAPINV_F + c] = (int16_t)floorf(v);
        }
    }
}

/*
 * DSP operations on 32-bit words holding two signed 16-bit halves (low half first):
 * sxtb16(w) = (b0, b2) and sxtb16_ror8(w) = (b1, b3) sign-extend bytes of w = b0 | b1 << 8 |
 * b2 << 16 | b3 << 24; smlad(a, b, acc) = acc + a.lo * b.lo + a.hi * b.hi, smuad(a, b) the same
 * without acc; ssat(v, n) clamps to
 * [-2^(n-1), 2^(n-1) - 1]; load_w32 reads 4 weight bytes as such a word. Accumulators never
 * overflow (int8_model proves every sum fits int32), so the emulations are exact.
 */
#if FLAPINV_DSP_NATIVE
#define dsp_sxtb16(w) ((uint32_t)__sxtb16(w))
#define dsp_smlad(a, b, acc) __smlad((a), (b), (acc))
#define dsp_smuad(a, b) __smuad((a), (b))
#define dsp_ssat(v, n) __ssat((v), (n))
static inline uint32_t dsp_sxtb16_ror8(uint32_t w)
{
    uint32_t r;
    __asm__("sxtb16 %0, %1, ror #8" : "=r"(r) : "r"(w));
    return r;
}
static inline uint32_t load_w32(const int8_t *p)
{
    uint32_t w;
    memcpy(&w, p, 4);
    return w;
}
#else
static inline int32_t dsp_half(uint32_t w, int hi)
{
    return (int32_t)((hi ? w >> 16 : w) & 0xFFFFu) - ((hi ? w >> 16 : w) & 0x8000u ? 0x10000 : 0);
}
static inline uint32_t dsp_byte16(uint32_t b)
{
    return (b & 0x80u) ? (b | 0xFF00u) : b;
}
static inline uint32_t dsp_sxtb16(uint32_t w)
{
    return dsp_byte16(w & 0xFFu) | (dsp_byte16((w >> 16) & 0xFFu) << 16);
}
static inline uint32_t dsp_sxtb16_ror8(uint32_t w)
{
    return dsp_sxtb16((w >> 8) | (w << 24));
}
static inline int32_t dsp_smlad(uint32_t a, uint32_t b, int32_t acc)
{
    return acc + dsp_half(a, 0) * dsp_half(b, 0) + dsp_half(a, 1) * dsp_half(b, 1);
}
static inline int32_t dsp_smuad(uint32_t a, uint32_t b)
{
    return dsp_smlad(a, b, 0);
}
static inline int32_t dsp_ssat(int32_t v, int n)
{
    int32_t hi = (int32_t)(((uint32_t)1 << (n - 1)) - 1u);
    return v > hi ? hi : (v < -hi - 1 ? -hi - 1 : v);
}
static inline uint32_t load_w32(const int8_t *p)
{
    return (uint32_t)(uint8_t)p[0] | ((uint32_t)(uint8_t)p[1] << 8) | ((uint32_t)(uint8_t)p[2] << 16) |
           ((uint32_t)(uint8_t)p[3] << 24);
}
#endif

/* Two signed 16-bit values as one word (low half first). */
static inline uint32_t pack16(int32_t lo, int32_t hi)
{
    return ((uint32_t)lo & 0xFFFFu) | (((uint32_t)hi & 0xFFFFu) << 16);
}

#endif /* FLAPINV_HAS_INT8 */

#endif /* FLAPINV_S8_OPS_H_ */
