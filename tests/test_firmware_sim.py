"""flapinv firmware on host and emulated Cortex-M4F/M7: int8 parity, deadline misses, crashes, bad input.

Uses a toy model with the embedded preset's shapes (configs/bench-air-seq2seq-asl-embedded.toml),
exported once per session (tests/conftest.py); skips only when the ARM toolchain or qemu-system-arm is missing.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from flapinv.errors import FlapinvError
from flapinv.firmware_sim.build import build_firmware, have_arm_toolchain, have_qemu
from flapinv.firmware_sim.cli import main as fw_main
from flapinv.firmware_sim.report import firmware_report
from flapinv.firmware_sim.run import run_firmware

from conftest import embedded_shape_config, embedded_toy_dataset, train_and_export

pytestmark = pytest.mark.slow  # every test needs the session's trained and exported embedded model

ARM_TARGETS = ("cortex-m4", "cortex-m7")

needs_arm = pytest.mark.skipif(
    not have_arm_toolchain(),
    reason="arm-none-eabi-gcc/arm-none-eabi-size not installed (Debian gcc-arm-none-eabi, libnewlib-arm-none-eabi)",
)
needs_qemu = pytest.mark.skipif(not have_qemu(), reason="qemu-system-arm not installed (Debian qemu-system-arm)")


@pytest.fixture(scope="module")
def exported(embedded_export: Path) -> Path:
    return embedded_export


@pytest.fixture(scope="module")
def level_kept_export(tmp_path_factory) -> Path:
    """The embedded preset's shapes with a front end that keeps the window level (``remove_mean``
    off), so the bad-input checks are exercised for both front ends."""
    root = tmp_path_factory.mktemp("level_kept_export")
    toy = embedded_toy_dataset()
    cfg = embedded_shape_config(root / "toy.npz", toy.fs)
    cfg["model_args"]["decimation"]["remove_mean"] = False
    return train_and_export(toy, root, cfg)


@pytest.fixture(params=["mean removed", "level kept"])
def bad_input_export(request) -> Path:
    """Each front end's export: the preset's (window mean removed) and one that keeps the level."""
    return request.getfixturevalue("exported" if request.param == "mean removed" else "level_kept_export")


@needs_arm
@needs_qemu
@pytest.mark.parametrize("target", ARM_TARGETS)
def test_int8_firmware_is_bit_identical_to_host_and_golden(exported: Path, target: str) -> None:
    rep = firmware_report(exported, target, "int8", events=12)
    assert rep["parity_vs_host"]["bit_identical"] and rep["parity_vs_host"]["windows"] == 12
    assert rep["parity_vs_golden"]["bit_identical"] and rep["parity_vs_golden"]["ok"]
    assert rep["deadline"]["misses"] == 0
    assert rep["timing"]["instructions_per_inference_max"] > 0
    assert 0 < rep["stack"]["measured_high_water_bytes"] <= rep["memory"]["stack_reserved"]


@needs_arm
@needs_qemu
def test_fp32_firmware_matches_the_deploy_form(exported: Path) -> None:
    rep = firmware_report(exported, "cortex-m4", "fp32", events=6)
    assert rep["parity_vs_golden"]["ok"]
    assert rep["parity_vs_host"]["max_abs_err_rad"] < 1e-5


def test_host_firmware_runs_without_arm_tools(exported: Path) -> None:
    rep = firmware_report(exported, "host", "int8", events=5)
    assert rep["parity_vs_golden"]["bit_identical"]
    assert "host_latency_us_median" in rep["timing"]


@needs_arm
@needs_qemu
def test_overrun_deadline_reports_misses_instead_of_hanging(exported: Path, tmp_path: Path) -> None:
    img = build_firmware(exported, "cortex-m4", tmp_path, "int8", control_hz=100_000.0)
    windows = np.zeros((5, *_window_shape(exported)), np.float32)
    run = run_firmware(img, windows, timeout_s=60)
    assert run.summary["misses"] == 5
    assert run.summary["skipped_ticks"] >= 5


@needs_arm
@needs_qemu
def test_hung_image_is_a_clear_timeout_error(exported: Path, tmp_path: Path) -> None:
    img = build_firmware(exported, "cortex-m4", tmp_path, "int8")
    windows = np.zeros((200, *_window_shape(exported)), np.float32)
    with pytest.raises(FlapinvError, match="did not finish within"):
        run_firmware(img, windows, timeout_s=0.05)


@needs_arm
@needs_qemu
@pytest.mark.parametrize("target", ARM_TARGETS)
def test_faulting_image_is_a_clear_crash_error(exported: Path, tmp_path: Path, target: str) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(exported / "c", broken / "c")
    shutil.copy(exported / "report.json", broken / "report.json")
    src = broken / "c" / "flapinv_s8.c"
    text = src.read_text()
    head = "int flapinv_infer_s8(const float *window, float *out)\n{\n"
    assert head in text
    src.write_text(text.replace(head, head + "    __builtin_trap();\n"))
    img = build_firmware(broken, target, tmp_path / "build", "int8")
    with pytest.raises(FlapinvError, match="faulted"):
        run_firmware(img, np.zeros((1, *_window_shape(exported)), np.float32), timeout_s=30)


def _model_header(export_dir: Path) -> dict[str, int]:
    """The integer ``#define FLAPINV_*`` values of an export's generated model header."""
    defines = {}
    for line in (export_dir / "c" / "flapinv_model.h").read_text().splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "#define" and parts[1].startswith("FLAPINV_") and parts[2].isdigit():
            defines[parts[1]] = int(parts[2])
    return defines


