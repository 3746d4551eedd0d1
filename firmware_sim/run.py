"""Run a built firmware on recorded force windows: natively (host) or on QEMU (Cortex-M).

The firmware reads ``fw_in.bin`` (raw windows) and writes ``fw_out.bin``, ``fw_ticks.bin``
(per inference), ``fw_frontend_ticks.bin`` (per window: streaming its raw samples through the
front end) and ``fw_summary.bin`` in its working folder (semihosting on QEMU). Every run is bounded by a
timeout; a hung image, a fault or a missing summary is a one-line error.
"""

from __future__ import annotations

import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flapinv.errors import FlapinvError
from flapinv.firmware_sim.build import QEMU, FirmwareImage, have_qemu

FW_MAGIC = 0x464C4150
FW_SUMMARY_FIELDS: tuple[str, ...] = (
    "magic",
    "ticks_count",
    "ticks_empty",
    "ticks_cal1",
    "ticks_cal2",
    "misses",
    "skipped_ticks",
    "worst_cycles",
    "period_cycles",
    "stack_high_water",
    "bad_nonfinite",
    "bad_range",
)
CAL_N1, CAL_N2 = 1000, 101000  # spin-loop iterations of fw_main.c (2 instructions each)
ICOUNT_SHIFT = 8  # 256 ns of virtual time per instruction: many SysTick ticks per instruction
EXIT_MEANING = {
    2: "could not open its files (semihosting)",
    3: "faulted (HardFault/MemManage/BusFault/UsageFault)",
    4: "the ring buffer did not yield a window",
    5: "could not write its results",
}


@dataclass
class FirmwareRun:
    """Outputs [N, T, 3] (rad), raw ticks per inference, the firmware's summary, instructions if exact.

    ``frontend_ticks`` / ``frontend_instructions``: per window, the cost of pushing its raw
    samples through the streaming front end (ring copy, and the FIR when decimating).
    """

    outputs: np.ndarray
    ticks: np.ndarray
    summary: dict[str, int]
    instructions: np.ndarray | None
    wall_s: float
    frontend_ticks: np.ndarray | None = None
    frontend_instructions: np.ndarray | None = None


def qemu_command(image: FirmwareImage) -> list[str]:
    """qemu-system-arm for the image's machine: no display or serial, semihosting, exact instruction clock."""
    return [
        QEMU,
        "-M",
        image.budget["qemu_machine"],
        "-nographic",
        "-monitor",
        "none",
        "-serial",
        "none",
        "-semihosting-config",
        "enable=on,target=native",
        "-icount",
        f"shift={ICOUNT_SHIFT}",
        "-kernel",
        str(image.path.resolve()),
    ]


def instructions_from_ticks(ticks: np.ndarray, summary: dict[str, int]) -> np.ndarray:
    """Instructions per interval from SysTick ticks, with the firmware's spin-loop calibration
    (2 instructions per iteration) and its empty-interval offset removed."""
    span = summary["ticks_cal2"] - summary["ticks_cal1"]
    if span <= 0:
        raise FlapinvError("firmware calibration loop measured no ticks; is SysTick running on this machine?")
    net = np.maximum(ticks.astype(np.int64) - summary["ticks_empty"], 0)
    return (net * 2 * (CAL_N2 - CAL_N1) + span // 2) // span


def run_firmware(image: FirmwareImage, windows: np.ndarray, timeout_s: float = 120.0) -> FirmwareRun:
    """Stream raw ``windows`` [N, RAW_H, F] float32 through the firmware; one control tick per window."""
    if not image.fits_machine:
        raise FlapinvError(
            f"{image.path.name}: the image overflows the {image.budget.get('qemu_machine')} memory map "
            "and cannot run; see 'flapinv firmware build' for the excess"
        )
    if image.target != "host" and not have_qemu():
        raise FlapinvError(f"--target {image.target}: {QEMU} not found; install the Debian package qemu-system-arm")
    windows = np.ascontiguousarray(windows, dtype=np.float32)
    with tempfile.TemporaryDirectory(prefix="flapinv-fw-") as tmp:
        work = Path(tmp)
        (work / "fw_in.bin").write_bytes(windows.tobytes())
        cmd = [str(image.path.resolve())] if image.target == "host" else qemu_command(image)
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise FlapinvError(
                f"{image.target} firmware {image.path.name} did not finish within {timeout_s:g} s "
                "(hung or far too slow for this many windows; try --events N)"
            ) from None
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            why = EXIT_MEANING.get(proc.returncode, (proc.stderr.strip().splitlines() or ["no message"])[0])
            raise FlapinvError(f"{image.target} firmware {image.path.name} exited {proc.returncode}: {why}")
        summary_bin = work / "fw_summary.bin"
        raw = np.fromfile(summary_bin, dtype=np.uint64) if summary_bin.exists() else np.zeros(0, np.uint64)
        if len(raw) != len(FW_SUMMARY_FIELDS) or int(raw[0]) != FW_MAGIC:
            raise FlapinvError(f"{image.target} firmware {image.path.name} ended without a valid summary")
        summary = {k: int(v) for k, v in zip(FW_SUMMARY_FIELDS, raw)}
        outputs = np.fromfile(work / "fw_out.bin", dtype=np.float32)
        ticks = np.fromfile(work / "fw_ticks.bin", dtype=np.uint64)
        fe_ticks = np.fromfile(work / "fw_frontend_ticks.bin", dtype=np.uint64)
    n = summary["ticks_count"]
    if n != len(windows):
        raise FlapinvError(f"{image.target} firmware processed {n} of {len(windows)} windows")
    outputs = outputs.reshape(n, -1, 3)
    host = image.target == "host"
    insn = None if host else instructions_from_ticks(ticks, summary)
    fe_insn = None if host else instructions_from_ticks(fe_ticks, summary)
    return FirmwareRun(outputs, ticks, summary, insn, wall, fe_ticks, fe_insn)
