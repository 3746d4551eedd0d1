"""The force windows' resampling in C: the same float64 steps as numpy, one pass, no temporaries.

:meth:`flapinv.controller.force_windows.ForceWindows.windows` spends ~0.6–1 ms per wingbeat in
numpy building the phase grid and gathering and blending the two template samples of every
window sample (16 windows × 512 samples × 4 channels, eight float64 temporaries). This kernel does
the same arithmetic per element — ``x = (t − t_beat)·f`` with ``t = start + n/fs``,
``phase = mod(x, 1)·P`` (numpy's ``mod``, computed as ``x − floor(x)``: the same correctly rounded
value), ``k0 = floor(phase) mod P``, ``frac = phase − floor(phase)``,
``(1 − frac)·w[k0] + frac·w[k0 + 1 mod P]`` rounded to float32 — in IEEE double without FMA
contraction (``-ffp-contract=off``), so its windows are bit-identical to numpy's (tested on
random lifts, starts and wingbeat times, negative ones included). Compiled with gcc on first use
into the flapinv cache (keyed by source and flags); without gcc the numpy path runs.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from functools import cache
from pathlib import Path

import numpy as np

from flapinv.controller.codegen import cached_library
from flapinv.export.c_harness import KERNEL_FLAGS

Array = np.ndarray

WINDOWS_C = r"""
/* floor(x) exactly, without a libm call: |x| < 2^52 has its integer part in a long long */
static double exact_floor(double x) {
    if (!(x > -4503599627370496.0 && x < 4503599627370496.0)) return x; /* integral (or NaN) */
    double t = (double)(long long)x;
    return t > x ? t - 1.0 : t;
}

/* waves[i][P][4]: the templates j[i], j[i] + 1 blended by lam[i], shifted so that their mean is
 * the blended mean cells (numpy's mean over the P samples: a sequential sum, then / P). */
void flapinv_blend_waveforms(const double *templates, const double *means, long p, const long *j,
                             const double *lam, long n, double *waves) {
    for (long i = 0; i < n; ++i) {
        const double *w0 = templates + j[i] * p * 4, *w1 = w0 + p * 4;
        const double *m0 = means + j[i] * 4, *m1 = m0 + 4;
        double keep = 1.0 - lam[i], take = lam[i], sum[4] = {0.0, 0.0, 0.0, 0.0}, shift[4];
        double *out = waves + i * p * 4;
        for (long k = 0; k < p * 4; k += 4) {
            for (int c = 0; c < 4; ++c) {
                out[k + c] = keep * w0[k + c] + take * w1[k + c];
                sum[c] += out[k + c];
            }
        }
        for (int c = 0; c < 4; ++c) shift[c] = (keep * m0[c] + take * m1[c]) - sum[c] / (double)p;
        for (long k = 0; k < p * 4; k += 4) {
            for (int c = 0; c < 4; ++c) out[k + c] = out[k + c] + shift[c];
        }
    }
}

/* A 64-bit key of each of n rows of len 32-bit words: sum of word * (2k + 1) mod 2^64 (odd
 * weights: rows that differ in one word never collide; equal keys are confirmed byte by byte). */
void flapinv_row_keys(const unsigned int *words, long n, long len, unsigned long long *keys) {
    for (long i = 0; i < n; ++i) {
        const unsigned int *w = words + i * len;
        unsigned long long a = 0, b = 0;
        for (long k = 0; k + 1 < len; k += 2) {
            a += (unsigned long long)w[k] * (unsigned long long)(2 * k + 1);
            b += (unsigned long long)w[k + 1] * (unsigned long long)(2 * k + 3);
        }
        if (len % 2) a += (unsigned long long)w[len - 1] * (unsigned long long)(2 * len - 1);
        keys[i] = a + b;
    }
}