def _window_shape(export_dir: Path) -> tuple[int, int]:
    dims = _model_header(export_dir)
    return dims["FLAPINV_RAW_H"], dims["FLAPINV_F"]


def test_export_without_c_artifacts_is_a_one_line_error(exported: Path, tmp_path: Path, capsys) -> None:
    empty = tmp_path / "not-an-export"
    empty.mkdir()
    assert fw_main(["firmware", "build", str(empty), "--target", "host"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no C artifacts" in err


def test_unknown_target_is_a_one_line_error(exported: Path, capsys) -> None:
    assert fw_main(["firmware", "build", str(exported), "--target", "cortex-m0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown target" in err


def test_fp32_only_export_asked_for_int8_is_a_one_line_error(exported: Path, tmp_path: Path, capsys) -> None:
    fp32_only = tmp_path / "fp32"
    shutil.copytree(exported / "c", fp32_only / "c")
    (fp32_only / "c" / "flapinv_s8.c").unlink()
    assert fw_main(["firmware", "build", str(fp32_only), "--target", "host", "--path", "int8"]) == 2
    assert "--int8" in capsys.readouterr().err


def _bad_input_stream(export_dir: Path) -> tuple[np.ndarray, list[int], tuple[int, int]]:
    """Good windows with NaN, +-Inf and huge (outside the calibrated range) ones between them;
    for each window the index of the window whose output it must carry (itself or the last good
    one), and the expected (non-finite, out-of-range) counts.

    Window 6 is -3e38 everywhere: finite, so out of range for a front end that keeps the level; a
    front end that removes the window mean (``FLAPINV_REMOVE_MEAN``) overflows float summing it and
    the window reads as non-finite. Either way it is refused and the last good output held."""
    import json

    rows, f = _window_shape(export_dir)
    hi = max(json.loads((export_dir / "report.json").read_text())["c"]["input_range"]["hi"])
    rng = np.random.default_rng(0)
    windows = rng.normal(0.0, 0.1, (9, rows, f)).astype(np.float32)
    windows[1, 3, 0] = np.nan
    windows[2, -1, f - 1] = np.inf
    windows[4, 0, 1] = -np.inf
    windows[5, rows // 2, 0] = 1e4 * hi
    windows[6] = -3e38
    carry = [0, 0, 0, 3, 3, 3, 3, 7, 8]
    counts = (4, 1) if _model_header(export_dir).get("FLAPINV_REMOVE_MEAN") else (3, 2)
    return windows, carry, counts


def _check_bad_input_run(run, carry: list[int], counts: tuple[int, int]) -> None:
    assert run.summary["ticks_count"] == len(carry)
    assert (run.summary["bad_nonfinite"], run.summary["bad_range"]) == counts
    for i, j in enumerate(carry):
        assert np.array_equal(run.outputs[i].view(np.uint32), run.outputs[j].view(np.uint32)), i
    assert np.isfinite(run.outputs).all()


@pytest.mark.parametrize("path_kind", ["int8", "fp32"])
def test_host_firmware_counts_bad_windows_and_holds_the_last_output(
    bad_input_export: Path, tmp_path: Path, path_kind: str
) -> None:
    windows, carry, counts = _bad_input_stream(bad_input_export)
    img = build_firmware(bad_input_export, "host", tmp_path, path_kind)
    _check_bad_input_run(run_firmware(img, windows, timeout_s=60), carry, counts)


@needs_arm
@needs_qemu
def test_cortex_m4_firmware_counts_bad_windows_and_holds_the_last_output(
    bad_input_export: Path, tmp_path: Path
) -> None:
    windows, carry, counts = _bad_input_stream(bad_input_export)
    img = build_firmware(bad_input_export, "cortex-m4", tmp_path, "int8")
    _check_bad_input_run(run_firmware(img, windows, timeout_s=120), carry, counts)
