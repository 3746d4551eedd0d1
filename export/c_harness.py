"""Build and run the exported C: host shared library (ctypes), sanitizer harness, Cortex-M4F check.

The host build uses exactly the warning flags the kernel promises
(``-std=c99 -Wall -Wextra -Werror -pedantic``) plus ``-ffp-contract=off`` for the int8
path's float boundary steps; a compile error is a bug in the emitter and is raised.
"""

from __future__ import annotations

import ctypes
import hashlib
import platform
import shutil
import subprocess
import tempfile
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np

from flapinv.errors import FlapinvError

# The one set of C flags for the exported kernel, used here and by flapinv.firmware_sim.build.
WARN_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
KERNEL_FLAGS = (*WARN_FLAGS, "-O2", "-ffp-contract=off")  # no FMA contraction: bit-exact float steps
HOST_FLAGS = KERNEL_FLAGS
ARM_FLAGS = (*KERNEL_FLAGS, "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
ARM_CC = "arm-none-eabi-gcc"
ARM_SIZE = "arm-none-eabi-size"
FAST_FLAGS = ("-O3", "-march=native")


@cache
def native_cpu() -> str:
    """A tag of what ``-march=native`` compiles for here (the CPU's model and feature flags), for
    the cache keys of libraries built with :data:`FAST_FLAGS`: a cache shared between machines
    never hands one CPU a build for another."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine()
    keys = ("model name", "flags", "Features")
    lines = {ln.split(":", 1)[1].strip() for ln in info.splitlines() if ln.startswith(keys)}
    return hashlib.sha256("\n".join(sorted(lines)).encode()).hexdigest()[:16]


def have_compiler(cc: str = "gcc") -> bool:
    return shutil.which(cc) is not None


def run_tool(cmd: list[str], what: str) -> subprocess.CompletedProcess:
    """Run a compiler or binutils command; a non-zero exit is a one-line :class:`FlapinvError` with
    the tool's first error line and the fix."""
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        lines = (proc.stderr or proc.stdout).strip().splitlines()
        errors = [ln for ln in lines if "error" in ln] or lines
        first = errors[0].strip() if errors else f"exit {proc.returncode}"
        raise FlapinvError(
            f"{what} failed: {first}; the export's C does not build as written by flapinv-export (re-export the run)"
        )
    return proc


def sources(c_dir: Path) -> list[str]:
    return sorted(str(p) for p in Path(c_dir).glob("*.c"))


def build_shared(c_dir: Path, lib: Path, cc: str = "gcc", extra: tuple[str, ...] = ()) -> Path:
    """Compile every ``.c`` of ``c_dir`` into a shared library for ctypes."""
    run_tool(
        [cc, *HOST_FLAGS, *extra, "-fPIC", "-shared", "-I", str(c_dir), *sources(c_dir), "-o", str(lib), "-lm"],
        f"host C build of {c_dir}",
    )
    return lib


def build_harness(c_dir: Path, exe: Path, cc: str = "gcc", extra: tuple[str, ...] = ()) -> Path:
    """Compile the kernel with the file-based test harness into an executable."""
    harness = resources.files("flapinv.export") / "c_src" / "harness" / "harness_main.c"
    with resources.as_file(harness) as main:
        run_tool(
            [cc, *HOST_FLAGS, *extra, "-I", str(c_dir), *sources(c_dir), str(main), "-o", str(exe), "-lm"],
            f"C harness build of {c_dir}",
        )
    return exe


def run_harness(
    exe: Path, mode: str, windows: np.ndarray, out_shape: tuple[int, int], env: dict[str, str] | None = None
) -> np.ndarray:
    """Run ``windows`` [N, H, F] through the harness executable in ``mode`` (f32, s8, ring)."""
    with tempfile.TemporaryDirectory(prefix="flapinv-harness-") as tmp:
        src, dst = Path(tmp) / "in.bin", Path(tmp) / "out.bin"
        src.write_bytes(np.ascontiguousarray(windows, dtype=np.float32).tobytes())
        proc = subprocess.run(
            [str(exe), mode, str(src), str(dst), str(len(windows))], capture_output=True, text=True, env=env
        )
        if proc.returncode != 0:
            raise FlapinvError(f"C harness {mode} exited {proc.returncode}: {proc.stderr.strip()[:500]}")
        return np.frombuffer(dst.read_bytes(), dtype=np.float32).reshape(len(windows), *out_shape)


class CKernel:
    """The exported kernel loaded through ctypes (one process with PyTorch and onnxruntime)."""

    def __init__(self, lib: Path, window_shape: tuple[int, int], out_shape: tuple[int, int]) -> None:
        self.lib = ctypes.CDLL(str(lib))
        self.window_shape = window_shape
        self.out_shape = out_shape
        ptr = ctypes.POINTER(ctypes.c_float)
        self._fns = {}
        for mode in ("f32", "s8"):
            fn = getattr(self.lib, f"flapinv_infer_{mode}", None)
            if fn is not None:
                fn.argtypes = [ptr, ptr]
                fn.restype = ctypes.c_int
                self._fns[mode] = fn
        self._out = np.zeros(out_shape, dtype=np.float32)
        self.last_status = 0

    def has(self, mode: str) -> bool:
        return mode in self._fns

    def infer_one(self, mode: str, window: np.ndarray) -> np.ndarray:
        """One window [H, F] float32 (C-contiguous) → [T, O]; the kernel's status is kept in
        ``last_status`` (nonzero: the previous output is returned again, as the kernel holds it)."""
        ptr = ctypes.POINTER(ctypes.c_float)
        self.last_status = int(self._fns[mode](window.ctypes.data_as(ptr), self._out.ctypes.data_as(ptr)))
        return self._out.copy()

    def infer_raw(self, mode: str, raw: np.ndarray) -> np.ndarray:
        """Raw windows [N, RAW_H, F] float32 in model order → [N, T, O]: the batch front end
        (``flapinv_frontend_window``) then the inference, per window (a decimating model takes
        its model-rate window, not the raw one)."""
        ptr = ctypes.POINTER(ctypes.c_float)
        front = self.lib.flapinv_frontend_window
        front.argtypes, front.restype = [ptr, ptr], None
        w = np.ascontiguousarray(raw, dtype=np.float32)
        window = np.zeros(self.window_shape, dtype=np.float32)
        out = np.zeros((len(w), *self.out_shape), dtype=np.float32)
        for i in range(len(w)):
            front(w[i].ctypes.data_as(ptr), window.ctypes.data_as(ptr))
            out[i] = self.infer_one(mode, window)
        return out

    def status(self, window: np.ndarray) -> int:
        """``flapinv_check_window`` of one window [H, F]: 0 ok, 1 not finite, 2 outside the calibrated range."""
        ptr = ctypes.POINTER(ctypes.c_float)
        fn = self.lib.flapinv_check_window
        fn.argtypes, fn.restype = [ptr], ctypes.c_int
        return int(fn(np.ascontiguousarray(window, dtype=np.float32).ctypes.data_as(ptr)))

    def infer(self, mode: str, windows: np.ndarray) -> np.ndarray:
        """Windows [N, H, F] → [N, T, O]."""
        w = np.ascontiguousarray(windows, dtype=np.float32)
        return (
            np.stack([self.infer_one(mode, w[i]) for i in range(len(w))])
            if len(w)
            else np.zeros((0, *self.out_shape), np.float32)
        )


def compile_arm(c_dir: Path, obj_dir: Path) -> dict[str, int]:
    """Cortex-M4F compile check of every ``.c``; returns section sizes summed over objects.

    Keys: ``text`` (code), ``rodata`` (constants = weights in flash), ``bss`` + ``data``
    (static RAM), from ``arm-none-eabi-size -A``.
    """
    obj_dir.mkdir(parents=True, exist_ok=True)
    objs = []
    for src in sources(c_dir):
        obj = obj_dir / (Path(src).stem + ".o")
        run_tool([ARM_CC, *ARM_FLAGS, "-I", str(c_dir), "-c", src, "-o", str(obj)], f"Cortex-M4F build of {src}")
        objs.append(obj)
    sizes = {"text": 0, "rodata": 0, "data": 0, "bss": 0}
    size_tool = shutil.which(ARM_SIZE)
    if size_tool is None:
        return sizes
    for obj in objs:
        proc = subprocess.run([size_tool, "-A", str(obj)], capture_output=True, text=True, check=True)
        for line in proc.stdout.splitlines():
            parts = line.split()
            if len(parts) >= 2 and parts[1].isdigit():
                name = parts[0]
                for key in sizes:
                    if name == f".{key}" or name.startswith(f".{key}."):
                        sizes[key] += int(parts[1])
    return sizes
