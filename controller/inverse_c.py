"""The exported C fp32 kernel as the loop's inverse model (ctypes), for models of the MCU class.

An ``flapinv-export`` folder carries, next to ``model_fp32.onnx``, the portable C kernel of the
same network (``c/``: ``flapinv_infer_f32`` and the decimating front end). In the 50 Hz bridge
the kernel runs a small model faster than onnxruntime does: onnxruntime's fixed cost per run
(graph executor, ~90 kernels, arena) is most of a small model's time, and it grows ~2–3× when the
caches have gone cold over the 20 ms between setpoints, where the kernel's few KiB of code and
weights do not (``benchmarks/bench_inference_backends.py`` and ``benchmarks/results/realtime/``).
For a paper-size model the kernel (even in its eight-lane form, below) is ~2.6× slower than
onnxruntime's blocked GEMMs, so :func:`choose_backend` takes the kernel only up to
:data:`C_MAX_PARAMETERS` weights.

The loop's form (:attr:`CInverse.fast`, the default) adds two host-side files of
``controller/c_src/`` to the export's C: the reference path for eight windows at once
(``flapinv_f32_lanes.c``: the window as the innermost index of every activation, so each
multiply-add of the latency-bound reference becomes one vector operation in the reference's
order; ~2.4× faster here) behind a result cache in C (``flapinv_result_cache.c``), so one C call
answers a setpoint's windows.

Exactness: each window's output has the reference's bits whatever else is in the call (the lanes
never mix; fewer than four new windows run through the reference itself), so the result cache
stays exact, and the library is built with the kernel's ``-ffp-contract=off`` (no fused
multiply-adds: ``-O3 -march=native`` gives the same bits as the kernel's ``-O2``, tested). It
matches onnxruntime within ~1e-6 rad (the export's parity report; tested here on the bridge's
windows). A window the kernel refuses (not finite, or outside the calibrated input range) comes
back as NaN, which the policy replaces by the lookup table's command and counts. Built with gcc
on first use into the flapinv cache, keyed by the sources and flags.
"""

from __future__ import annotations

import ctypes
import hashlib
import re
import shutil
from importlib import resources
from pathlib import Path

import numpy as np

from flapinv.controller.codegen import cached_library
from flapinv.controller.inverse import OnnxInverse, ResultCache
from flapinv.controller.window_c import row_keys
from flapinv.errors import FlapinvError
from flapinv.export.c_harness import FAST_FLAGS, build_shared, native_cpu

Array = np.ndarray

C_MAX_PARAMETERS = 20_000
"""Largest model (ONNX weights) the bridge's ``auto`` choice runs in C: per window, 16 per call, the
MCU preset (~4,200) takes 35 µs in the eight-lane kernel and 44 µs through onnxruntime, the
paper-size quick preset (~195,000) 371 µs and 142 µs (``bench_inference_backends.py``, dev VM)."""

LANES_C = resources.files("flapinv.controller") / "c_src" / "flapinv_f32_lanes.c"
"""The reference fp32 path for eight windows at once (each window the reference's bits), and the
reference's own batch entry."""

CACHE_C = resources.files("flapinv.controller") / "c_src" / "flapinv_result_cache.c"
"""The C backend's result cache (exact: a hit is confirmed on the window's bytes)."""


class _CacheMemory(ctypes.Structure):
    """``flapinv_cache`` of :data:`CACHE_C`: the addresses of :class:`KernelCache`'s arrays."""

    _fields_ = [
        (name, ctypes.c_long if name == "sets" else ctypes.c_void_p)
        for name in ("sets", "keys", "filled", "windows", "outputs", "status", "next", "counts")
    ]


