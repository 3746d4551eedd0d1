"""glibc malloc settings of a training process: keep freed memory instead of returning it.

By default glibc hands every freed block above its mmap threshold (128 KiB, rising to at most
32 MiB) back to the system, so every training step of the 512-step models faults its large
activations back in page by page; on this project's VMs a fault costs several microseconds
(``benchmarks/bench_train.py`` measures the effect). ``flapinv train`` raises the two thresholds
in its own process through ``mallopt``, as :data:`flapinv.train.distributed.WORKER_MALLOC_ENV`
does for ``--nproc`` workers. The process then keeps its peak footprint (a few hundred MB).
"""

from __future__ import annotations

import ctypes
import os

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 1 << 30
TRIM_THRESHOLD = (1 << 31) - 1  # mallopt takes a C int
OPT_OUT = "FLAPINV_MALLOC"  # "system": leave glibc's defaults


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds in this process; False where nothing was changed.

    Skipped outside glibc, when the environment sets ``MALLOC_MMAP_THRESHOLD_`` or
    ``MALLOC_TRIM_THRESHOLD_`` itself, or when ``FLAPINV_MALLOC=system``.
    """
    if os.environ.get(OPT_OUT) == "system":
        return False
    if any(k in os.environ for k in ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the C library this interpreter runs on
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
