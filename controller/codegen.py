"""C for the allocation QP (CasADi code generator, DAQP), for firmware and for timing.

:func:`generate` writes ``<name>.c``/``<name>.h``: a function (H [m, m], g [m], lbx [m],
ubx [m]) → x [m] solving the level-0 box QP of :mod:`flapinv.controller.allocation`
with DAQP (the generated code includes ``daqp/api.h`` and links the wheel's ``libdaqp``).
Forming H and g from the command and checking the answer stay with the caller, as in the
Python allocator. :func:`time_c` compiles a small harness that replays problems from a binary
file, returns the answers and the per-solve wall times — the C-side numbers of
``benchmarks/bench_controller.py``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from flapinv.errors import FlapinvError
from flapinv.export.c_harness import WARN_FLAGS

if TYPE_CHECKING:
    from flapinv.controller.allocation import LevelTerms, QPResult

Array = np.ndarray
OWN_C_FLAGS = (*WARN_FLAGS, "-O2")
"""Flags of the C written here (the checked step, the timing harness): the exported kernel's warning set."""

HARNESS_C = r"""
#define _POSIX_C_SOURCE 199309L /* clock_gettime under -std=c99 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "NAME.h"

int main(int argc, char **argv) {
    if (argc != 4) { fprintf(stderr, "usage: harness in.bin out.bin reps\n"); return 2; }
    FILE *fi = fopen(argv[1], "rb");
    long long n, m;
    if (!fi || fread(&n, sizeof n, 1, fi) != 1 || fread(&m, sizeof m, 1, fi) != 1) return 3;
    int reps = atoi(argv[3]);
    long long per = m * m + 3 * m;
    double *in = malloc(sizeof(double) * per * n), *out = malloc(sizeof(double) * m * n);
    double *times = malloc(sizeof(double) * n);
    if (fread(in, sizeof(double), per * n, fi) != (size_t)(per * n)) return 4;
    fclose(fi);
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    NAME_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    const double **arg = malloc(sizeof(double *) * sz_arg);
    double **res = malloc(sizeof(double *) * sz_res);
    casadi_int *iw = malloc(sizeof(casadi_int) * (sz_iw > 0 ? sz_iw : 1));
    double *w = malloc(sizeof(double) * (sz_w > 0 ? sz_w : 1));
    NAME_incref();
    int mem = NAME_checkout();
    for (long long k = 0; k < n; ++k) {
        const double *p = in + k * per;
        arg[0] = p; arg[1] = p + m * m; arg[2] = p + m * m + m; arg[3] = p + m * m + 2 * m;
        res[0] = out + k * m;
        struct timespec a, b;
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (int r = 0; r < reps; ++r) NAME(arg, res, iw, w, mem);
        clock_gettime(CLOCK_MONOTONIC, &b);
        times[k] = ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / reps;
    }
    NAME_release(mem);
    NAME_decref();
    FILE *fo = fopen(argv[2], "wb");
    fwrite(out, sizeof(double), m * n, fo);
    fwrite(times, sizeof(double), n, fo);
    fclose(fo);
    return 0;
}
"""


def qp_function(n_vars: int, name: str = "flapinv_alloc_qp") -> ca.Function:
    """The level-0 box QP as a CasADi Function (H, g, lbx, ubx) → x."""
    conic = ca.conic(
        f"{name}_daqp",
        "daqp",
        {"h": ca.Sparsity.dense(n_vars, n_vars), "a": ca.Sparsity.dense(0, n_vars)},
        {"error_on_fail": False},
    )
    h, g = ca.MX.sym("h", n_vars, n_vars), ca.MX.sym("g", n_vars)
    lbx, ubx = ca.MX.sym("lbx", n_vars), ca.MX.sym("ubx", n_vars)
    sol = conic(h=h, g=g, lbx=lbx, ubx=ubx)
    return ca.Function(name, [h, g, lbx, ubx], [sol["x"]], ["h", "g", "lbx", "ubx"], ["x"])


