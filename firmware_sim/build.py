"""Build the exported C kernel into the flapinv firmware for the host or an emulated Cortex-M.

One image per (target, path): the int8 or the fp32 inference path is selected at compile time
and the other is dropped by ``--gc-sections``, so flash and RAM are those of what would ship.
Cortex-M images are linked for the QEMU machine's memory map; an image that overflows it is
relinked with oversized regions only to measure it, and the budget check then names the excess.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from flapinv.errors import FlapinvError
from flapinv.export.c_harness import ARM_CC, ARM_SIZE, KERNEL_FLAGS, run_tool

TARGETS: tuple[str, ...] = ("host", "cortex-m4", "cortex-m7")
PATHS: tuple[str, ...] = ("int8", "fp32")
QEMU = "qemu-system-arm"
COMMON_FLAGS = (*KERNEL_FLAGS, "-ffunction-sections", "-fdata-sections")
STACK_RESERVE = 8192
REQUIRED_C = ("flapinv.h", "flapinv_model.h", "flapinv_f32.c", "flapinv_ring.c", "flapinv_weights_f32.c")
INT8_C = ("flapinv_s8.c", "flapinv_weights_s8.c")
S8_KERNELS: tuple[str, ...] = ("auto", "fast", "ref")
S8_FAST_C = "flapinv_s8_fast.c"
DSP_TARGETS = ("cortex-m4", "cortex-m7")  # cores with the Arm DSP extension (SMLAD, SXTB16, SSAT)
EXCEPTION_FRAME_FP = 104  # bytes an exception stacks with the FP context (ARMv7-M, lazy stacking reserved)


@dataclass
class FirmwareImage:
    """A built firmware: where it is, what it was built for, and its memory figures."""

    path: Path
    target: str
    path_kind: str
    export_dir: Path
    control_hz: float
    budget: dict[str, Any]
    sizes: dict[str, int] = field(default_factory=dict)
    stack: dict[str, Any] = field(default_factory=dict)
    fits_machine: bool = True
    s8_kernel: str = "ref"


def package_dir() -> Path:
    """The installed firmware_sim folder (C sources, linker scripts, budgets)."""
    return Path(str(resources.files("flapinv.firmware_sim")))


def load_budgets(path: Path | None = None) -> dict[str, Any]:
    """``budgets.toml``: control defaults and per-target clock, memory and CPI assumption."""
    src = path or package_dir() / "budgets.toml"
    try:
        return tomllib.loads(Path(src).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise FlapinvError(f"{src}: cannot read the firmware budgets ({exc}); fix or restore the file") from None


def target_budget(target: str, budgets: dict[str, Any] | None = None) -> dict[str, Any]:
    """The budget table of ``target``; unknown targets are a one-line error."""
    if target not in TARGETS:
        raise FlapinvError(f"--target {target}: unknown target; choose one of {', '.join(TARGETS)}")
    b = budgets or load_budgets()
    return dict(b["targets"][target], **{"control": b["control"]})


def check_export(export_dir: Path, path_kind: str) -> Path:
    """The export's ``c/`` folder, after checking it holds the kernel for ``path_kind``."""
    if path_kind not in PATHS:
        raise FlapinvError(f"--path {path_kind}: unknown inference path; choose one of {', '.join(PATHS)}")
    c_dir = Path(export_dir) / "c"
    needed = REQUIRED_C + (INT8_C if path_kind == "int8" else ())
    missing = [n for n in needed if not (c_dir / n).is_file()]
    if missing:
        hint = (
            "re-export with 'flapinv-export --int8'"
            if set(missing) <= set(INT8_C)
            else "give an OUT_DIR written by 'flapinv-export'"
        )
        raise FlapinvError(f"{export_dir}: no C artifacts for the {path_kind} path (missing c/{missing[0]}); {hint}")
    from flapinv.export.cost_model import ModelDims

    ModelDims.from_header(c_dir / "flapinv_model.h")  # a damaged header is refused before anything is built
    return c_dir


def have_arm_toolchain() -> bool:
    return shutil.which(ARM_CC) is not None and shutil.which(ARM_SIZE) is not None


def have_qemu() -> bool:
    return shutil.which(QEMU) is not None


