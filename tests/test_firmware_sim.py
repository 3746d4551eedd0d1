"""flapinv firmware on host and emulated Cortex-M4F/M7: int8 parity, deadline misses, crashes, bad input.

Uses a toy model with the embedded preset's shapes (configs/bench-air-seq2seq-asl-embedded.toml),
exported once per module; skips only when the ARM toolchain or qemu-system-arm is missing.
"""

from __future__ import annotations

import copy
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from flapinv.data.npz_format import save_dataset
from flapinv.errors import FlapinvError
from flapinv.export.cli import main as export_main
from flapinv.firmware_sim.build import build_firmware, have_arm_toolchain, have_qemu
from flapinv.firmware_sim.cli import main as fw_main
from flapinv.firmware_sim.report import firmware_report
from flapinv.firmware_sim.run import run_firmware
from flapinv.train.config import config_from_dict
from flapinv.train.trainer import train

EMBEDDED = Path(__file__).resolve().parents[1] / "configs" / "bench-air-seq2seq-asl-embedded.toml"
BENCH_AIR_FS = 5000.0
ARM_TARGETS = ("cortex-m4", "cortex-m7")

needs_arm = pytest.mark.skipif(not have_arm_toolchain(), reason="arm-none-eabi-gcc/arm-none-eabi-size not installed "
                               "(Debian gcc-arm-none-eabi, libnewlib-arm-none-eabi)")
needs_qemu = pytest.mark.skipif(not have_qemu(), reason="qemu-system-arm not installed (Debian qemu-system-arm)")


def embedded_shape_config(data: Path, fs: float) -> dict:
    """The embedded preset's window and model, with the ASL cut-off scaled so the toy keeps the same bins."""
    raw = tomllib.loads(EMBEDDED.read_text())
    args = copy.deepcopy(raw["model_args"])
    args["asl"]["freq_threshold"] = raw["model_args"]["asl"]["freq_threshold"] * fs / BENCH_AIR_FS
    return dict(dataset=str(data), feature_win=raw["feature_win"], target_win=raw["target_win"], stride=4,
                eval_stride=4, batch_size=32, n_epochs=2, patience=10, learning_rate=0.01, model_args=args)


def train_and_export(dataset, root: Path, cfg: dict) -> Path:
    data = root / "toy.npz"
    save_dataset(dataset, data)
    train(config_from_dict(cfg), dataset, root / "run", progress=False)
    out = root / "export"
    assert export_main(["--int8", str(root / "run"), "-o", str(out), "--calibration", "32"]) == 0
    return out


@pytest.fixture(scope="module")
def exported(toy_dataset, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fw_embedded")
    return train_and_export(toy_dataset, root, embedded_shape_config(root / "toy.npz", toy_dataset.fs))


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


def _window_shape(export_dir: Path) -> tuple[int, int]:
    header = (export_dir / "c" / "flapinv_model.h").read_text()
    dims = {}
    for line in header.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "#define" and parts[1] in ("FLAPINV_H", "FLAPINV_F"):
            dims[parts[1]] = int(parts[2])
    return dims["FLAPINV_H"], dims["FLAPINV_F"]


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
