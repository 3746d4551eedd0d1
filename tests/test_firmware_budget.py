"""Latency and memory budgets (firmware_sim/budgets.toml) on deterministic counts, not wall time.

The embedded preset's shapes must fit both Cortex-M targets (instructions x documented CPI within
the model's share of the control period, within the 2 ms aim on the M4F; flash, RAM, stack);
instruction counts repeat exactly; an oversized configuration fails with a message naming the
budget, the need and the excess.
"""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import numpy as np
import pytest

from flapinv.errors import FlapinvError
from flapinv.firmware_sim import build as fw_build
from flapinv.firmware_sim.build import build_firmware, have_arm_toolchain, have_qemu, load_budgets
from flapinv.firmware_sim.cli import main as fw_main
from flapinv.firmware_sim.report import (
    BudgetError,
    check_budget,
    firmware_report,
    latency_item,
    memory_items,
    recorded_windows,
)
from flapinv.firmware_sim.run import run_firmware

from conftest import embedded_shape_config, train_and_export

pytestmark = [
    pytest.mark.skipif(
        not have_arm_toolchain(),
        reason="arm-none-eabi-gcc/arm-none-eabi-size not installed (Debian gcc-arm-none-eabi, libnewlib-arm-none-eabi)",
    ),
    pytest.mark.skipif(not have_qemu(), reason="qemu-system-arm not installed (Debian qemu-system-arm)"),
    pytest.mark.slow,  # trains and exports, builds firmware and runs it in QEMU
]
OVERSIZED_MODEL = {"enc_embedding_size": 16, "enc_hidden_size": 64, "dec_embedding_size": 16, "dec_hidden_size": 64}


@pytest.fixture(scope="module")
def embedded(embedded_export: Path) -> Path:
    return embedded_export


