/*
 * Streaming input of the kernel: raw samples in, the model's window out (see flapinv.h).
 *
 * Without decimation (FLAPINV_DECIMATE == 1) the ring keeps the latest FLAPINV_H raw samples.
 * With decimation every raw sample enters a history of the latest FLAPINV_TAPS samples once;
 * every FLAPINV_DECIMATE-th sample (once the history is full) one anti-aliased output is
 * computed from that history and stored in a ring of the latest FLAPINV_H outputs, so an
 * inference touches only the decimated window. flapinv_frontend_window() is the same filter
 * applied to a whole raw window; both sum the products oldest sample first, so a window
 * streamed sample by sample equals the batch result bit for bit. With FLAPINV_REMOVE_MEAN both
 * end by subtracting each channel's window mean (flapinv_remove_window_mean).
 */
#include <stdint.h>
#include <string.h>

#include "flapinv.h"

/* 1 if v is NaN or +-Inf (all exponent bits set), tested on the bits so that no floating-point
 * flag (-ffast-math, -ffinite-math-only) can optimize the test away. */
static int not_finite(float v)
{
    uint32_t bits;
    memcpy(&bits, &v, sizeof(bits));
    return (bits & 0x7F800000u) == 0x7F800000u;
}

int flapinv_check_window(const float *window)
{
    int t, c, status = FLAPINV_OK;
    for (t = 0; t < FLAPINV_H; ++t) {
        for (c = 0; c < FLAPINV_F; ++c) {
            float v = window[t * FLAPINV_F + c];
            if (not_finite(v)) {
                return FLAPINV_ERR_NONFINITE;
            }
            if (v < flapinv_in_lo[c] || v > flapinv_in_hi[c]) {
                status = FLAPINV_ERR_RANGE;
            }
        }
    }
    return status;
}

static float ring[FLAPINV_H * FLAPINV_F]; /* model-rate samples, oldest at ring_next once full */
static int ring_next;
static int ring_count;

#if FLAPINV_DECIMATE > 1
static float history[FLAPINV_TAPS * FLAPINV_F]; /* latest raw samples, oldest at hist_next once full */
static int hist_next;
static int hist_count;
static int phase; /* raw samples since the last decimated output */

/* One FIR output per channel from `taps` raw rows; row(m) gives the m-th oldest row. */
static void fir_output(const float *rows, int first, int step, int wrap, float *out)
{
    int c, m;
    for (c = 0; c < FLAPINV_F; ++c) {
        float acc = 0.0f;
        int r = first;
        for (m = 0; m < FLAPINV_TAPS; ++m) {
            acc += flapinv_fir[m] * rows[r * FLAPINV_F + c];
            r += step;
            if (wrap && r >= FLAPINV_TAPS) {
                r -= FLAPINV_TAPS;
            }
        }
        out[c] = acc;
    }
}
#endif

static void store(const float *sample)
{
    memcpy(&ring[ring_next * FLAPINV_F], sample, sizeof(float) * FLAPINV_F);
    ring_next = (ring_next + 1) % FLAPINV_H;
    if (ring_count < FLAPINV_H) {
        ++ring_count;
    }
}

void flapinv_ring_reset(void)
{
    ring_next = 0;
    ring_count = 0;
#if FLAPINV_DECIMATE > 1
    hist_next = 0;
    hist_count = 0;
    phase = 0;
#endif
}

int flapinv_ring_push(const float *sample)
{
#if FLAPINV_DECIMATE > 1
    float out[FLAPINV_F];
    memcpy(&history[hist_next * FLAPINV_F], sample, sizeof(float) * FLAPINV_F);
    hist_next = (hist_next + 1) % FLAPINV_TAPS;
    if (hist_count < FLAPINV_TAPS) {
        if (++hist_count < FLAPINV_TAPS) {
            return 0;
        }
        phase = 0;
    } else if (++phase < FLAPINV_DECIMATE) {
        return 0;
    } else {
        phase = 0;
    }
    fir_output(history, hist_next, 1, 1, out);
    store(out);
    return 1;
#else
    store(sample);
    return 1;
#endif
}

int flapinv_ring_count(void)
{
    return ring_count;
}

void flapinv_remove_window_mean(float *window)
{
    int t, c;
    for (c = 0; c < FLAPINV_F; ++c) {
        float acc = 0.0f, mean;
        for (t = 0; t < FLAPINV_H; ++t) {
            acc += window[t * FLAPINV_F + c];
        }
        mean = acc / (float)FLAPINV_H;
        for (t = 0; t < FLAPINV_H; ++t) {
            window[t * FLAPINV_F + c] -= mean;
        }
    }
}

int flapinv_ring_window(float *window)
{
    int i;
    if (ring_count < FLAPINV_H) {
        return -1;
    }
    for (i = 0; i < FLAPINV_H; ++i) {
        /* oldest sample sits at ring_next; newest at ring_next - 1 */
        int age = FLAPINV_REVERSE_INPUT ? (FLAPINV_H - 1 - i) : i;
        int slot = (ring_next + age) % FLAPINV_H;
        memcpy(&window[i * FLAPINV_F], &ring[slot * FLAPINV_F], sizeof(float) * FLAPINV_F);
    }
#if FLAPINV_REMOVE_MEAN
    flapinv_remove_window_mean(window);
#endif
    return 0;
}

void flapinv_frontend_window(const float *raw_window, float *window)
{
#if FLAPINV_DECIMATE > 1
    int k;
    for (k = 0; k < FLAPINV_H; ++k) {
        const int lo = k * FLAPINV_DECIMATE; /* rows lo .. lo + TAPS - 1 of the raw window */
        if (FLAPINV_REVERSE_INPUT) {
            fir_output(raw_window, lo + FLAPINV_TAPS - 1, -1, 0, &window[k * FLAPINV_F]);
        } else {
            fir_output(raw_window, lo, 1, 0, &window[k * FLAPINV_F]);
        }
    }
#if FLAPINV_REMOVE_MEAN
    flapinv_remove_window_mean(window);
#endif
#else
    memcpy(window, raw_window, sizeof(float) * FLAPINV_H * FLAPINV_F);
#endif
}
