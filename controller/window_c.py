"""The force windows of a wingbeat in C: the same float64 steps as numpy, one pass, no temporaries.

:meth:`flapinv.controller.force_windows.ForceWindows.windows` spends ~0.6–1 ms per wingbeat in
numpy blending each wing's two bracketing templates, building the phase grid and gathering and
blending the two template samples of every window sample (16 windows × 512 samples × 4 channels,
eight float64 temporaries). One C call of :class:`PhaseWindows` does it all, with the cache keys
of the windows (:func:`row_keys`): 42 µs for 16 windows of 512 samples with its Python wrapper
(``benchmarks/bench_hotpath.py``, dev VM). The
arithmetic per element is numpy's — ``x = (t − t_beat)·f`` with ``t = start + n/fs``,
``phase = mod(x, 1)·P`` (numpy's ``mod``, computed as ``x − floor(x)``: the same correctly rounded
value), ``k0 = floor(phase) mod P``, ``frac = phase − floor(phase)``,
``(1 − frac)·w[k0] + frac·w[k0 + 1 mod P]`` rounded to float32 — in IEEE double without FMA
contraction (``-ffp-contract=off``), so its windows are bit-identical to numpy's (tested on
random lifts, starts and wingbeat times, negative ones included). It is built with ``-O3
-march=native -fno-trapping-math`` (the last lets gcc vectorize the phase grid's ``floor``) and
the four channels of a sample are one gcc vector: element-wise operations in the same order, so
no value changes (gcc reassociates nothing without ``-ffast-math``). Compiled with gcc on first
use into the flapinv cache (keyed by source and flags); without gcc the numpy path runs.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from functools import cache
from pathlib import Path

import numpy as np

from flapinv.controller.codegen import cached_library
from flapinv.errors import FlapinvError
from flapinv.export.c_harness import FAST_FLAGS, KERNEL_FLAGS, native_cpu

Array = np.ndarray

WINDOWS_C = r"""
#include <math.h>
#include <string.h>

/* four channels of one sample: element-wise IEEE arithmetic (gcc vector extension), one load each */
typedef double v4d __attribute__((vector_size(32)));
typedef float v4f __attribute__((vector_size(16)));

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
        unsigned long long a = 0;
        for (unsigned int k = 0; k < (unsigned int)len; ++k) a += (unsigned long long)w[k] * (2u * k + 1u);
        keys[i] = a;
    }
}

/* out[i][j][h][c] (float32, wing-major) from waves[i][P][4] (float64); per block of 512 window
 * samples and start j the phase grid first (shared by the wings), then each wing's gather. */
static void force_windows(const double *waves, long n, long p, const double *starts, long nj, long nh,
                          double fs, double flap_hz, double t_beat, float *out) {
    double offset[512], keep[512], frac[512]; /* offset: numpy's arange(H) / fs, once for every start */
    int k0[512], k1[512];
    for (long h0 = 0; h0 < nh; h0 += 512) {
        long m = nh - h0 < 512 ? nh - h0 : 512;
        for (long h = 0; h < m; ++h) offset[h] = (double)(h0 + h) / fs;
        for (long j = 0; j < nj; ++j) {
            for (long h = 0; h < m; ++h) {
                double x = ((starts[j] + offset[h]) - t_beat) * flap_hz;
                /* numpy's mod(x, 1): fmod(x, 1) is exact and, for x < 0, adding 1 rounds the exact
                 * x - floor(x) once, as this subtraction does; a zero remainder is +0 either way */
                double phase = (x - floor(x)) * (double)p;
                double fl = floor(phase);
                int q = (int)fl; /* 0 <= fl <= p: numpy's floor(phase) % P without a division */
                q = q >= (int)p ? q - (int)p : q;
                k0[h] = q;
                k1[h] = q + 1 < (int)p ? q + 1 : 0;
                frac[h] = phase - fl;
                keep[h] = 1.0 - frac[h];
            }
            for (long i = 0; i < n; ++i) {
                const double *w = waves + i * p * 4;
                float *o = out + ((i * nj + j) * nh + h0) * 4;
                for (long h = 0; h < m; ++h) {
                    v4d a, b;
                    memcpy(&a, w + k0[h] * 4, sizeof a);
                    memcpy(&b, w + k1[h] * 4, sizeof b);
                    v4f v = __builtin_convertvector(keep[h] * a + frac[h] * b, v4f);
                    memcpy(o + h * 4, &v, sizeof v);
                }
            }
        }
    }
}

/* The windows of n wings x nj starts (see the module docstring) and their row keys. With
 * templates non-NULL the wings' waves are blended here into `waves` (n x P x 4 scratch) from
 * bracket rows j and weights lam; with templates NULL `waves` holds them already. */
