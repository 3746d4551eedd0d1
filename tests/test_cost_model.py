"""Analytic cost model (export/cost_model.py) against the exporter and the firmware simulation.

MACs, constant bytes and kernel RAM must equal what the export and the compiled objects hold;
predicted instructions must be within PREDICTION_TOLERANCE of QEMU's exact counts on configs
outside the fitting set (different windows, widths, with and without the ASL, decoder steps).
"""

from __future__ import annotations

import subprocess
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flapinv.export import budget, c_harness, cost_model
from flapinv.firmware_sim.build import ARM_CC, ARM_SIZE, have_arm_toolchain, have_qemu
from flapinv.train.config import load_config

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
needs_qemu = pytest.mark.skipif(
    not (have_arm_toolchain() and have_qemu()), reason="arm-none-eabi-gcc or qemu-system-arm not installed"
)
PREDICTION_TOLERANCE = 0.05  # relative, every (config, kernel, target) below

# (model_args, feature_win, fs, target_win, n_features), none of them in cost_model.fit_configs().
CHECKS = {
    "window28_hidden8": (
        {
            "enc_embedding_size": 8,
            "enc_hidden_size": 8,
            "dec_embedding_size": 8,
            "dec_hidden_size": 8,
            "asl": {"freq_threshold": 500.0},
        },
        28,
        5000.0,
        1,
        4,
    ),
    "x10_hidden16": (
        {
            "enc_embedding_size": 10,
            "enc_hidden_size": 16,
            "dec_embedding_size": 10,
            "dec_hidden_size": 16,
            "asl": {"freq_threshold": 210.0},
        },
        51,
        500.0,
        1,
        4,
    ),
    "x10_hidden32": (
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
        4,
    ),
    "no_asl_64": (
        {
            "enc_embedding_size": 12,
            "enc_hidden_size": 24,
            "dec_embedding_size": 6,
            "dec_hidden_size": 20,
            "use_asl": False,
        },
        64,
        1000.0,
        1,
        4,
    ),
    "six_channels_two_steps": (
        {
            "enc_embedding_size": 7,
            "enc_hidden_size": 20,
            "dec_embedding_size": 9,
            "dec_hidden_size": 16,
            "asl": {"freq_threshold": 150.0},
        },
        33,
        1000.0,
        2,
        6,
    ),
}


@pytest.fixture(scope="module")
def checks(tmp_path_factory) -> dict[str, tuple[Path, object, object, np.ndarray]]:
    out = {}
    for name, (args, win, fs, t_out, n_features) in CHECKS.items():
        root = tmp_path_factory.mktemp(name)
        deployed, int_model, windows = cost_model.build_untrained_export(
            root, args, win, n_features, t_out, fs, n_windows=1
        )
        out[name] = (root, deployed, int_model, windows)
    return out


def test_dims_agree_from_every_source(checks) -> None:
    for root, deployed, int_model, _ in checks.values():
        d = cost_model.ModelDims.from_int_model(int_model)
        assert d == cost_model.ModelDims.from_deployed(deployed)
        assert d == cost_model.ModelDims.from_header(root / "c" / "flapinv_model.h")


def test_macs_match_the_export_report_count(checks) -> None:
    for _, deployed, int_model, _ in checks.values():
        m = cost_model.macs(cost_model.ModelDims.from_int_model(int_model))
        ref = budget.macs(deployed)
        assert m["total_ref"] == ref["c_total"] and m["total_fast"] == ref["total"]
        assert m["total_fast"] == sum(m["layers"].values())


def test_issue_hidden16_model_has_the_issues_mac_count(checks) -> None:
    int_model = checks["x10_hidden16"][2]
    assert cost_model.macs(cost_model.ModelDims.from_int_model(int_model))["total_fast"] == 139_488


def test_front_end_term_defaults_to_zero_and_adds_to_the_totals() -> None:
    d = cost_model.ModelDims(H=51, F=4, T=1, E=10, HE=32, D=32, DE=10, NF=22, P=32, asl=True)
    assert d.frontend_macs == 0
    fir = cost_model.fir_macs(51, 80, 4)
    m0, m1 = cost_model.macs(d), cost_model.macs(replace(d, frontend_macs=fir))
    assert m1["frontend_fir"] == fir == 51 * 80 * 4
    assert m1["total_fast"] - m0["total_fast"] == fir and m1["model"] == m0["model"]
    base = cost_model.predict_instructions(d, "fast", "cortex-m4")
    with_fe = cost_model.predict_instructions(replace(d, frontend_macs=fir), "fast", "cortex-m4", include_frontend=True)
    assert with_fe - base == round(cost_model.FRONTEND_INSN_PER_MAC * fir)