/* out[i][j][h][c] (float32, wing-major) from waves[i][P][4] (float64). */
void flapinv_force_windows(const double *waves, long n, long p, const double *starts, long nj,
                           long nh, double fs, double flap_hz, double t_beat, float *out) {
    for (long h0 = 0; h0 < nh; h0 += 512) {
        long h1 = h0 + 512 < nh ? h0 + 512 : nh;
        double offset[512]; /* numpy's arange(H) / fs, once for every start */
        for (long h = h0; h < h1; ++h) offset[h - h0] = (double)h / fs;
        for (long j = 0; j < nj; ++j) {
            for (long h = h0; h < h1; ++h) {
                double t = starts[j] + offset[h - h0];
                double x = (t - t_beat) * flap_hz;
                /* numpy's mod(x, 1): fmod(x, 1) is exact and, for x < 0, adding 1 rounds the exact
                 * x - floor(x) once, as this subtraction does; a zero remainder is +0 either way */
                double m = x - exact_floor(x);
                double phase = m * (double)p;
                double fl = exact_floor(phase);
                long k0 = (long)fl; /* 0 <= fl <= p: numpy's floor(phase) % P without a division */
                if (k0 >= p) k0 -= p;
                long k1 = k0 + 1 < p ? k0 + 1 : 0;
                double frac = phase - fl;
                double keep = 1.0 - frac;
                for (long i = 0; i < n; ++i) {
                    const double *a = waves + (i * p + k0) * 4;
                    const double *b = waves + (i * p + k1) * 4;
                    float *o = out + ((i * nj + j) * nh + h) * 4;
                    for (int c = 0; c < 4; ++c) o[c] = (float)(keep * a[c] + frac * b[c]);
                }
            }
        }
    }
}
"""


@cache
def load_kernel() -> ctypes.PyDLL | None:
    """The compiled kernel (``ctypes.PyDLL``: microseconds, keeps the GIL), None without gcc."""
    if shutil.which("gcc") is None:
        return None
    flags = (*KERNEL_FLAGS, "-fPIC", "-shared")

    def build(part: Path) -> None:
        src = part.with_suffix(".c")
        src.write_text(WINDOWS_C)
        try:
            done = subprocess.run(["gcc", *flags, str(src), "-lm", "-o", str(part)], capture_output=True, text=True)
        finally:
            src.unlink(missing_ok=True)
        if done.returncode:
            raise OSError(done.stderr)

    try:
        lib = cached_library("flapinv_windows", (WINDOWS_C + " ".join(flags)).encode(), build)
    except OSError:
        return None
    dll = ctypes.PyDLL(str(lib))
    fn = dll.flapinv_force_windows
    d, lg, p = ctypes.c_double, ctypes.c_long, ctypes.c_void_p
    fn.argtypes = [p, lg, lg, p, lg, lg, d, d, d, p]
    fn.restype = None
    keys = dll.flapinv_row_keys
    keys.argtypes = [p, lg, lg, p]
    keys.restype = None
    blend = dll.flapinv_blend_waveforms
    blend.argtypes = [p, p, lg, p, p, lg, p]
    blend.restype = None
    return dll


def blend(templates: Array, means: Array, rows: Array, weights: Array) -> Array | None:
    """The shifted template blends [n, P, 4] of bracket ``rows`` [n] (int64) and ``weights`` [n]
    (see :meth:`flapinv.controller.force_windows.ForceWindows._waveforms`); None without the kernel
    or when ``templates`` is not a C-contiguous float64 array: numpy sums the blend over P in
    order only for that layout (a characterization read from its file); for a strided one (the
    offline rig's sweep) it sums pairwise, which this kernel does not reproduce, so numpy runs."""
    dll = load_kernel()
    if dll is None or templates.dtype != np.float64 or not templates.flags.c_contiguous:
        return None
    t = templates
    m = np.ascontiguousarray(means, dtype=np.float64)
    j = np.ascontiguousarray(rows, dtype=np.int64)
    lam = np.ascontiguousarray(weights, dtype=np.float64)
    out = np.empty((len(j), t.shape[1], 4), dtype=np.float64)
    dll.flapinv_blend_waveforms(
        t.ctypes.data, m.ctypes.data, t.shape[1], j.ctypes.data, lam.ctypes.data, len(j), out.ctypes.data
    )
    return out


def resample(waves: Array, starts: Array, feature_win: int, fs: float, flap_hz: float, t_beat: float) -> Array | None:
    """Windows [n · len(starts), H, 4] float32 of the per-wing one-wingbeat ``waves`` [n, P, 4]
    (see the module docstring); None when the kernel is not available."""
    dll = load_kernel()
    if dll is None:
        return None
    w = np.ascontiguousarray(waves, dtype=np.float64)
    s = np.ascontiguousarray(starts, dtype=np.float64)
    n, p = w.shape[0], w.shape[1]
    out = np.empty((n * len(s), feature_win, 4), dtype=np.float32)
    dll.flapinv_force_windows(
        w.ctypes.data,
        n,
        p,
        s.ctypes.data,
        len(s),
        feature_win,
        float(fs),
        float(flap_hz),
        float(t_beat),
        out.ctypes.data,
    )
    return out


def row_keys(rows: Array) -> list[int] | None:
    """A 64-bit key per row of the C-contiguous float32 array ``rows`` [n, ...] (see the C source:
    cheap, not unique; a cache confirms a key's bytes); None without the kernel."""
    dll = load_kernel()
    if dll is None or rows.dtype != np.float32 or not rows.flags.c_contiguous:
        return None
    out = np.empty(len(rows), dtype=np.uint64)
    dll.flapinv_row_keys(rows.ctypes.data, len(rows), rows[0].size if len(rows) else 0, out.ctypes.data)
    return out.tolist()
