/*
 * flapinv firmware: fixed-rate control loop around the exported kernel.
 *
 * Force samples arrive at the sensor rate into the kernel's ring buffer; at every control
 * tick the loop takes the latest window, runs one inference and hands the kinematics to the
 * wing driver (here: a results file). Time is the target's: the instructions of each tick are
 * measured with the HAL tick counter (deterministic under QEMU -icount), converted to cycles
 * with the documented cycles-per-instruction figure, and a tick whose work exceeds the
 * control period is a deadline miss; the ticks it overran are skipped, never queued, so an
 * overloaded loop reports misses instead of falling behind without bound.
 *
 * Recorded input (fw_in.bin): raw windows of FLAPINV_RAW_H x FLAPINV_F float32 in model order,
 * one per control tick (the samples the sensor delivered since the ring was last reset). Each
 * sample goes through the kernel's streaming front end once (with decimation: the FIR runs
 * when a decimated row is due), timed separately from the inference.
 * Outputs: fw_out.bin (FLAPINV_T x FLAPINV_O float32 per tick), fw_ticks.bin (uint64 ticks per
 * inference), fw_frontend_ticks.bin (uint64 ticks to stream one window's raw samples),
 * fw_summary.bin (uint64 fields, order in FW_SUMMARY_FIELDS of firmware_sim/run.py).
 * Bad input: a window the kernel refuses (FLAPINV_ERR_NONFINITE: NaN/Inf; FLAPINV_ERR_RANGE:
 * outside the calibrated range) is not fatal: it is counted (summary fields bad_nonfinite,
 * bad_range) and the tick outputs the last good kinematics again (zeros before the first).
 * Build flags: FW_INT8 (1: integer path, 0: fp32 path), FW_CONTROL_HZ, FW_CLOCK_HZ,
 * FW_CPI_MILLI (cycles per 1000 instructions), FW_HOST (1: ticks are host nanoseconds).
 */
#include <stdint.h>

#include "flapinv.h"
#include "fw_hal.h"

#ifndef FLAPINV_OK /* an export older than the kernel's status codes: its functions always return 0 */
#define FLAPINV_OK 0
#define FLAPINV_ERR_NONFINITE 1
#define FLAPINV_ERR_RANGE 2
#endif
#ifndef FW_INT8
#define FW_INT8 FLAPINV_HAS_INT8
#endif
#ifndef FW_CONTROL_HZ
#define FW_CONTROL_HZ 50
#endif
#ifndef FW_CLOCK_HZ
#define FW_CLOCK_HZ 168000000
#endif
#ifndef FW_CPI_MILLI
#define FW_CPI_MILLI 1000
#endif
#ifndef FW_HOST
#define FW_HOST 0
#endif

#define FW_MAGIC 0x464C4150u /* "FLAP" */
#define FW_CAL_N1 1000u
#define FW_CAL_N2 101000u
#define RAW (FLAPINV_RAW_H * FLAPINV_F)
#define OUTN (FLAPINV_T * FLAPINV_O)
#define PERIOD_CYCLES ((uint64_t)FW_CLOCK_HZ / FW_CONTROL_HZ)

/* Landing buffer of the recorded samples, then the model's input window (the ring copies the
 * samples before flapinv_ring_window overwrites it), so the harness adds no RAM of its own. */
static float window[RAW];
static float kinematics[OUTN];

static uint64_t ticks_empty, ticks_cal1, ticks_cal2;

/* Ticks of one spin(n) minus nothing: the calibration of ticks per instruction. */
static uint64_t measure_spin(uint32_t n)
{
    uint64_t t0 = hal_ticks();
    hal_spin(n);
    return hal_ticks() - t0;
}

static void calibrate(void)
{
    uint64_t t0 = hal_ticks();
    ticks_empty = hal_ticks() - t0;
    ticks_cal1 = measure_spin(FW_CAL_N1);
    ticks_cal2 = measure_spin(FW_CAL_N2);
}

