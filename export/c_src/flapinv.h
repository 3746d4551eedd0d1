/*
 * flapinv inference kernel: one raw force window in, kinematics in radians out.
 *
 * Model: Seq2Seq with Adaptive Spectrum Layer, dimensions and weights in the generated
 * flapinv_model.h / flapinv_weights_*.c of this export.
 *
 * Window layout: FLAPINV_H rows x FLAPINV_F channels, row-major (window[t * FLAPINV_F + c]),
 * in the sensor units listed in flapinv_model.h. Row order is the order the model was trained
 * with: with FLAPINV_REVERSE_INPUT == 1, row 0 is the NEWEST sample and row FLAPINV_H - 1 the
 * oldest; with 0, row 0 is the oldest.
 *
 * Decimating front end (FLAPINV_DECIMATE > 1): the model was trained on raw windows of
 * FLAPINV_RAW_H samples at the sensor rate, low-pass filtered (FLAPINV_TAPS-tap FIR
 * flapinv_fir) and decimated by FLAPINV_DECIMATE to FLAPINV_H rows, which is what the
 * inference functions take. Build that window from a raw stream with the ring helpers
 * (each raw sample is filtered once, when it arrives) or from a raw window with
 * flapinv_frontend_window. Without decimation FLAPINV_RAW_H == FLAPINV_H and both are copies.
 * With FLAPINV_REMOVE_MEAN both also subtract each channel's mean over the window (the model
 * reads the waveform, not the level a load cell's tare drift moves).
 *
 * Output: FLAPINV_T steps x FLAPINV_O angles (stroke, elevation, pitch) in radians,
 * out[j * FLAPINV_O + k]; step 0 is the kinematics at the oldest window sample (intersect 1).
 *
 * Status: both inference functions first check the window (flapinv_check_window) and return
 * FLAPINV_OK (0) after writing `out`, or a nonzero FLAPINV_ERR_* code WITHOUT touching `out`, so
 * a caller that keeps using `out` holds its last good output. FLAPINV_ERR_NONFINITE: a value is
 * NaN or +-Inf. FLAPINV_ERR_RANGE: a finite value lies outside the calibrated input range
 * [flapinv_in_lo[c], flapinv_in_hi[c]] of its channel (the training data's range, widened by
 * its span on each side; written by the exporter into flapinv_weights_f32.c), where the model
 * extrapolates and its output is meaningless.
 * With FLAPINV_REMOVE_MEAN the check sees the model window, the waveform less its mean: a constant
 * level is not checked (it never reaches the model), and a level so large that summing it for the
 * mean overflows float reads as FLAPINV_ERR_NONFINITE.
 *
 * Memory: static buffers only (no malloc); the functions are not reentrant.
 * fp32 path: flapinv_infer_f32. Integer path: flapinv_infer_s8 (int8 weights and activations,
 * int16 gates and states; float only to quantize the input and dequantize the output).
 * Build the int8 path with -ffp-contract=off so those two float steps round exactly like the
 * golden model (the integer part is exact on any compiler).
 */
#ifndef FLAPINV_H_
#define FLAPINV_H_

#include "flapinv_model.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Status codes of the inference functions and flapinv_check_window. */
#define FLAPINV_OK 0
#define FLAPINV_ERR_NONFINITE 1 /* a window value is NaN or +-Inf; out not written */
#define FLAPINV_ERR_RANGE 2     /* a window value is outside the calibrated range; out not written */

/* Checks a model window: FLAPINV_OK, FLAPINV_ERR_NONFINITE (takes precedence) or FLAPINV_ERR_RANGE. */
int flapinv_check_window(const float *window);

/* Runs the fp32 reference path; returns flapinv_check_window's status (out written only on FLAPINV_OK). */
int flapinv_infer_f32(const float *window, float *out);

#if FLAPINV_HAS_INT8
/* Runs the integer-only int8 path; returns flapinv_check_window's status (out written only on FLAPINV_OK). */
int flapinv_infer_s8(const float *window, float *out);
#endif

/* Streaming input: raw samples (FLAPINV_F values each, oldest first) -> the model window. */
void flapinv_ring_reset(void);
/* Adds one raw sample; returns 1 when it completed a new model-rate row, else 0. */
int flapinv_ring_push(const float *sample);
/* Model-rate rows stored so far, saturating at FLAPINV_H. */
int flapinv_ring_count(void);
/* Writes the latest FLAPINV_H model-rate rows into window in model order; -1 until full, else 0. */
int flapinv_ring_window(float *window);
/* Batch front end: a raw window of FLAPINV_RAW_H rows (model order) -> FLAPINV_H rows. */
void flapinv_frontend_window(const float *raw_window, float *window);
/* Subtracts each channel's mean over a model window in place (FLAPINV_REMOVE_MEAN front ends). */
void flapinv_remove_window_mean(float *window);

#ifdef __cplusplus
}
#endif

#endif /* FLAPINV_H_ */