class KernelCache:
    """The memory of the C result cache, owned here (numpy arrays, ``entries`` windows of
    ``window_shape`` float32 and ``out_size`` outputs; the pages of the windows are touched only
    when filled), with :class:`~flapinv.controller.inverse.ResultCache`'s ``hits``, ``misses``
    and ``clear``. Four entries per set, replaced oldest first."""

    WAYS = 4

    def __init__(self, entries: int, window_shape: tuple[int, ...], out_size: int) -> None:
        sets = 1 << max(0, (max(entries, self.WAYS) // self.WAYS).bit_length() - 1)
        n = sets * self.WAYS
        self.size = n
        self._arrays: dict[str, Array] = {
            "keys": np.zeros(n, dtype=np.uint64),
            "filled": np.zeros(n, dtype=np.uint8),
            "windows": np.zeros((n, *window_shape), dtype=np.float32),
            "outputs": np.zeros((n, out_size), dtype=np.float32),
            "status": np.zeros(n, dtype=np.intc),
            "next": np.zeros(sets, dtype=np.uint8),
            "counts": np.zeros(2, dtype=np.int64),
        }
        self.memory = _CacheMemory(sets, *(a.ctypes.data for a in self._arrays.values()))

    @property
    def hits(self) -> int:
        return int(self._arrays["counts"][0])

    @property
    def misses(self) -> int:
        return int(self._arrays["counts"][1])

    def clear(self) -> None:
        """Forget every entry (the hit and miss counts stay)."""
        self._arrays["filled"][:] = 0
        self._arrays["next"][:] = 0


F32_FILES = ("README.md", "flapinv.h", "flapinv_model.h", "flapinv_f32.c", "flapinv_ring.c", "flapinv_weights_f32.c")
"""The files of an export's ``c/`` that the fp32 path builds from (what a HIL fixture carries)."""


def kernel_digest(c_dir: Path) -> str:
    """sha256 over the names and bytes of the C sources and headers in ``c_dir``."""
    h = hashlib.sha256()
    for f in sorted([*Path(c_dir).glob("*.c"), *Path(c_dir).glob("*.h")]):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def kernel_dir(onnx_file: Path) -> Path | None:
    """The exported C beside an fp32 ONNX file (``c/`` with its ``flapinv_model.h``), if any."""
    c_dir = Path(onnx_file).parent / "c"
    return c_dir if (c_dir / "flapinv_model.h").is_file() else None


def kernel_dims(c_dir: Path) -> dict[str, int]:
    """The ``#define FLAPINV_<NAME> <int>`` dimensions of an export's ``flapinv_model.h``
    (``RAW_H``, ``H``, ``F``, ``T``, ``O``, …), by name without the prefix."""
    header = (Path(c_dir) / "flapinv_model.h").read_text()
    return {k: int(v) for k, v in re.findall(r"#define FLAPINV_(\w+) (\d+)\b", header)}


def _fp32_parameters(onnx_file: Path) -> int | None:
    """Number of weights (initializer elements) of an fp32 ONNX model; None for a quantized one."""
    import onnx

    model = onnx.load(str(onnx_file), load_external_data=False)
    if any(n.op_type in ("QuantizeLinear", "DequantizeLinear") for n in model.graph.node):
        return None
    return int(sum(int(np.prod(t.dims)) for t in model.graph.initializer))


def choose_backend(onnx_file: Path, backend: str) -> str:
    """``onnxruntime`` or ``c`` for ``backend`` ``auto``/``onnxruntime``/``c``: ``auto`` takes the
    C kernel when the fp32 model has its exported C beside it and at most :data:`C_MAX_PARAMETERS`
    weights and gcc is here; ``c`` without those is a one-line error."""
    if backend == "onnxruntime":
        return backend
    weights = _fp32_parameters(onnx_file) if kernel_dir(onnx_file) is not None else None
    usable = weights is not None and shutil.which("gcc") is not None
    if backend == "c":
        if not usable:
            raise FlapinvError(
                f"{onnx_file}: the C kernel backend needs the fp32 model of an flapinv-export folder with its "
                "c/ folder beside it and gcc; give the export folder or choose onnxruntime"
            )
        return "c"
    return "c" if usable and weights is not None and weights <= C_MAX_PARAMETERS else "onnxruntime"


class CInverse(OnnxInverse):
    """An fp32 export run by its C kernel (contract and checks of :class:`OnnxInverse`, read from
    the ONNX file beside ``c/``); ``predict`` [B, H, F] → [B, 3] rad, new windows in one C call."""

    backend_used = "c"

    def __init__(self, path: Path, fast: bool = True) -> None:
        super().__init__(path)
        self.fast = fast
        """The eight-lane kernel behind the C result cache (:data:`CACHE_C`); False: the reference
        kernel, window by window, behind the Python :class:`ResultCache`."""
        c_dir = kernel_dir(self._path)
        if c_dir is None:
            raise FlapinvError(f"{self._path}: no exported C (c/flapinv_model.h) beside it; re-export the run")
        header = (c_dir / "flapinv_model.h").read_text()
        run = re.search(r"source run sha256: ([0-9a-f]{64})", header)
        if run is None or run.group(1) != self._source_run:
            raise FlapinvError(
                f"{c_dir}: its C was exported from another run than {self._path.name} "
                "(source run sha256 differs); copy the export folder as flapinv-export wrote it"
            )
        self._c_dir = c_dir
        self._dims = kernel_dims(c_dir)
        if self._dims.get("RAW_H") != self.info.feature_win:
            raise FlapinvError(
                f"{c_dir}: FLAPINV_RAW_H {self._dims.get('RAW_H')} is not the model's feature_win "
                f"{self.info.feature_win}; copy the export folder as flapinv-export wrote it"
            )
        self.batched = True

    def load(self) -> None:
        """Build (or find in the cache) the kernel's shared library with the batch entry points."""
        sources = {"lanes": LANES_C.read_text(), "cache": CACHE_C.read_text()}
        key = "\n".join([*sources.values(), kernel_digest(self._c_dir), *FAST_FLAGS, native_cpu()]).encode()

        def build(part: Path) -> None:
            files = [part.with_name(f"{part.name}.{name}.c") for name in sources]
            for f, text in zip(files, sources.values(), strict=True):
                f.write_text(text)
            try:
                build_shared(self._c_dir, part, extra=(*FAST_FLAGS, *map(str, files)))
            finally:
                for f in files:
                    f.unlink(missing_ok=True)

        lib = ctypes.CDLL(str(cached_library("flapinv_kernel_f32", key, build)))
        p = ctypes.c_void_p
        for name in ("flapinv_batch_f32", "flapinv_batch_f32_lanes"):
            fn = getattr(lib, name)
            fn.argtypes = [p, ctypes.c_long, p, p]
            fn.restype = None
        cached = lib.flapinv_cached_f32
        cached.argtypes = [ctypes.POINTER(_CacheMemory), p, p, p, p, p, p, p, p, ctypes.c_long]
        cached.restype = None
        self._reference = lib.flapinv_batch_f32
        self._fn = lib.flapinv_batch_f32_lanes if self.fast else self._reference
        self._cached = cached
        rows, steps = self.max_batch, self._dims["T"]
        shape = (self.info.feature_win, len(self.info.force_channels))
        self._x = np.zeros((rows, *shape), dtype=np.float32)
        self._y = np.zeros((rows, steps, 3), dtype=np.float32)
        self._status = np.zeros(rows, dtype=np.intc)
        if self.fast:
            self.cache: ResultCache | KernelCache = KernelCache(self.cache.size, shape, steps * 3)
        self._buffers: tuple[dict[str, Array], tuple[int, ...]] | None = None

    def _work(self, n: int) -> tuple[dict[str, Array], tuple[int, ...]]:
        """The C call's buffers for at least ``n`` windows (made once, grown when needed) and the
        addresses it takes (keys, out, status, scratch, todo, result, codes)."""
        if self._buffers is None or len(self._buffers[0]["keys"]) < n:
            size = max(n, self.max_batch)
            shape, steps = self._x.shape[1:], self._y.shape[1:]
            work = {
                "keys": np.zeros(size, dtype=np.uint64),
                "out": np.zeros((size, *steps), dtype=np.float32),
                "status": np.zeros(size, dtype=np.intc),
                "scratch": np.zeros((size, *shape), dtype=np.float32),
                "todo": np.zeros(size, dtype=np.int_),
                "result": np.zeros((size, *steps), dtype=np.float32),
                "codes": np.zeros(size, dtype=np.intc),
            }
            self._buffers = work, tuple(a.ctypes.data for a in work.values())
        return self._buffers

    def predict(self, windows: Array, keys: list[int] | None = None) -> Array:
        """[B, H, F] raw windows → [B, 3] rad: the cache and the new windows' runs in one C call
        (the Python cache of :class:`OnnxInverse` when not :attr:`fast`)."""
        if not self.fast or not self._ready():
            return super().predict(windows, keys)
        x = np.ascontiguousarray(windows, dtype=np.float32)
        n = len(x)
        if x.shape[1:] != self._x.shape[1:]:
            raise FlapinvError(f"{self._path}: windows of shape {x.shape[1:]}, the model takes {self._x.shape[1:]}")
        work, at = self._work(n)
        work["keys"][:n] = row_keys(x) if keys is None else keys
        self._cached(ctypes.byref(self.cache.memory), x.ctypes.data, *at, n)
        out, status = work["out"][:n], work["status"][:n]
        pred = out[:, 0].astype(np.float64)
        pred[status != 0] = np.nan
        return pred

    def _ready(self) -> bool:
        return hasattr(self, "_fn")

    def _run(self, windows: list[Array]) -> Array:
        n = self._fill(windows)
        self._fn(self._x.ctypes.data, n, self._y.ctypes.data, self._status.ctypes.data)
        out = self._y[:n, 0].astype(np.float64)
        out[self._status[:n] != 0] = np.nan
        return out
