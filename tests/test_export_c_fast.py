"""The fast int8 kernel (flapinv_s8_fast.c) beside the reference (flapinv_s8.c).

Both are bit-identical to the numpy golden model: on the host (the fast path through its portable
emulation of SMLAD/SXTB16/SSAT, same data layout) and as firmware on emulated Cortex-M4F and M7
(the DSP instructions and the hand-written FC passes). The 32-bit requantization is checked
against golden.rq for every shift, and the fast path's instructions per MAC on the M4F are pinned.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from flapinv.errors import FlapinvError
from flapinv.export import c_emitter, c_harness, cost_model, golden
from flapinv.export.int8_model import RQ_LIMIT, quantize_multiplier
from flapinv.firmware_sim import build as fw_build
from flapinv.firmware_sim.build import build_firmware, have_arm_toolchain, have_qemu, resolve_s8_kernel
from flapinv.firmware_sim.run import qemu_command, run_firmware

needs_gcc = pytest.mark.skipif(not c_harness.have_compiler("gcc"), reason="no host C compiler")
needs_qemu = pytest.mark.skipif(
    not (have_arm_toolchain() and have_qemu()), reason="arm-none-eabi-gcc or qemu-system-arm not installed"
)
ARM_TARGETS = ("cortex-m4", "cortex-m7")
KERNELS = ("ref", "fast")

# (model_args, feature_win, fs, target_win); odd widths exercise padded rows and leftover rows.
VARIANTS = {
    "asl_h32": (
        {
            "enc_embedding_size": 10,
            "enc_hidden_size": 32,
            "dec_embedding_size": 10,
            "dec_hidden_size": 32,
            "asl": {"freq_threshold": 210.0},
        },
        51,
        500.0,
        1,
    ),
    "per_bin_freqs_nyquist_t3": (
        {
            "enc_embedding_size": 6,
            "enc_hidden_size": 13,
            "dec_embedding_size": 7,
            "dec_hidden_size": 11,
            "asl": {"per_freq_layer": True, "use_freqs": True, "freq_threshold": 0},
        },
        37,
        1000.0,
        3,
    ),
    "no_gate_no_skip_t2": (
        {
            "enc_embedding_size": 5,
            "enc_hidden_size": 12,
            "dec_embedding_size": 5,
            "dec_hidden_size": 9,
            "asl": {"gate": False, "skip": False},
        },
        41,
        1000.0,
        2,
    ),
    "no_asl": (
        {
            "enc_embedding_size": 6,
            "enc_hidden_size": 14,
            "dec_embedding_size": 3,
            "dec_hidden_size": 10,
            "use_asl": False,
        },
        30,
        1000.0,
        1,
    ),
}
# The MCU-size model (x10 decimated bench-air window, hidden 32): <= 3 instructions/MAC on the M4F.
H32 = "asl_h32"
MAX_INSN_PER_MAC_M4_H32 = 3.0


class Export:
    """An untrained model exported to C, its integer model and test windows (with extreme ones)."""

    def __init__(self, name: str, root: Path, n_windows: int = 6) -> None:
        args, win, fs, t_out = VARIANTS[name]
        self.root = root
        self.deployed, self.int_model, w = cost_model.build_untrained_export(
            root, args, win, target_win=t_out, fs=fs, n_windows=n_windows
        )
        wild = w[np.arange(4) % len(w)].copy()
        wild[0] *= 1e6
        wild[1] = np.nan
        wild[2] = -np.inf
        wild[3] *= -1e6
        self.windows = np.concatenate([w, wild]).astype(np.float32)
        # the C API refuses the non-finite windows and holds its last output (any finite value is
        # accepted here: an untrained export has no calibrated range, so the huge ones saturate)
        status = golden.window_status(self.windows, *c_emitter.input_range(None, self.windows.shape[-1]))
        assert status.tolist()[-4:] == [0, 1, 1, 0]
        self.golden = golden.held_outputs(golden.run_int8(self.int_model, self.windows), status)
        self.dims = cost_model.ModelDims.from_int_model(self.int_model)
        self.out_shape = (t_out, 3)


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def export(request, tmp_path_factory) -> Export:
    return Export(request.param, tmp_path_factory.mktemp(request.param))


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.array_equal(a.view(np.uint32), b.view(np.uint32)))


@pytest.mark.slow
@needs_gcc
@pytest.mark.parametrize("kernel", KERNELS)
def test_host_kernels_are_bit_identical_to_golden(export: Export, kernel: str, tmp_path: Path) -> None:
    lib = c_harness.build_shared(
        export.root / "c", tmp_path / f"lib-{kernel}.so", extra=(f"-DFLAPINV_S8_FAST={int(kernel == 'fast')}",)
    )
    k = c_harness.CKernel(lib, export.windows.shape[1:], export.out_shape)
    assert _same_bits(k.infer("s8", export.windows), export.golden)


@pytest.mark.slow
@needs_gcc
def test_fast_path_is_clean_under_sanitizers(tmp_path: Path) -> None:
    e = Export("per_bin_freqs_nyquist_t3", tmp_path / "e", n_windows=3)
    exe = c_harness.build_harness(
        e.root / "c",
        tmp_path / "harness",
        extra=("-DFLAPINV_S8_FAST=1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all"),
    )
    env = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0", "UBSAN_OPTIONS": "halt_on_error=1", "PATH": "/usr/bin"}
    out = c_harness.run_harness(exe, "s8", e.windows, e.out_shape, env=env)
    assert _same_bits(out, e.golden)


def test_32_bit_requantization_equals_golden_rq_for_every_shift() -> None:
    """((floor(acc*m / 2^32) >> (s - 33)) + 1) >> 1, SSAT #29, is golden.rq for s >= 33."""
    rng = np.random.default_rng(0)
    acc = np.concatenate([rng.integers(-(2**31), 2**31, 4000), [-(2**31), 2**31 - 1, -1, 0, 1]]).astype(np.int64)
    for s in range(33, 63):
        m = rng.integers(2**30, 2**31, acc.size)
        hi = (acc * m) >> 32
        fast = np.clip(((hi >> (s - 33)) + 1) >> 1, -RQ_LIMIT, RQ_LIMIT - 1)
        assert np.array_equal(fast, golden.rq(acc, m, s)), s


