/*
 * The C backend's result cache: model outputs by the exact bytes of their raw input window.
 *
 * The 50 Hz loop asks for the same float32 windows again and again (a steady wingbeat gives
 * bit-identical windows), and the kernel is deterministic, so a hit returns exactly what a run
 * would. An entry is found by the window's 64-bit key (the caller's, flapinv_row_keys) in a set
 * of WAYS entries and confirmed by comparing the whole window; a set's entries are replaced
 * oldest first. Windows new to the cache (each distinct one once per call) run together through
 * flapinv_batch_f32_lanes. The caller owns all memory (flapinv_cache below); not reentrant.
 */
#include <stdint.h>
#include <string.h>

#include "flapinv.h"

#define WAYS 4
#define WINDOW (FLAPINV_RAW_H * FLAPINV_F)
#define OUT (FLAPINV_T * FLAPINV_O)

void flapinv_batch_f32_lanes(const float *raw, long n, float *out, int *status);

/* sets x WAYS entries: key, filled flag, window (forward time), output and status; next[set]:
 * the way the set replaces next; counts: hits, misses. */
typedef struct {
    long sets; /* a power of two */
    uint64_t *keys;
    uint8_t *filled;
    float *windows;
    float *outputs;
    int *status;
    uint8_t *next;
    int64_t *counts;
} flapinv_cache;

static long set_of(const flapinv_cache *c, uint64_t key)
{
    return (long)((key * 0x9E3779B97F4A7C15ull) >> 32) & (c->sets - 1); /* Fibonacci hashing */
}

/* The entry holding `window` (with `key`), or -1. */
static long find(const flapinv_cache *c, const float *window, uint64_t key)
{
    const long base = set_of(c, key) * WAYS;
    int w;
    for (w = 0; w < WAYS; ++w) {
        const long e = base + w;
        if (c->filled[e] && c->keys[e] == key && memcmp(c->windows + e * WINDOW, window, sizeof(float) * WINDOW) == 0) {
            return e;
        }
    }
    return -1;
}

/* windows [n][RAW_H][F] in forward time, keys [n] -> out [n][T * O], status [n] (as
 * flapinv_infer_f32 returns it; out meaningful only for 0). Work space for n windows: scratch
 * (the new windows in model order: newest row first with FLAPINV_REVERSE_INPUT), todo (their
 * indices), result and codes (their outputs and status). */
void flapinv_cached_f32(flapinv_cache *c, const float *windows, const uint64_t *keys, float *out, int *status,
                        float *scratch, long *todo, float *result, int *codes, long n)
{
    long i, j, m = 0;
    for (i = 0; i < n; ++i) {
        const float *x = windows + i * WINDOW;
        long e = find(c, x, keys[i]);
        if (e >= 0) {
            ++c->counts[0];
            status[i] = c->status[e];
            memcpy(out + i * OUT, c->outputs + e * OUT, sizeof(float) * OUT);
            continue;
        }
        for (j = 0; j < m; ++j) { /* a repeat of a window new in this call: answered by its run */
            const long k = todo[j];
            if (keys[k] == keys[i] && memcmp(windows + k * WINDOW, x, sizeof(float) * WINDOW) == 0) {
                break;
            }
        }
        if (j < m) {
            ++c->counts[0];
            status[i] = -1 - (int)j; /* filled in below */
            continue;
        }
        ++c->counts[1];
        status[i] = -1 - (int)m;
        if (FLAPINV_REVERSE_INPUT) {
            long t;
            for (t = 0; t < FLAPINV_RAW_H; ++t) {
                memcpy(scratch + m * WINDOW + t * FLAPINV_F, x + (FLAPINV_RAW_H - 1 - t) * FLAPINV_F,
                       sizeof(float) * FLAPINV_F);
            }
        } else {
            memcpy(scratch + m * WINDOW, x, sizeof(float) * WINDOW);
        }
        todo[m++] = i;
    }
    if (m == 0) {
        return;
    }
    flapinv_batch_f32_lanes(scratch, m, result, codes);
    for (j = 0; j < m; ++j) {
        const long k = todo[j], set = set_of(c, keys[k]), e = set * WAYS + c->next[set];
        c->next[set] = (uint8_t)((c->next[set] + 1) % WAYS);
        c->keys[e] = keys[k];
        c->filled[e] = 1;
        c->status[e] = codes[j];
        memcpy(c->windows + e * WINDOW, windows + k * WINDOW, sizeof(float) * WINDOW);
        memcpy(c->outputs + e * OUT, result + j * OUT, sizeof(float) * OUT);
    }
    for (i = 0; i < n; ++i) {
        if (status[i] < 0) {
            j = -1 - status[i];
            status[i] = codes[j];
            memcpy(out + i * OUT, result + j * OUT, sizeof(float) * OUT);
        }
    }
}