/* Target cycles of an interval of `ticks`: instructions x CPI on Cortex-M, ns x clock on the host. */
static uint64_t cycles_of(uint64_t ticks)
{
#if FW_HOST
    return ticks * (uint64_t)(FW_CLOCK_HZ / 1000u) / 1000000u;
#else
    uint64_t net = ticks > ticks_empty ? ticks - ticks_empty : 0;
    uint64_t span = ticks_cal2 > ticks_cal1 ? ticks_cal2 - ticks_cal1 : 1;
    uint64_t insn = (net * 2u * (FW_CAL_N2 - FW_CAL_N1) + span / 2u) / span;
    return insn * FW_CPI_MILLI / 1000u;
#endif
}

/* Sensor side: the samples of one recorded window arrive oldest first into the ring. */
static void sensor_deliver(const float *w)
{
    int i;
    flapinv_ring_reset();
    for (i = 0; i < FLAPINV_RAW_H; ++i) {
        int row = FLAPINV_REVERSE_INPUT ? FLAPINV_RAW_H - 1 - i : i;
        flapinv_ring_push(w + row * FLAPINV_F);
    }
}

/* One control tick: latest window -> inference -> kinematics. Returns FLAPINV_OK, a kernel
 * status (kinematics then still hold the last good output) or -1 if the ring had no window. */
static int control_tick(void)
{
    if (flapinv_ring_window(window) != 0) {
        return -1;
    }
#if FW_INT8
    return flapinv_infer_s8(window, kinematics);
#else
    return flapinv_infer_f32(window, kinematics);
#endif
}

int main(void)
{
    uint64_t summary[12];
    uint64_t n = 0, misses = 0, skipped = 0, worst = 0, bad_nonfinite = 0, bad_range = 0;
    int fd_in, fd_out, fd_ticks, fd_fe, fd_sum, rc = 0;

    hal_init();
    calibrate();
    fd_in = hal_open("fw_in.bin", 0);
    fd_out = hal_open("fw_out.bin", 1);
    fd_ticks = hal_open("fw_ticks.bin", 1);
    fd_fe = hal_open("fw_frontend_ticks.bin", 1);
    fd_sum = hal_open("fw_summary.bin", 1);
    if (fd_in < 0 || fd_out < 0 || fd_ticks < 0 || fd_fe < 0 || fd_sum < 0) {
        return 2;
    }
    while (hal_read(fd_in, window, sizeof(window)) == sizeof(window)) {
        uint64_t t0, ticks, cycles, fe_ticks;
        t0 = hal_ticks();
        sensor_deliver(window);
        fe_ticks = hal_ticks() - t0;
        t0 = hal_ticks();
        rc = control_tick();
        ticks = hal_ticks() - t0;
        if (rc == FLAPINV_ERR_NONFINITE) {
            bad_nonfinite++;
        } else if (rc == FLAPINV_ERR_RANGE) {
            bad_range++;
        } else if (rc != FLAPINV_OK) {
            rc = 4;
            break;
        }
        rc = 0;
        cycles = cycles_of(ticks);
        if (cycles > worst) {
            worst = cycles;
        }
        if (cycles > PERIOD_CYCLES) {
            misses++;
            skipped += cycles / PERIOD_CYCLES;
        }
        if (hal_write(fd_out, kinematics, sizeof(kinematics)) != 0 || hal_write(fd_ticks, &ticks, sizeof(ticks)) != 0
            || hal_write(fd_fe, &fe_ticks, sizeof(fe_ticks)) != 0) {
            rc = 5;
            break;
        }
        n++;
    }
    summary[0] = FW_MAGIC;
    summary[1] = n;
    summary[2] = ticks_empty;
    summary[3] = ticks_cal1;
    summary[4] = ticks_cal2;
    summary[5] = misses;
    summary[6] = skipped;
    summary[7] = worst;
    summary[8] = PERIOD_CYCLES;
    summary[9] = hal_stack_high_water();
    summary[10] = bad_nonfinite;
    summary[11] = bad_range;
    if (hal_write(fd_sum, summary, sizeof(summary)) != 0 && rc == 0) {
        rc = 5;
    }
    hal_close(fd_in);
    hal_close(fd_out);
    hal_close(fd_ticks);
    hal_close(fd_fe);
    hal_close(fd_sum);
    return rc;
}
