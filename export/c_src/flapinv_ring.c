/* Ring buffer of raw samples -> one window in the model's row order (see flapinv.h). */
#include "flapinv.h"

static float ring[FLAPINV_H * FLAPINV_F];
static int ring_next;  /* slot the next sample goes to */
static int ring_count; /* samples stored, at most FLAPINV_H */

void flapinv_ring_reset(void)
{
    ring_next = 0;
    ring_count = 0;
}

void flapinv_ring_push(const float *sample)
{
    int c;
    for (c = 0; c < FLAPINV_F; ++c) {
        ring[ring_next * FLAPINV_F + c] = sample[c];
    }
    ring_next = (ring_next + 1) % FLAPINV_H;
    if (ring_count < FLAPINV_H) {
        ++ring_count;
    }
}

int flapinv_ring_count(void)
{
    return ring_count;
}

int flapinv_ring_window(float *window)
{
    int i, c;
    if (ring_count < FLAPINV_H) {
        return -1;
    }
    for (i = 0; i < FLAPINV_H; ++i) {
        /* oldest sample sits at ring_next; newest at ring_next - 1 */
        int age = FLAPINV_REVERSE_INPUT ? (FLAPINV_H - 1 - i) : i;
        int slot = (ring_next + age) % FLAPINV_H;
        for (c = 0; c < FLAPINV_F; ++c) {
            window[i * FLAPINV_F + c] = ring[slot * FLAPINV_F + c];
        }
    }
    return 0;
}