def test_golden_requantization_saturates_to_the_ssat29_range() -> None:
    m, s = quantize_multiplier(0.5)
    big = np.array([2**31 - 1, -(2**31)], dtype=np.int64)
    assert golden.rq(big, m, s - 8).tolist() == [RQ_LIMIT - 1, -RQ_LIMIT]


def test_auto_kernel_is_fast_on_dsp_cores_only(tmp_path: Path) -> None:
    c = tmp_path / "c"
    c.mkdir()
    (c / "flapinv_s8.c").write_text("")
    assert resolve_s8_kernel(c, "cortex-m4") == "ref"  # an export without the fast kernel
    with pytest.raises(FlapinvError, match="re-export"):
        resolve_s8_kernel(c, "cortex-m4", "fast")
    (c / fw_build.S8_FAST_C).write_text("")
    assert [resolve_s8_kernel(c, t) for t in ("host", "cortex-m4", "cortex-m7")] == ["ref", "fast", "fast"]
    assert resolve_s8_kernel(c, "host", "fast") == "fast" and resolve_s8_kernel(c, "cortex-m4", "ref") == "ref"


@pytest.mark.slow
@needs_qemu
@pytest.mark.parametrize("target", ARM_TARGETS)
def test_firmware_kernels_are_bit_identical_to_golden(export: Export, target: str, tmp_path: Path) -> None:
    counts = {}
    for kernel in KERNELS:
        img = build_firmware(export.root, target, tmp_path / kernel, "int8", s8_kernel=kernel)
        assert img.s8_kernel == kernel
        run = run_firmware(img, export.windows, timeout_s=120)
        assert _same_bits(run.outputs, export.golden), f"{target} {kernel}"
        counts[kernel] = int(run.instructions.max())
    assert counts["fast"] < counts["ref"] / 2


@pytest.mark.slow
@needs_qemu
def test_fast_path_needs_at_most_3_instructions_per_mac_at_hidden_32(tmp_path: Path) -> None:
    e = Export(H32, tmp_path / "e", n_windows=2)
    assert e.dims.HE == e.dims.D == 32
    img = build_firmware(e.root, "cortex-m4", tmp_path / "fw", "int8")
    assert img.s8_kernel == "fast"
    run = run_firmware(img, e.windows, timeout_s=120)
    assert _same_bits(run.outputs, e.golden)
    per_mac = run.instructions.max() / cost_model.macs(e.dims)["total_fast"]
    assert per_mac <= MAX_INSN_PER_MAC_M4_H32, f"{per_mac:.2f} instructions per MAC"


