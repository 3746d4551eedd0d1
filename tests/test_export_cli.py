"""flapinv-export end to end on a quick-trained run: artifacts, parity report, determinism, bad input."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest

from flapinv.data.npz_format import save_dataset
from flapinv.export.cli import main
from flapinv.train.config import config_from_dict
from flapinv.train.trainer import train

pytestmark = pytest.mark.slow  # every test but one needs the module's trained run

SMALL_MODEL = {
    "enc_embedding_size": 6,
    "enc_hidden_size": 12,
    "dec_embedding_size": 6,
    "dec_hidden_size": 12,
    "asl": {"freq_threshold": 100.0},
}


@pytest.fixture(scope="module")
def run_dir(toy_dataset, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("export_run")
    data = root / "toy.npz"
    save_dataset(toy_dataset, data)
    cfg = config_from_dict(
        dict(
            dataset=str(data),
            feature_win=32,
            target_win=2,
            stride=4,
            eval_stride=4,
            batch_size=32,
            n_epochs=3,
            patience=10,
            learning_rate=0.01,
            model_args=SMALL_MODEL,
        )
    )
    train(cfg, toy_dataset, root / "run", progress=False)
    return root / "run"


@pytest.fixture(scope="module")
def exported(run_dir: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("exports") / "int8"
    assert main(["--int8", str(run_dir), "-o", str(out), "--calibration", "32"]) == 0
    return out


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_export_writes_every_artifact_and_passes_its_checks(exported: Path) -> None:
    rep = json.loads((exported / "report.json").read_text())
    for name in (
        "model_fp32.onnx",
        "model_int8.onnx",
        "report.md",
        "SHA256SUMS",
        "c/flapinv.h",
        "c/flapinv_f32.c",
        "c/flapinv_s8.c",
        "c/flapinv_ring.c",
        "c/flapinv_model.h",
        "c/flapinv_weights_f32.c",
        "c/flapinv_weights_s8.c",
    ):
        assert (exported / name).is_file(), name
    checks = rep["checks"]
    for key in (
        "deploy_form_within_1e-5_rad",
        "onnx_fp32_within_1e-5_rad",
        "c_fp32_within_1e-4_rad",
        "c_int8_bit_identical_to_golden",
        "c_int8_fast_bit_identical_to_golden",
    ):
        assert checks[key], key
    p = rep["parity"]
    assert set(p) >= {"pytorch_fp32", "onnx_fp32", "onnx_int8", "c_fp32", "c_int8", "c_int8_fast", "golden_int8"}
    for key in ("c_int8", "c_int8_fast"):
        assert p[key]["vs_golden"]["identical_windows"] == p[key]["windows"] == rep["dataset"]["test_windows"]
    for key in ("onnx_int8", "c_int8"):
        assert abs(p[key]["median_mae_rel_to_fp32"]) < 0.25
    assert rep["macs"]["total"] > 0 and rep["ram_bytes"]["s8"] < rep["ram_bytes"]["f32"]
    int8 = rep["weights_bytes"]["int8"]  # its σ/tanh/exp tables (9.2 kB) are a fixed cost, model-independent
    assert int8["total"] - int8["lookup_tables"] < rep["weights_bytes"]["fp32_c_arrays"]
    assert "GRU" in rep["ops_left_in_float"]["onnx_int8"]
    assert rep["calibration"]["windows"] == 32 and rep["calibration"]["method"] == "minmax"
    assert len(rep["source_run"]["sha256"]) == 64


def test_manifest_and_sums_match_the_files(exported: Path) -> None:
    rep = json.loads((exported / "report.json").read_text())
    for name, digest in rep["manifest"].items():
        assert _sha(exported / name) == digest, name
    sums = dict(reversed(line.split("  ")) for line in (exported / "SHA256SUMS").read_text().splitlines())
    files = {p.relative_to(exported).as_posix() for p in exported.rglob("*") if p.is_file()} - {"SHA256SUMS"}
    assert set(sums) == files
    assert all(_sha(exported / n) == d for n, d in sums.items())


def test_onnx_metadata_names_inputs_outputs_and_units(run_dir: Path, exported: Path) -> None:
    for name in ("model_fp32.onnx", "model_int8.onnx"):
        model = onnx.load(str(exported / name))
        onnx.checker.check_model(model)
        meta = {p.key: p.value for p in model.metadata_props}
        assert meta["flapinv.output_units"] == "rad"
        assert "F1 [N]" in meta["flapinv.input_channels"]
        assert "newest" in meta["flapinv.window_order"]
        assert model.producer_name == "flapinv-export"
        contract = json.loads(meta["flapinv.contract"])
        assert contract["force_channels"] == ["F1", "F2", "F3", "F4"] and contract["force_units"] == ["N"] * 4
        assert contract["feature_win"] == 32 and contract["target_win"] == 2 and contract["reverse_input"] is True
        assert contract["fs_hz"] == 1000.0 and contract["angle_units"] == "rad"
        assert contract["target_lag"] == json.loads((run_dir / "config.json").read_text())["intersect"] - 1
    from flapinv.controller.inverse import OnnxInverse

    info = OnnxInverse(exported / "model_fp32.onnx").info
    assert (info.feature_win, info.fs, info.force_channels) == (32, 1000.0, ("F1", "F2", "F3", "F4"))
    int8 = onnx.load(str(exported / "model_int8.onnx"))
    assert any(n.op_type == "QuantizeLinear" for n in int8.graph.node)


def test_same_run_exported_twice_is_byte_identical(run_dir: Path, exported: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    assert main(["--int8", str(run_dir), "-o", str(again), "--calibration", "32"]) == 0
    a = sorted(p.relative_to(exported) for p in exported.rglob("*") if p.is_file())
    b = sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    assert a == b
    for rel in a:
        assert (exported / rel).read_bytes() == (again / rel).read_bytes(), rel


def test_fp32_only_export_and_force(run_dir: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "fp32"
    out.mkdir()
    (out / "stale.txt").write_text("old")
    assert main([str(run_dir), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("flapinv-export: error:") and "--force" in err and "\n" not in err
    assert (out / "stale.txt").exists()
    assert main([str(run_dir), "-o", str(out), "--force"]) == 0
    assert not (out / "stale.txt").exists() and not (out / "model_int8.onnx").exists()
    assert (out / "model_fp32.onnx").is_file() and not (out / "c" / "flapinv_s8.c").exists()
    rep = json.loads((out / "report.json").read_text())
    assert "c_int8" not in rep["parity"] and rep["checks"]["c_fp32_within_1e-4_rad"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fp32"]


def _broken_copy(run_dir: Path, tmp_path: Path, how: str) -> Path:
    bad = tmp_path / f"run-{how}"
    shutil.copytree(run_dir, bad, ignore=shutil.ignore_patterns("state", "tb"))
    if how == "missing_weights":
        (bad / "model.safetensors").unlink()
    elif how == "corrupt_weights":
        data = (bad / "model.safetensors").read_bytes()
        (bad / "model.safetensors").write_bytes(data[: len(data) // 3])
    elif how == "unknown_architecture":
        cfg = json.loads((bad / "config.json").read_text())
        cfg["model_name"] = "transformer-xl"
        (bad / "config.json").write_text(json.dumps(cfg))
    elif how == "corrupt_config":
        (bad / "config.json").write_text("{not json")
    return bad


@pytest.mark.parametrize("how", ["missing_weights", "corrupt_weights", "unknown_architecture", "corrupt_config"])
def test_bad_run_directory_is_a_one_line_error_without_output(run_dir: Path, tmp_path: Path, capsys, how: str) -> None:
    bad = _broken_copy(run_dir, tmp_path, how)
    outs = tmp_path / "outs"
    outs.mkdir()
    assert main(["--int8", str(bad), "-o", str(outs / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("flapinv-export: error:") and "\n" not in err
    assert list(outs.iterdir()) == []


@pytest.mark.parametrize(
    "args", [["--calibration", "8"], ["--calibration-method", "entropy"], ["--int8", "--calibration", "0"]]
)
def test_unsupported_option_combinations(run_dir: Path, tmp_path: Path, capsys, args: list[str]) -> None:
    assert main([str(run_dir), "-o", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("flapinv-export: error:") and "\n" not in err
    assert list(tmp_path.iterdir()) == []


def test_output_must_not_contain_the_run(run_dir: Path, capsys) -> None:
    assert main([str(run_dir), "-o", str(run_dir.parent), "--force"]) == 2
    assert "must not contain" in capsys.readouterr().err
    assert (run_dir / "model.safetensors").is_file()


def test_console_entry_point_runs_as_a_module(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "flapinv.export.cli", str(tmp_path / "nope"), "-o", str(tmp_path / "out")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "run directory not found" in proc.stderr
    assert np.array_equal(sorted(p.name for p in tmp_path.iterdir()), [])