void flapinv_phase_windows(const double *templates, const double *means, const long *j, const double *lam,
                           double *waves, long n, long p, const double *starts, long nj, long nh, double fs,
                           double flap_hz, double t_beat, float *out, unsigned long long *keys) {
    if (templates) flapinv_blend_waveforms(templates, means, p, j, lam, n, waves);
    force_windows(waves, n, p, starts, nj, nh, fs, flap_hz, t_beat, out);
    flapinv_row_keys((const unsigned int *)out, n * nj, nh * 4, keys);
}
"""


@cache
def load_kernel() -> ctypes.PyDLL | None:
    """The compiled kernel (``ctypes.PyDLL``: microseconds, keeps the GIL), None without gcc."""
    if shutil.which("gcc") is None:
        return None
    flags = (*KERNEL_FLAGS, *FAST_FLAGS, "-fno-trapping-math", "-fPIC", "-shared")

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
        lib = cached_library("flapinv_windows", (WINDOWS_C + " ".join(flags) + native_cpu()).encode(), build)
    except OSError:
        return None
    dll = ctypes.PyDLL(str(lib))
    d, lg, p = ctypes.c_double, ctypes.c_long, ctypes.c_void_p
    for name, argtypes in (
        ("flapinv_phase_windows", [p, p, p, p, p, lg, lg, p, lg, lg, d, d, d, p, p]),
        ("flapinv_row_keys", [p, lg, lg, p]),
        ("flapinv_blend_waveforms", [p, p, lg, p, p, lg, p]),
    ):
        fn = getattr(dll, name)
        fn.argtypes = argtypes
        fn.restype = None
    return dll


def c_blends(templates: Array) -> bool:
    """Whether the C blend reproduces numpy's for ``templates``: numpy sums a blend over P in order
    only for a C-contiguous float64 array (a characterization read from its file); for a strided
    one (the offline rig's sweep) it sums pairwise, which the kernel does not reproduce."""
    return templates.dtype == np.float64 and templates.flags.c_contiguous


def blend(templates: Array, means: Array, rows: Array, weights: Array) -> Array | None:
    """The shifted template blends [n, P, 4] of bracket ``rows`` [n] (int64) and ``weights`` [n]
    (see :meth:`flapinv.controller.force_windows.ForceWindows._waveforms`); None without the kernel
    or when the C blend would not be numpy's (:func:`c_blends`)."""
    dll = load_kernel()
    if dll is None or not c_blends(templates):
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


class PhaseWindows:
    """The C call ``flapinv_phase_windows`` (blend, windows, keys) for one characterization's
    ``templates`` [rows, P, 4] and ``means`` [rows, 4] and windows of ``feature_win`` samples at
    ``fs`` Hz and ``flap_hz``: their addresses and the small input buffers per (wings, starts)
    shape are made once, so a call costs the C call and the fresh output array (a ctypes address
    lookup costs about a microsecond)."""

    def __init__(self, templates: Array, means: Array, feature_win: int, fs: float, flap_hz: float) -> None:
        self.c_blend = c_blends(templates)
        self._templates = templates if self.c_blend else None
        self._means = np.ascontiguousarray(means, dtype=np.float64)
        self._p = int(templates.shape[1])
        self._args = (int(feature_win), float(fs), float(flap_hz))
        dll = load_kernel()
        self._fn = None if dll is None else dll.flapinv_phase_windows
        self._buffers: dict[tuple[int, int], tuple[tuple[Array, ...], tuple[int, ...]]] = {}
        self._constants = (None, None) if self._templates is None else (templates.ctypes.data, self._means.ctypes.data)

    def available(self) -> bool:
        return self._fn is not None

    def _inputs(self, n: int, nj: int) -> tuple[tuple[Array, ...], tuple[int, ...]]:
        """The input buffers (rows, weights, starts, waves, keys) for n wings × nj starts and
        their addresses."""
        entry = self._buffers.get((n, nj))
        if entry is None:
            bufs = (
                np.zeros(n, dtype=np.int64),
                np.zeros(n, dtype=np.float64),
                np.zeros(nj, dtype=np.float64),
                np.zeros((n, self._p, 4), dtype=np.float64),
                np.zeros(n * nj, dtype=np.uint64),
            )
            entry = self._buffers[(n, nj)] = (bufs, tuple(b.ctypes.data for b in bufs))
        return entry

    def __call__(
        self, rows: Array, weights: Array, starts: Array, t_beat: float, waves: Array | None = None
    ) -> tuple[Array, list[int]]:
        """Windows [n · len(starts), H, 4] float32 of the n wings' blends (bracket ``rows`` [n],
        ``weights`` [n]) at ``starts`` and their :func:`row_keys`; ``waves`` [n, P, 4]: the blends
        made by numpy, required when the C blend is not numpy's (:func:`c_blends`)."""
        fn = self._fn
        if fn is None:
            raise FlapinvError("phase windows: the C kernel is not available (no gcc); use the numpy path")
        n, nj = len(rows), len(starts)
        (j, lam, s, w, keys), (j_at, lam_at, s_at, w_at, keys_at) = self._inputs(n, nj)
        j[:], lam[:], s[:] = rows, weights, starts
        if waves is not None:
            w[:] = waves
        elif not self.c_blend:
            raise FlapinvError("phase windows: strided templates, which the C blend does not reproduce; pass waves")
        out = np.empty((n * nj, self._args[0], 4), dtype=np.float32)
        t_at, m_at = (None, None) if waves is not None else self._constants
        fn(t_at, m_at, j_at, lam_at, w_at, n, self._p, s_at, nj, *self._args, float(t_beat), out.ctypes.data, keys_at)
        return out, keys.tolist()


def row_keys(rows: Array) -> list[int] | None:
    """A 64-bit key per row of the C-contiguous float32 array ``rows`` [n, ...] (see the C source:
    cheap, not unique; a cache confirms a key's bytes); None without the kernel."""
    dll = load_kernel()
    if dll is None or rows.dtype != np.float32 or not rows.flags.c_contiguous:
        return None
    out = np.empty(len(rows), dtype=np.uint64)
    dll.flapinv_row_keys(rows.ctypes.data, len(rows), rows[0].size if len(rows) else 0, out.ctypes.data)
    return out.tolist()