def generate(n_vars: int, out_dir: Path, name: str = "flapinv_alloc_qp") -> Path:
    """Write ``<name>.c`` and ``<name>.h`` into ``out_dir``; returns the C file."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": True})
    gen.add(qp_function(n_vars, name))
    gen.generate(str(out_dir) + os.sep)
    return out_dir / f"{name}.c"


def checked_qp_function(n_vars: int, n_rows: int, name: str) -> ca.Function:
    """A QP of ``n_rows`` general constraints as a CasADi Function (h, g, a, lba, uba, lbx, ubx) →
    (x, lam_x, lam_a): the answer and the multipliers the allocator's checks need."""
    conic = ca.conic(
        f"{name}_daqp",
        "daqp",
        {"h": ca.Sparsity.dense(n_vars, n_vars), "a": ca.Sparsity.dense(n_rows, n_vars)},
        {"error_on_fail": False},
    )
    h, g, a = ca.MX.sym("h", n_vars, n_vars), ca.MX.sym("g", n_vars), ca.MX.sym("a", n_rows, n_vars)
    lba, uba = ca.MX.sym("lba", n_rows), ca.MX.sym("uba", n_rows)
    lbx, ubx = ca.MX.sym("lbx", n_vars), ca.MX.sym("ubx", n_vars)
    sol = conic(h=h, g=g, a=a, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
    return ca.Function(
        name,
        [h, g, a, lba, uba, lbx, ubx],
        [sol["x"], sol["lam_x"], sol["lam_a"]],
        ["h", "g", "a", "lba", "uba", "lbx", "ubx"],
        ["x", "lam_x", "lam_a"],
    )


def solver_name(n_vars: int, n_rows: int) -> str:
    """The C symbol of the checked QP with ``n_vars`` variables and ``n_rows`` constraints."""
    return f"flapinv_alloc_qp_{n_vars}v{n_rows}r"


def cache_dir() -> Path:
    """Where compiled allocators are kept (``$FLAPINV_CACHE``, else ``$XDG_CACHE_HOME/flapinv``)."""
    xdg = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    root = os.environ.get("FLAPINV_CACHE") or xdg / "flapinv"
    return Path(root) / "alloc"


STEP_C = r"""
/* The allocator's whole checked solve (flapinv.controller.allocation.Allocator.solve without its
 * bookkeeping): priority levels, generated DAQP solves and every check, no allocation. */
#include <math.h>
#include <string.h>

#define M NVARS
#define NW 4096
typedef long long cint;
int QP0(const double **arg, double **res, cint *iw, double *w, int mem);
int QP3(const double **arg, double **res, cint *iw, double *w, int mem);

typedef struct {
    const double *lb, *ub, *r2, *pref_g, *a;   /* a: the 3 primary rows of B, row-major [3][M] */
    const double *h[3], *bw2[3], *c0[3], *hinv[3];  /* bw2: [M][nr] row-major */
    const long long *rows[3];
    long long nr[3];
    double hmax[3];
    double tol_bound, tol_constraint, tol_kkt, tol_objective, sat_tol;
} flapinv_alloc_problem;

static double w_buf[NW];
static cint iw_buf[NW];

static double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

static int level(const flapinv_alloc_problem *p, int L, const double *vs, const double *xp,
                 const double *hold, double *x)
{
    double g[M], lam_x[M], lam_a[3] = {0.0, 0.0, 0.0}, lba[3], uba[3], ax[3], stat[M];
    const int na = (L == 2) ? 3 : 0;
    const long long nr = p->nr[L];
    double gmax = 0.0, xmax = 0.0, smax = 0.0, viol = -INFINITY;
    int i, k, rc;
    for (i = 0; i < M; ++i) {
        double acc = 0.0;
        for (k = 0; k < nr; ++k) acc += p->bw2[L][i * nr + k] * (p->c0[L][k] - vs[p->rows[L][k]]);
        g[i] = acc - p->r2[i] * xp[i] - p->pref_g[i];
    }
    for (k = 0; k < na; ++k) {
        lba[k] = hold[k] - p->tol_constraint / 4.0;
        uba[k] = hold[k] + p->tol_constraint / 4.0;
    }
    {
        double a_cm[3 * M];
        const double *arg[32] = {0};
        double *res[16] = {0};
        for (k = 0; k < na; ++k)
            for (i = 0; i < M; ++i) a_cm[i * na + k] = p->a[k * M + i];
        arg[0] = p->h[L]; arg[1] = g; arg[2] = a_cm; arg[3] = lba; arg[4] = uba; arg[5] = p->lb; arg[6] = p->ub;
        res[0] = x; res[1] = lam_x; res[2] = lam_a;
        rc = na ? QP3(arg, res, iw_buf, w_buf, 0) : QP0(arg, res, iw_buf, w_buf, 0);
    }
    if (rc) return 1;
    for (i = 0; i < M; ++i)
        if (!isfinite(x[i]) || !isfinite(lam_x[i])) return 2;
    for (k = 0; k < na; ++k)
        if (!isfinite(lam_a[k])) return 2;
    for (i = 0; i < M; ++i) {
        if (p->lb[i] - x[i] > viol) viol = p->lb[i] - x[i];
        if (x[i] - p->ub[i] > viol) viol = x[i] - p->ub[i];
    }
    if (viol > p->tol_bound) return 3;
    if (na) {
        viol = -INFINITY;
        for (k = 0; k < na; ++k) {
            ax[k] = 0.0;
            for (i = 0; i < M; ++i) ax[k] += p->a[k * M + i] * x[i];
            if (lba[k] - ax[k] > viol) viol = lba[k] - ax[k];
            if (ax[k] - uba[k] > viol) viol = ax[k] - uba[k];
        }
        if (viol > p->tol_constraint) return 4;
    }
    for (i = 0; i < M; ++i) {
        double acc = g[i] + lam_x[i];
        for (k = 0; k < M; ++k) acc += p->h[L][k * M + i] * x[k];
        for (k = 0; k < na; ++k) acc += p->a[k * M + i] * lam_a[k];
        stat[i] = acc;
        if (fabs(g[i]) > gmax) gmax = fabs(g[i]);
        if (fabs(x[i]) > xmax) xmax = fabs(x[i]);
        if (fabs(stat[i]) > smax) smax = fabs(stat[i]);
    }
    if (smax > p->tol_kkt * (1.0 + gmax + p->hmax[L] * xmax)) return 5;
    if (!na) {
        double ref[M], f = 0.0, f_ref = 0.0;
        for (i = 0; i < M; ++i) {
            double acc = 0.0;
            for (k = 0; k < M; ++k) acc -= p->hinv[L][i * M + k] * g[k];
            ref[i] = clip(acc, p->lb[i], p->ub[i]);
        }
        for (i = 0; i < M; ++i) {
            double hx = 0.0, hr = 0.0;
            for (k = 0; k < M; ++k) { hx += p->h[L][k * M + i] * x[k]; hr += p->h[L][k * M + i] * ref[k]; }
            f += 0.5 * x[i] * hx + g[i] * x[i];
            f_ref += 0.5 * ref[i] * hr + g[i] * ref[i];
        }
        if (f > f_ref + p->tol_objective * (1.0 + fabs(f_ref))) return 6;
    }
    for (i = 0; i < M; ++i) x[i] = clip(x[i], p->lb[i], p->ub[i]);
    return 0;
}

/* x: the checked answer (scaled); returns 0 or the reason code (1 status, 2 non-finite, 3 bounds,
 * 4 constraints, 5 KKT, 6 objective, 9 work arrays too small); *levels = 1 or 3. */
int STEP(const flapinv_alloc_problem *p, const double *vs, const double *xp, double *x, int *levels)
{
    double x1[M], hold[3];
    int i, k, rc, sat = 0;
    cint sz[4];
    extern int QP0_work(cint *, cint *, cint *, cint *);
    extern int QP3_work(cint *, cint *, cint *, cint *);
    QP0_work(&sz[0], &sz[1], &sz[2], &sz[3]);
    if (sz[0] > 32 || sz[1] > 16 || sz[2] > NW || sz[3] > NW) return 9;
    QP3_work(&sz[0], &sz[1], &sz[2], &sz[3]);
    if (sz[0] > 32 || sz[1] > 16 || sz[2] > NW || sz[3] > NW) return 9;
    *levels = 1;
    rc = level(p, 0, vs, xp, 0, x);
    if (rc) return rc;
    for (i = 0; i < M; ++i)
        if (x[i] <= p->lb[i] + p->sat_tol || x[i] >= p->ub[i] - p->sat_tol) sat = 1;
    if (!sat) return 0;
    *levels = 3;
    rc = level(p, 1, vs, xp, 0, x1);
    if (rc) return rc;
    for (k = 0; k < 3; ++k) {
        hold[k] = 0.0;
        for (i = 0; i < M; ++i) hold[k] += p->a[k * M + i] * x1[i];
    }
    return level(p, 2, vs, xp, hold, x);
}
"""

STEP_REASONS = {
    1: "solver status not optimal",
    2: "non-finite solution",
    3: "bound violation",
    4: "constraint violation",
    5: "KKT residual",
    6: "objective worse than the clipped pseudo-inverse",
    9: "generated solver needs more work memory",
}


def step_name(n_vars: int) -> str:
    return f"flapinv_alloc_step_{n_vars}v"


@cache
def load_library(n_vars: int) -> ctypes.PyDLL:
    """The generated checked QPs of the allocator's levels (:func:`checked_qp_function`, 0 and 3
    constraint rows) and the whole checked solve (:data:`STEP_C`) compiled into a shared library
    (cached by source hash) and loaded with ``ctypes.PyDLL``: a solve takes microseconds, so it
    keeps the GIL instead of handing it to another thread and waiting up to a switch interval
    (5 ms) to get it back."""
    with tempfile.TemporaryDirectory(prefix="flapinv-alloc-") as tmp:
        gen = ca.CodeGenerator("flapinv_alloc.c", {"with_header": False})
        for r in (0, 3):
            gen.add(checked_qp_function(n_vars, r, solver_name(n_vars, r)))
        gen.generate(tmp + os.sep)
        src = Path(tmp) / "flapinv_alloc.c"
        step = Path(tmp) / "flapinv_alloc_step.c"
        step.write_text(
            STEP_C.replace("NVARS", str(n_vars))
            .replace("QP0", solver_name(n_vars, 0))
            .replace("QP3", solver_name(n_vars, 3))
            .replace("STEP", step_name(n_vars))
        )
        # the library links (rpath) against this interpreter's CasADi/DAQP: key the cache on that too
        key = (
            src.read_bytes()
            + step.read_bytes()
            + str(Path(ca.__file__).parent).encode()
            + " ".join(OWN_C_FLAGS).encode()
        )
        lib = cached_library("flapinv_alloc", key, lambda part: _compile([src], [step], part, shared=True))
    return ctypes.PyDLL(str(lib))


def cached_library(stem: str, key: bytes, build: Callable[[Path], None]) -> Path:
    """``cache_dir()/<stem>_<sha256(key)[:16]>.so``, built on first use by ``build(part)`` into a
    per-process part file and renamed into place, so concurrent processes never load half a library."""
    lib = cache_dir() / f"{stem}_{hashlib.sha256(key).hexdigest()[:16]}.so"
    if not lib.exists():
        lib.parent.mkdir(parents=True, exist_ok=True)
        part = lib.with_suffix(f".{os.getpid()}.part")
        try:
            build(part)
            os.replace(part, lib)
        finally:
            part.unlink(missing_ok=True)
    return lib


def _compile(generated: list[Path], own: list[Path], out: Path, shared: bool = False) -> None:
    """Build ``out`` (a shared library or an executable) from CasADi's ``generated`` C (its own
    style: unused parameters; plain ``-O2``) and this module's ``own`` C (:data:`OWN_C_FLAGS`, warnings
    are errors), linked against the wheel's DAQP."""
    root = Path(ca.__file__).parent
    includes = ["-I", str(root / "include"), "-I", str(root / "include" / "daqp")]
    pic = ["-fPIC"] if shared else []
    objects = []
    for src in [*generated, *own]:
        flags = OWN_C_FLAGS if src in own else ("-O2",)
        obj = out.with_name(f"{out.name}.{src.stem}.o")
        _run(["gcc", *flags, *pic, *includes, "-c", str(src), "-o", str(obj)])
        objects.append(str(obj))
    try:
        _run(
            [
                "gcc",
                *(["-shared"] if shared else []),
                *objects,
                "-L",
                str(root),
                "-ldaqp",
                f"-Wl,-rpath,{root}",
                "-lm",
                "-o",
                str(out),
            ]
        )
    finally:
        for name in objects:
            Path(name).unlink(missing_ok=True)


def _run(cmd: list[str]) -> None:
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode:
        lines = done.stderr.strip().splitlines() or [f"exit {done.returncode}"]
        first = next((ln for ln in lines if "error" in ln), lines[-1])
        raise FlapinvError(f"compiling the generated allocator failed: {first}")


def time_c(problems: list[tuple[Array, Array, Array, Array]], work: Path, reps: int = 50) -> tuple[Array, Array]:
    """Solve ``problems`` (H, g, lbx, ubx) in generated C: answers [n, m] and ns per solve [n]."""
    m = len(problems[0][1])
    name = "flapinv_alloc_qp"
    src = generate(m, work, name)
    harness = Path(work) / "harness.c"
    harness.write_text(HARNESS_C.replace("NAME", name))
    exe = Path(work) / "harness"
    _compile([src], [harness], exe)
    blob = np.concatenate([np.concatenate([np.asarray(h, float).T.ravel(), g, lb, ub]) for h, g, lb, ub in problems])
    inp, outp = Path(work) / "in.bin", Path(work) / "out.bin"
    with open(inp, "wb") as fh:
        np.array([len(problems), m], dtype=np.int64).tofile(fh)
        blob.astype(np.float64).tofile(fh)
    done = subprocess.run([str(exe), str(inp), str(outp), str(reps)], capture_output=True, text=True)
    if done.returncode:
        raise FlapinvError(f"allocator harness failed with exit code {done.returncode}: {done.stderr.strip()}")
    raw = np.fromfile(outp, dtype=np.float64)
    n = len(problems)
    return raw[: n * m].reshape(n, m), raw[n * m :]


class CQPSolver:
    """A generated checked QP (:func:`load_library`) behind the allocator's solver interface
    (:data:`flapinv.controller.allocation.QPSolver`): fixed input/output buffers, one C call per
    solve; ``success`` is DAQP's optimal exit flag (the generated function returns nonzero
    otherwise). Warm-start arguments are accepted and ignored, as the CasADi DAQP plugin does."""

    def __init__(self, n_vars: int, n_rows: int) -> None:
        if n_rows not in (0, 3):
            raise FlapinvError(f"generated allocator QP: {n_rows} constraint rows; only 0 and 3 are generated")
        lib = load_library(n_vars)
        name = solver_name(n_vars, n_rows)
        self.n_vars, self.n_rows = n_vars, n_rows
        self._fn = getattr(lib, name)
        self._fn.restype = ctypes.c_int
        sizes = [ctypes.c_longlong() for _ in range(4)]
        work = getattr(lib, f"{name}_work")
        work(*(ctypes.byref(s) for s in sizes))
        n_arg, n_res, n_iw, n_w = (max(int(s.value), 1) for s in sizes)
        m, r = n_vars, n_rows
        self._in = [np.zeros(k) for k in (m * m, m, max(r * m, 1), max(r, 1), max(r, 1), m, m)]
        self._out = [np.zeros(m), np.zeros(m), np.zeros(max(r, 1))]
        self._iw = np.zeros(n_iw, dtype=np.int64)
        self._w = np.zeros(n_w)
        ptr = ctypes.c_void_p
        self._arg = (ptr * n_arg)(*[b.ctypes.data for b in self._in], *([None] * (n_arg - 7)))
        self._res = (ptr * n_res)(*[b.ctypes.data for b in self._out], *([None] * (n_res - 3)))
        self._iw_p, self._w_p = ptr(self._iw.ctypes.data), ptr(self._w.ctypes.data)
        getattr(lib, f"{name}_incref")()
        self._mem = int(getattr(lib, f"{name}_checkout")())

    def __call__(
        self,
        h: Array,
        g: Array,
        lbx: Array,
        ubx: Array,
        a: Array | None = None,
        lba: Array | None = None,
        uba: Array | None = None,
        **_warm: Array,
    ) -> QPResult:
        r = self.n_rows
        bh, bg, ba, bl, bu, bx, by = self._in
        bh[:] = np.asarray(h, dtype=np.float64).ravel(order="F")
        bg[:], bx[:], by[:] = g, lbx, ubx
        if r:
            ba[:] = np.asarray(a, dtype=np.float64).ravel(order="F")
            bl[:], bu[:] = lba, uba
        rc = self._fn(self._arg, self._res, self._iw_p, self._w_p, self._mem)
        x, lam_x, lam_a = self._out
        return {
            "x": x.copy(),
            "lam_x": lam_x.copy(),
            "lam_a": lam_a[:r].copy(),
            "success": rc == 0,
            "status": "optimal" if rc == 0 else f"DAQP not optimal (generated solver returned {rc})",
        }


_P = ctypes.c_void_p


class _Problem(ctypes.Structure):
    _fields_ = [
        ("lb", _P),
        ("ub", _P),
        ("r2", _P),
        ("pref_g", _P),
        ("a", _P),
        ("h", _P * 3),
        ("bw2", _P * 3),
        ("c0", _P * 3),
        ("hinv", _P * 3),
        ("rows", _P * 3),
        ("nr", ctypes.c_longlong * 3),
        ("hmax", ctypes.c_double * 3),
        ("tol_bound", ctypes.c_double),
        ("tol_constraint", ctypes.c_double),
        ("tol_kkt", ctypes.c_double),
        ("tol_objective", ctypes.c_double),
        ("sat_tol", ctypes.c_double),
    ]


class CAllocStep:
    """The allocator's checked solve in C (:data:`STEP_C`): ``levels`` [(rows, H, 2BᵀW_v², c0
    rows, H⁻¹, max|H|)] of the three priority levels, the primary rows ``a`` of B, scaled
    bounds, change and preference terms and tolerances as in
    :class:`flapinv.controller.allocation.Allocator`. ``solve(vs, xp)`` → (x, levels, reason code)."""

    def __init__(
        self,
        levels: list[LevelTerms],
        a: Array,
        lb: Array,
        ub: Array,
        r2: Array,
        pref_g: Array,
        tol: dict[str, float],
        sat_tol: float,
    ) -> None:
        m = len(lb)
        self._fn = getattr(load_library(m), step_name(m))
        self._fn.restype = ctypes.c_int
        keep: list[Array] = [np.ascontiguousarray(v, dtype=np.float64) for v in (lb, ub, r2, pref_g, a)]
        prob = _Problem(*[k.ctypes.data for k in keep])
        for i, (rows, h, bw2, c0, hinv, hmax) in enumerate(levels):
            arrs = [np.ascontiguousarray(v, dtype=np.float64) for v in (h, bw2, c0, hinv)]
            idx = np.ascontiguousarray(rows, dtype=np.int64)
            keep += [*arrs, idx]
            prob.h[i], prob.bw2[i], prob.c0[i], prob.hinv[i] = (v.ctypes.data for v in arrs)
            prob.rows[i], prob.nr[i], prob.hmax[i] = idx.ctypes.data, len(idx), float(hmax)
        prob.tol_bound, prob.tol_constraint = tol["bound"], tol["constraint"]
        prob.tol_kkt, prob.tol_objective, prob.sat_tol = tol["kkt"], tol["objective"], sat_tol
        self._keep, self._prob = keep, prob
        self._vs, self._xp, self._x = np.zeros(4), np.zeros(m), np.zeros(m)
        self._levels = ctypes.c_int(0)
        self._args = (
            ctypes.byref(prob),
            _P(self._vs.ctypes.data),
            _P(self._xp.ctypes.data),
            _P(self._x.ctypes.data),
            ctypes.byref(self._levels),
        )

    def solve(self, vs: Array, xp: Array) -> tuple[Array, int, int]:
        self._vs[:], self._xp[:] = vs, xp
        rc = self._fn(*self._args)
        return self._x.copy(), int(self._levels.value), int(rc)
