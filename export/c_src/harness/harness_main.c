/*
 * Test harness (not part of the exported artifacts): runs N raw windows through one path.
 * usage: harness f32|s8|ring IN.bin OUT.bin N
 * IN.bin: N * FLAPINV_RAW_H * FLAPINV_F float32 raw windows in model order;
 * OUT.bin: N * FLAPINV_T * FLAPINV_O float32.
 * f32 and s8 apply the batch front end (flapinv_frontend_window) and infer. "ring" streams
 * each window's raw samples through the ring (oldest first), checks that the streamed model
 * window equals the batch front end's bit for bit, and runs f32 on it. A window the kernel
 * refuses (NaN/Inf, outside the calibrated range) writes the last good output again.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "flapinv.h"

#define RAW (FLAPINV_RAW_H * FLAPINV_F)
#define WIN (FLAPINV_H * FLAPINV_F)
#define OUTN (FLAPINV_T * FLAPINV_O)

static float raw_window[RAW];
static float window[WIN];
static float ring_window[WIN];
static float result[OUTN];

static int run_ring(const float *raw, float *out)
{
    int i;
    flapinv_ring_reset();
    for (i = 0; i < FLAPINV_RAW_H; ++i) {
        int row = FLAPINV_REVERSE_INPUT ? FLAPINV_RAW_H - 1 - i : i;
        flapinv_ring_push(raw + row * FLAPINV_F);
    }
    flapinv_frontend_window(raw, window);
    if (flapinv_ring_window(ring_window) != 0 || memcmp(ring_window, window, sizeof(ring_window)) != 0) {
        return -1;
    }
    return flapinv_infer_f32(ring_window, out);
}

int main(int argc, char **argv)
{
    FILE *in, *out;
    long n, k;
    int rc = 0;
    if (argc != 5) {
        fprintf(stderr, "usage: %s f32|s8|ring IN.bin OUT.bin N\n", argv[0]);
        return 2;
    }
    n = strtol(argv[4], 0, 10);
    in = fopen(argv[2], "rb");
    out = fopen(argv[3], "wb");
    if (!in || !out) {
        fprintf(stderr, "cannot open files\n");
        return 2;
    }
    for (k = 0; k < n && rc == 0; ++k) {
        if (fread(raw_window, sizeof(float), RAW, in) != RAW) {
            rc = 3;
            break;
        }
        if (strcmp(argv[1], "ring") == 0) {
            rc = run_ring(raw_window, result);
        } else {
            flapinv_frontend_window(raw_window, window);
            if (strcmp(argv[1], "f32") == 0) {
                rc = flapinv_infer_f32(window, result);
#if FLAPINV_HAS_INT8
            } else if (strcmp(argv[1], "s8") == 0) {
                rc = flapinv_infer_s8(window, result);
#endif
            } else {
                rc = 2;
            }
        }
        if (rc == FLAPINV_ERR_NONFINITE || rc == FLAPINV_ERR_RANGE) {
            rc = 0; /* refused window: result still holds the last good output, as in the firmware */
        }
        if (rc == 0 && fwrite(result, sizeof(float), OUTN, out) != OUTN) {
            rc = 4;
        }
    }
    fclose(in);
    fclose(out);
    return rc;
}