RQ_TEST_MAIN = r"""
/* Drives the fast kernel's assembly FC passes with zero weights, so every accumulator is its bias,
 * and writes rq(bias, m, s) of each row to rq_out.bin. */
#include <stdint.h>
#include "fw_hal.h"
#include "rq_cases.h"

struct fc_job { /* layout of struct fc_job in flapinv_s8_fast.c */
    const int32_t *mult; const int8_t *shift; int32_t *out; const int32_t *bias; int32_t *out_end;
    int32_t stride; const uint32_t *xs;
};
const int8_t *flapinv_s8_fc3_set(struct fc_job *job, const int8_t *w, const uint32_t *xe);
static const int8_t w[4 * N_ROWS];
static const uint32_t xs[2] = {0x00010001u, 0xFFFF0002u};
static int32_t out[N_ROWS];

int main(void)
{
    struct fc_job job;
    int fd;
    job.mult = mult; job.shift = shift; job.out = out; job.bias = bias; job.out_end = out + N_ROWS;
    job.stride = 4; job.xs = xs;
    hal_init();
    if (flapinv_s8_fc3_set(&job, w, xs + 2) != w + 4 * N_ROWS) {
        return 6;
    }
    fd = hal_open("rq_out.bin", 1);
    if (fd < 0 || hal_write(fd, out, sizeof(out)) != 0) {
        return 2;
    }
    hal_close(fd);
    return 0;
}
"""


def _rq_cases() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(acc, m, s) covering every shift 1..62, both signs, extremes and saturation; a multiple of 3 rows."""
    rng = np.random.default_rng(5)
    acc, mult, shift = [], [], []
    for s in range(1, 63):
        for a in (2**31 - 1, -(2**31), 0, -1, 1, *rng.integers(-(2**31), 2**31, 4), *rng.integers(-300, 300, 2)):
            acc.append(int(a))
            mult.append(int(rng.integers(2**30, 2**31)))
            shift.append(s)
    n = len(acc) - len(acc) % 3
    return (np.array(acc[:n], np.int64), np.array(mult[:n], np.int64), np.array(shift[:n], np.int64))


@pytest.mark.slow
@needs_qemu
@pytest.mark.parametrize("target", ARM_TARGETS)
def test_assembly_requantization_is_exact_for_every_shift(target: str, tmp_path: Path) -> None:
    e_root = tmp_path / "e"
    cost_model.build_untrained_export(e_root, VARIANTS["no_asl"][0], 12, n_windows=1)
    acc, mult, shift = _rq_cases()
    fmt = ", ".join
    (tmp_path / "rq_cases.h").write_text(
        f"#define N_ROWS {len(acc)}\n"
        f"static const int32_t bias[N_ROWS] = {{{fmt(f'(int32_t){a}' for a in acc)}}};\n"
        f"static const int32_t mult[N_ROWS] = {{{fmt(str(m) for m in mult)}}};\n"
        f"static const int8_t shift[N_ROWS] = {{{fmt(str(s) for s in shift)}}};\n"
    )
    (tmp_path / "rq_main.c").write_text(RQ_TEST_MAIN)
    fw = fw_build.package_dir()
    budget = fw_build.target_budget(target)
    cflags = [
        *fw_build.COMMON_FLAGS,
        *budget["cflags"],
        "-DFLAPINV_S8_FAST=1",
        "-I",
        str(e_root / "c"),
        "-I",
        str(fw / "src"),
        "-I",
        str(tmp_path),
    ]
    objs = []
    for src in (
        e_root / "c" / "flapinv_s8_fast.c",
        e_root / "c" / "flapinv_weights_s8.c",
        tmp_path / "rq_main.c",
        fw / "src" / "hal_cortexm.c",
        fw / "targets" / "startup_cortexm.c",
    ):
        obj = tmp_path / (src.stem + ".o")
        subprocess.run([fw_build.ARM_CC, *cflags, "-c", str(src), "-o", str(obj)], check=True)
        objs.append(str(obj))
    elf = tmp_path / "rq.elf"
    subprocess.run(
        [
            fw_build.ARM_CC,
            *budget["cflags"],
            "-nostartfiles",
            "-nostdlib",
            "-Wl,--gc-sections",
            f"-Wl,--defsym=FW_STACK_SIZE={fw_build.STACK_RESERVE}",
            "-L",
            str(fw / "targets"),
            *objs,
            "-lm",
            "-lc",
            "-lgcc",
            "-T",
            str(fw / "targets" / budget["linker_script"]),
            "-o",
            str(elf),
        ],
        check=True,
    )
    img = fw_build.FirmwareImage(elf, target, "int8", e_root, 50.0, budget)
    proc = subprocess.run(qemu_command(img), cwd=tmp_path, capture_output=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    got = np.fromfile(tmp_path / "rq_out.bin", dtype=np.int32)
    want = golden.rq(acc, mult, shift)
    assert (shift <= 32).sum() > 0 and (np.abs(want) >= RQ_LIMIT - 1).sum() > 0
    assert np.array_equal(got, want), np.flatnonzero(got != want)[:5]