def test_constant_bytes_equal_the_int_model_and_the_compiled_weights(checks, tmp_path: Path) -> None:
    for name, (root, _, int_model, _) in checks.items():
        cb = cost_model.const_bytes(cost_model.ModelDims.from_int_model(int_model))
        assert cb == int_model.byte_counts(), name
        if have_arm_toolchain():
            assert _section_bytes(root / "c" / "flapinv_weights_s8.c", ".rodata", tmp_path) == cb["total"], name


@pytest.mark.slow
@pytest.mark.skipif(not have_arm_toolchain(), reason="arm-none-eabi-gcc not installed")
def test_kernel_ram_equals_the_compiled_buffers(checks, tmp_path: Path) -> None:
    for name, (root, _, int_model, _) in checks.items():
        ram = cost_model.ram_bytes(cost_model.ModelDims.from_int_model(int_model))
        for path, src in (("ref", "flapinv_s8.c"), ("fast", "flapinv_s8_fast.c")):
            got = _section_bytes(root / "c" / src, ".bss", tmp_path, f"-DFLAPINV_S8_FAST={int(path == 'fast')}")
            assert got == ram[path], f"{name} {path}"


def _section_bytes(src: Path, kind: str, tmp: Path, *defines: str) -> int:
    obj = tmp / (src.stem + ".o")
    subprocess.run(
        [
            ARM_CC,
            *c_harness.ARM_FLAGS,
            "-fdata-sections",
            *defines,
            "-I",
            str(src.parent),
            "-c",
            str(src),
            "-o",
            str(obj),
        ],
        check=True,
    )
    out = subprocess.run([ARM_SIZE, "-A", str(obj)], capture_output=True, text=True, check=True).stdout
    return sum(
        int(p[1])
        for p in (line.split() for line in out.splitlines())
        if len(p) >= 2 and (p[0] == kind or p[0].startswith(kind + "."))
    )


def test_config_files_give_the_paper_and_embedded_dimensions() -> None:
    paper = cost_model.ModelDims.from_config(load_config(CONFIGS / "bench-air-seq2seq-asl.toml"), 4, 5000.0)
    assert (paper.H, paper.HE, paper.D, paper.NF, paper.P, paper.asl) == (512, 110, 110, 22, 110, True)
    assert cost_model.macs(paper)["total_fast"] == 27_351_856 and paper.frontend_macs == 0
    raw = tomllib.loads((CONFIGS / "bench-air-seq2seq-asl-embedded.toml").read_text())
    emb = cost_model.ModelDims.from_config(raw, 4, 5000.0)
    assert emb.HE == raw["model_args"]["enc_hidden_size"] and emb.H <= raw["feature_win"]
    if raw["model_args"].get("decimation", {}).get("factor", 1) > 1:  # the front end's batch FIR is counted
        assert emb.H < raw["feature_win"] and emb.frontend_macs > 0 and emb.frontend_macs % (emb.H * emb.F) == 0
    est = cost_model.estimate(emb)
    assert set(est["targets"]) == set(cost_model.TARGETS)
    assert est["targets"]["cortex-m4"]["fast"]["instructions"] < est["targets"]["cortex-m4"]["ref"]["instructions"]


def test_every_path_and_target_has_fitted_coefficients() -> None:
    for path in cost_model.PATHS:
        for target in cost_model.TARGETS:
            coef = cost_model.COEFFICIENTS[(path, target)]
            assert set(coef) == set(cost_model.FEATURES[path]) and min(coef.values()) >= 0
            assert cost_model.FIT_ERROR[(path, target)] <= PREDICTION_TOLERANCE


@pytest.mark.slow
@needs_qemu
@pytest.mark.parametrize("target", cost_model.TARGETS)
def test_predicted_instructions_are_within_tolerance_of_qemu(checks, target: str, tmp_path: Path) -> None:
    errors = {}
    for name, (root, _, int_model, windows) in checks.items():
        d = cost_model.ModelDims.from_int_model(int_model)
        for path in cost_model.PATHS:
            measured = int(cost_model.measure(root, windows, target, path, tmp_path / name).max())
            predicted = cost_model.predict_instructions(d, path, target)
            errors[f"{name}/{path}"] = predicted / measured - 1
    worst = max(errors, key=lambda k: abs(errors[k]))
    assert abs(errors[worst]) <= PREDICTION_TOLERANCE, f"{worst}: {100 * errors[worst]:+.1f} % ({errors})"
