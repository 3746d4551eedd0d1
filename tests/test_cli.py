"""The ``flapinv`` command end to end in subprocesses: outputs, exit codes, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flapinv.data.npz_format import save_dataset

from conftest import assert_one_line_error, flapinv, make_toy_dataset

pytestmark = pytest.mark.slow  # every test starts the flapinv command in a subprocess, most also train

TOY_CONFIG = """
dataset = "toy"
feature_win = 32
stride = 2
eval_stride = 4
batch_size = 32
n_epochs = 2
learning_rate = 0.01
[model_args]
enc_embedding_size = 8
enc_hidden_size = 16
dec_embedding_size = 8
dec_hidden_size = 16
[model_args.asl]
freq_threshold = 100.0
"""


@pytest.fixture(scope="module")
def toy_npz(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("data") / "toy.npz"
    save_dataset(make_toy_dataset(), path)
    return path


def test_data_info_summarizes_a_file(toy_npz: Path) -> None:
    proc = flapinv("data", "info", str(toy_npz))
    assert proc.returncode == 0, proc.stderr
    assert "events       16" in proc.stdout and "fs           1000 Hz" in proc.stdout
    assert "stroke" in proc.stdout and "rad" in proc.stdout


def test_data_plot_writes_png(toy_npz: Path, tmp_path: Path) -> None:
    out = tmp_path / "event.png"
    proc = flapinv("data", "plot", str(toy_npz), "--event", "3", "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert_one_line_error(
        flapinv("data", "plot", str(toy_npz), "--event", "99", "-o", str(tmp_path / "x.png")), "--event 99"
    )
    assert not (tmp_path / "x.png").exists()


def test_bad_files_give_one_line_errors(tmp_path: Path, toy_npz: Path) -> None:
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(toy_npz.read_bytes()[:500])
    assert_one_line_error(flapinv("data", "info", str(truncated)), "truncated.npz")
    not_tensor = tmp_path / "forces_clean.pt"
    not_tensor.write_text("hello")
    (tmp_path / "kinematics_clean.pt").write_text("hello")
    assert_one_line_error(flapinv("data", "info", str(not_tensor)), "clean.pt")
    assert_one_line_error(flapinv("data", "info", str(tmp_path / "missing.npz")), "missing.npz")


def test_train_evaluate_and_bad_run_dirs(toy_npz: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "toy.toml"
    cfg.write_text(TOY_CONFIG)
    run = tmp_path / "run"
    proc = flapinv("train", str(cfg), "--data", str(toy_npz), "--out", str(run), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    proc = flapinv("evaluate", str(run), "--data", str(toy_npz))
    assert proc.returncode == 0, proc.stderr
    res = json.loads((run / "eval" / "test.json").read_text())
    assert f"parameters: {res['n_parameters']:,}" in proc.stdout
    assert (run / "eval" / "test.md").is_file() and (run / "eval" / "test_prediction.png").is_file()

    assert_one_line_error(flapinv("train", str(cfg), "--data", str(toy_npz), "--out", str(run)), "--resume")

    broken = tmp_path / "broken"
    broken.mkdir()
    for name in ("config.json", "data.json", "normalizers.json"):
        (broken / name).write_bytes((run / name).read_bytes())
    assert_one_line_error(flapinv("evaluate", str(broken), "--data", str(toy_npz)), "model.safetensors", "missing")
    (broken / "model.safetensors").write_bytes(b"\x00" * 64)
    assert_one_line_error(flapinv("evaluate", str(broken), "--data", str(toy_npz)), "model.safetensors", "corrupt")


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ("bogus_key = 1\n", "unknown key 'bogus_key'"),
        ("n_epochs = 'many'\n", "'n_epochs'"),
        ("feature_win = 100000\n", "feature_win"),
    ],
)
def test_bad_configs_exit_2_and_write_nothing(toy_npz: Path, tmp_path: Path, extra: str, needle: str) -> None:
    cfg = tmp_path / "bad.toml"
    key = extra.split(" = ")[0]
    cfg.write_text(extra + "\n".join(line for line in TOY_CONFIG.splitlines() if not line.startswith(key + " ")))
    run = tmp_path / "run"
    assert_one_line_error(flapinv("train", str(cfg), "--data", str(toy_npz), "--out", str(run)), needle)
    assert not run.exists()


def test_data_build_caches_by_parameters_and_seed(tmp_path: Path) -> None:
    env = {"FLAPINV_DATA": str(tmp_path / "cache")}
    first = flapinv("data", "build", "oil-bayiz", "--out", str(tmp_path / "out"), "--no-progress", env_extra=env)
    assert first.returncode == 0, first.stderr
    assert first.stdout.startswith("built oil-bayiz") and "events       548" in first.stdout
    again = flapinv("data", "build", "oil-bayiz", "--no-progress", env_extra=env)
    assert again.stdout.startswith("cached oil-bayiz")
    other = flapinv("data", "build", "oil-bayiz", "--seed", "1", "--no-progress", env_extra=env)
    assert other.stdout.startswith("built oil-bayiz")
    assert len(list((tmp_path / "cache").glob("oil-bayiz-*.npz"))) == 2
    fresh = flapinv(
        "data",
        "build",
        "oil-bayiz",
        "--out",
        str(tmp_path / "out2"),
        "--no-progress",
        env_extra={"FLAPINV_DATA": str(tmp_path / "cache2")},
    )
    assert fresh.stdout.startswith("built oil-bayiz")
    first_bytes = (tmp_path / "out" / "oil-bayiz.npz").read_bytes()
    assert first_bytes == (tmp_path / "out2" / "oil-bayiz.npz").read_bytes()
    seed1 = next(p for p in (tmp_path / "cache").glob("oil-bayiz-*.npz") if p.read_bytes() != first_bytes)
    assert seed1.stat().st_size > 0