def resolve_s8_kernel(c_dir: Path, target: str, s8_kernel: str = "auto") -> str:
    """The int8 kernel an image gets: ``fast`` (flapinv_s8_fast.c) or ``ref`` (flapinv_s8.c).

    ``auto`` is what the C chooses by itself: the fast path where the core has the DSP
    extension (Cortex-M4F/M7), the reference elsewhere (host). ``fast`` on the host runs the
    fast path's portable emulation. An export older than the fast path only has ``ref``.
    """
    if s8_kernel not in S8_KERNELS:
        raise FlapinvError(f"--s8-kernel {s8_kernel}: unknown int8 kernel; choose one of {', '.join(S8_KERNELS)}")
    has_fast = (Path(c_dir) / S8_FAST_C).is_file()
    if s8_kernel == "fast" and not has_fast:
        raise FlapinvError(f"--s8-kernel fast: {c_dir} has no {S8_FAST_C}; re-export with this flapinv-export")
    if s8_kernel == "auto":
        return "fast" if has_fast and target in DSP_TARGETS else "ref"
    return s8_kernel


def _defines(
    path_kind: str, control_hz: float, budget: dict[str, Any], host: bool, s8_kernel: str = "ref"
) -> list[str]:
    cpi_milli = int(round(float(budget.get("cpi", 1.0)) * 1000))
    return [
        f"-DFW_INT8={1 if path_kind == 'int8' else 0}",
        f"-DFW_CONTROL_HZ={int(round(control_hz))}",
        f"-DFW_CLOCK_HZ={int(budget['clock_hz'])}",
        f"-DFW_CPI_MILLI={cpi_milli}",
        f"-DFW_HOST={int(host)}",
        f"-DFLAPINV_S8_FAST={1 if s8_kernel == 'fast' else 0}",
    ]


def build_firmware(
    export_dir: Path,
    target: str,
    out_dir: Path,
    path_kind: str = "int8",
    control_hz: float | None = None,
    s8_kernel: str = "auto",
) -> FirmwareImage:
    """Compile and link the firmware for ``target`` into ``out_dir``; returns the image with its figures.

    ``s8_kernel`` picks the int8 kernel compiled in (see :func:`resolve_s8_kernel`)."""
    budget = target_budget(target)
    c_dir = check_export(export_dir, path_kind)
    kind = resolve_s8_kernel(c_dir, target, s8_kernel)
    rate = float(control_hz if control_hz is not None else budget["control"]["rate_hz"])
    if not (math.isfinite(rate) and 1.0 <= rate <= 1e6):
        raise FlapinvError(f"--control-hz {rate:g}: the control rate must be a finite number in [1, 1e6] Hz")
    out = Path(out_dir)
    created = [d for d in (out, *out.parents) if not d.exists()]
    out.mkdir(parents=True, exist_ok=True)
    try:
        return _build_into(out, export_dir, target, path_kind, budget, c_dir, kind, rate)
    except BaseException:
        for d in created:  # a failed build leaves no folder it made
            shutil.rmtree(d, ignore_errors=True)
        raise


def _build_into(
    out: Path,
    export_dir: Path,
    target: str,
    path_kind: str,
    budget: dict[str, Any],
    c_dir: Path,
    kind: str,
    rate: float,
) -> FirmwareImage:
    """The compile and link steps of :func:`build_firmware` into the existing folder ``out``."""
    fw = package_dir()
    kernel = sorted(str(p) for p in c_dir.glob("*.c"))
    includes = ["-I", str(c_dir), "-I", str(fw / "src")]
    if target == "host":
        cc = shutil.which("gcc") or shutil.which("cc")
        if cc is None:
            raise FlapinvError("--target host: no C compiler (gcc) found; install gcc")
        exe = out / "firmware-host"
        run_tool(
            [
                cc,
                *COMMON_FLAGS,
                *_defines(path_kind, rate, budget, True, kind),
                *includes,
                *kernel,
                str(fw / "src" / "fw_main.c"),
                str(fw / "src" / "hal_host.c"),
                "-o",
                str(exe),
                "-lm",
            ],
            f"host firmware build of {export_dir}",
        )
        return FirmwareImage(exe, target, path_kind, Path(export_dir), rate, budget, s8_kernel=kind)
    if not have_arm_toolchain():
        raise FlapinvError(
            f"--target {target}: {ARM_CC} not found; install gcc-arm-none-eabi and libnewlib-arm-none-eabi"
        )
    elf = out / f"firmware-{target}-{path_kind}.elf"
    for old in out.glob("*.su"):
        old.unlink()
    for old in out.glob("*.ci"):
        old.unlink()
    sources = [
        *kernel,
        str(fw / "src" / "fw_main.c"),
        str(fw / "src" / "hal_cortexm.c"),
        str(fw / "targets" / "startup_cortexm.c"),
    ]
    objs = []
    for src in sources:
        obj = out / (Path(src).stem + ".o")
        run_tool(
            [
                ARM_CC,
                *COMMON_FLAGS,
                *budget["cflags"],
                "-fstack-usage",
                "-fcallgraph-info=su",
                *_defines(path_kind, rate, budget, False, kind),
                *includes,
                "-c",
                src,
                "-o",
                str(obj),
            ],
            f"{target} build of {Path(src).name}",
        )
        objs.append(str(obj))
    link = [
        ARM_CC,
        *budget["cflags"],
        "-nostartfiles",
        "-nostdlib",
        "-Wl,--gc-sections",
        f"-Wl,--defsym=FW_STACK_SIZE={STACK_RESERVE}",
        "-L",
        str(fw / "targets"),
        *objs,
        "-lm",
        "-lc",
        "-lgcc",
    ]
    proc = subprocess.run(
        [*link, "-T", str(fw / "targets" / budget["linker_script"]), "-o", str(elf)], capture_output=True, text=True
    )
    fits_machine = proc.returncode == 0
    if not fits_machine:
        if "overflowed" not in proc.stderr:
            first = proc.stderr.strip().splitlines()
            raise FlapinvError(f"{target} link of {export_dir} failed: {first[0] if first else 'unknown error'}")
        run_tool([*link, "-T", str(fw / "targets" / "measure.ld"), "-o", str(elf)], f"{target} measuring link")
    img = FirmwareImage(
        elf, target, path_kind, Path(export_dir), rate, budget, fits_machine=fits_machine, s8_kernel=kind
    )
    img.sizes = elf_sizes(elf)
    img.stack = worst_case_stack(out)
    return img


