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

import os
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np

from flapinv.errors import FlapinvError

Array = np.ndarray

HARNESS_C = r"""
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
    conic = ca.conic(f"{name}_daqp", "daqp", {"h": ca.Sparsity.dense(n_vars, n_vars),
                                               "a": ca.Sparsity.dense(0, n_vars)}, {"error_on_fail": False})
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


def _compile(sources: list[Path], out: Path, extra: list[str]) -> None:
    root = Path(ca.__file__).parent
    cmd = ["gcc", "-O2", *map(str, sources), "-I", str(root / "include"), "-I", str(root / "include" / "daqp"),
           "-L", str(root), "-ldaqp", f"-Wl,-rpath,{root}", "-lm", "-o", str(out), *extra]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode:
        raise FlapinvError(f"compiling the generated allocator failed: {done.stderr.strip().splitlines()[-1]}")


def time_c(problems: list[tuple[Array, Array, Array, Array]], work: Path, reps: int = 50) -> tuple[Array, Array]:
    """Solve ``problems`` (H, g, lbx, ubx) in generated C: answers [n, m] and ns per solve [n]."""
    m = len(problems[0][1])
    name = "flapinv_alloc_qp"
    src = generate(m, work, name)
    harness = Path(work) / "harness.c"
    harness.write_text(HARNESS_C.replace("NAME", name))
    exe = Path(work) / "harness"
    _compile([src, harness], exe, [])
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
    return raw[: n * m].reshape(n, m), raw[n * m:]