@pytest.fixture(scope="module")
def oversized(toy_dataset, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("budget_oversized")
    cfg = embedded_shape_config(root / "toy.npz", toy_dataset.fs)
    cfg.update(feature_win=128, n_epochs=1)
    cfg["model_args"].pop("decimation", None)
    cfg["model_args"].update(OVERSIZED_MODEL)
    return train_and_export(toy_dataset, root, cfg)


def _instructions(export_dir: Path, target: str, tmp: Path, n: int = 6) -> np.ndarray:
    img = build_firmware(export_dir, target, tmp / target, "int8")
    windows = recorded_windows(export_dir, n)[0]
    return run_firmware(img, windows, timeout_s=120).instructions


@pytest.mark.parametrize("target", ["cortex-m4", "cortex-m7"])
def test_embedded_preset_fits_latency_and_memory_budgets(embedded: Path, tmp_path: Path, target: str) -> None:
    img = build_firmware(embedded, target, tmp_path / "img", "int8")
    insn = _instructions(embedded, target, tmp_path)
    items = memory_items(img) + [latency_item(img, int(insn.max()))]
    check_budget(target, items)
    budget = img.budget
    ms = 1e3 * insn.max() * budget["cpi"] / budget["clock_hz"]
    assert ms <= budget["control"]["inference_ms_aim"], f"{target}: {ms:.3f} ms over the aim"
    assert budget["cpi_source"]


def test_controller_preset_removing_the_window_mean_fits_the_m4f_bit_identical(
    controller_mcu_export: Path, tmp_path: Path
) -> None:
    """The controller's MCU model streams through the ring with the window mean removed on the
    emulated M4F: bit-identical to the golden int8 model, within the budgets and the 2 ms aim."""
    header = (controller_mcu_export / "c" / "flapinv_model.h").read_text()
    assert "#define FLAPINV_REMOVE_MEAN 1" in header
    rep = firmware_report(controller_mcu_export, "cortex-m4", "int8", events=6)
    assert rep["parity_vs_golden"]["bit_identical"] and rep["parity_vs_golden"]["ok"]
    img = build_firmware(controller_mcu_export, "cortex-m4", tmp_path / "img", "int8")
    insn = _instructions(controller_mcu_export, "cortex-m4", tmp_path)
    check_budget("cortex-m4", memory_items(img) + [latency_item(img, int(insn.max()))])
    ms = 1e3 * insn.max() * img.budget["cpi"] / img.budget["clock_hz"]
    assert ms <= img.budget["control"]["inference_ms_aim"], f"{ms:.3f} ms over the aim"


def test_instruction_counts_repeat_exactly(embedded: Path, tmp_path: Path) -> None:
    first = _instructions(embedded, "cortex-m4", tmp_path / "a")
    second = _instructions(embedded, "cortex-m4", tmp_path / "b")
    assert np.array_equal(first, second)
    assert first.min() > 10_000


def test_oversized_configuration_fails_the_latency_budget(oversized: Path, tmp_path: Path) -> None:
    img = build_firmware(oversized, "cortex-m4", tmp_path / "img", "int8")
    insn = _instructions(oversized, "cortex-m4", tmp_path, n=1)
    item = latency_item(img, int(insn.max()))
    with pytest.raises(BudgetError) as exc:
        check_budget("cortex-m4", memory_items(img) + [item])
    msg = str(exc.value)
    assert "cortex-m4 budget 'inference cycles <= 50 % of the 50 Hz control period'" in msg
    assert f"needs {item.need:,.0f} cycles" in msg and f"budget {item.limit:,.0f} cycles" in msg
    assert f"excess {item.need - item.limit:,.0f} cycles" in msg


def test_model_over_the_boards_ram_is_a_one_line_cli_error(embedded: Path, tmp_path: Path, capsys, monkeypatch) -> None:
    small = copy.deepcopy(load_budgets())
    small["targets"]["cortex-m4"]["ram_bytes"] = 4096
    monkeypatch.setattr(fw_build, "load_budgets", lambda path=None: small)
    assert fw_main(["firmware", "build", str(embedded), "--target", "cortex-m4", "-o", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cortex-m4 budget 'ram': needs" in err[0] and "budget 4,096 bytes, excess" in err[0]


def test_image_over_the_machine_memory_is_measured_not_run(embedded: Path, tmp_path: Path, monkeypatch) -> None:
    real = fw_build.package_dir()
    fake = tmp_path / "fw"
    shutil.copytree(real, fake)
    ld = fake / "targets" / "netduinoplus2.ld"
    ld.write_text(ld.read_text().replace("LENGTH = 128K", "LENGTH = 4K"))
    monkeypatch.setattr(fw_build, "package_dir", lambda: fake)
    img = build_firmware(embedded, "cortex-m4", tmp_path / "img", "int8")
    assert not img.fits_machine and img.sizes["ram"] > 4096
    with pytest.raises(FlapinvError, match="overflows"):
        run_firmware(img, np.zeros((1, 512, 4), np.float32))


def test_check_budget_flag_fails_the_oversized_run_in_one_line(oversized: Path, capsys) -> None:
    code = fw_main(["firmware", "run", str(oversized), "--target", "cortex-m4", "--events", "1", "--check-budget"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cortex-m4 budget 'inference cycles" in err[0] and "excess" in err[0]


def test_worst_case_stack_breaks_ties_by_name(tmp_path: Path) -> None:
    """Two callees with the same depth: the deepest path is the one whose name sorts first, in every
    run (the call graph's callee sets iterate in hash order, which changes between processes)."""

    def node(name: str, size: int) -> str:
        return f'node: {{ title: "{name}" label: "{name}\\nf.c:1:1\\n{size} bytes (static)" }}\n'

    def edge(src: str, dst: str) -> str:
        return f'edge: {{ sourcename: "{src}" targetname: "{dst}" }}\n'

    callees = [f"leaf_{c}" for c in "qwertyuiop"]  # ten equally deep callees
    (tmp_path / "a.ci").write_text(
        node("reset_c", 8)
        + node("main", 16)
        + "".join(node(c, 24) for c in callees)
        + edge("reset_c", "main")
        + "".join(edge("main", c) for c in callees)
    )
    stack = fw_build.worst_case_stack(tmp_path)
    assert stack["main_path_bytes"] == 8 + 16 + 24
    assert stack["deepest_path"] == ["reset_c", "main", min(callees)]