def elf_sizes(elf: Path) -> dict[str, int]:
    """Section sizes from ``arm-none-eabi-size -A``.

    flash = vectors + code + constants + the .data image; RAM = .data + .bss + the reserved stack.
    """
    proc = run_tool([ARM_SIZE, "-A", str(elf)], f"{ARM_SIZE} of {elf.name}")
    sec: dict[str, int] = {}
    for line in proc.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sec[parts[0]] = int(parts[1])
    flash = sum(sec.get(k, 0) for k in (".isr_vector", ".text", ".rodata", ".ARM.exidx", ".data"))
    ram = sum(sec.get(k, 0) for k in (".data", ".bss", ".stack"))
    return {
        "text": sec.get(".text", 0) + sec.get(".isr_vector", 0),
        "rodata": sec.get(".rodata", 0),
        "data": sec.get(".data", 0),
        "bss": sec.get(".bss", 0),
        "stack_reserved": sec.get(".stack", 0),
        "flash": flash,
        "ram": ram,
    }


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "[^"]*?\\n[^"]*?\\n(\d+) bytes \(([^)]*)\)')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')


def worst_case_stack(obj_dir: Path, root: str = "reset_c") -> dict[str, Any]:
    """Worst-case stack from the ``-fstack-usage``/``-fcallgraph-info=su`` call graph.

    Deepest path from ``root`` (frame sizes summed), plus the SysTick handler's frame and an
    exception frame with FP context (an interrupt can land at the deepest point). Functions
    without a frame record (libm/libc) are listed as ``unaccounted``; a dynamic frame or a
    cycle makes the bound ``bounded: false``.
    """
    frames: dict[str, int] = {}
    dynamic: set[str] = set()
    calls: dict[str, set[str]] = {}
    for ci in sorted(Path(obj_dir).glob("*.ci")):
        text = ci.read_text()
        for name, size, kind in _NODE.findall(text):
            frames[name] = max(frames.get(name, 0), int(size))
            if "dynamic" in kind and "bounded" not in kind:
                dynamic.add(name)
        for src, dst in _EDGE.findall(text):
            calls.setdefault(src, set()).add(dst)
    unaccounted: set[str] = set()
    cyclic = False

    def depth(fn: str, path: tuple[str, ...]) -> tuple[int, tuple[str, ...]]:
        nonlocal cyclic
        if fn in path:
            cyclic = True
            return 0, ()
        if fn not in frames:
            unaccounted.add(fn)
        best = 0
        best_path: tuple[str, ...] = ()
        for callee in sorted(calls.get(fn, ())):  # sorted: a tie keeps the same path in every run
            d, p = depth(callee, path + (fn,))
            if d > best:
                best, best_path = d, p
        return frames.get(fn, 0) + best, (fn, *best_path)

    main_bytes, chain = depth(root, ())
    isr_bytes = frames.get("SysTick_Handler", 0) + EXCEPTION_FRAME_FP
    return {
        "worst_case_bytes": main_bytes + isr_bytes,
        "main_path_bytes": main_bytes,
        "interrupt_bytes": isr_bytes,
        "deepest_path": list(chain),
        "largest_frame": max(frames.items(), key=lambda kv: kv[1], default=("", 0)),
        "unaccounted": sorted(unaccounted),
        "bounded": not cyclic and not (dynamic & set(chain)),
    }
