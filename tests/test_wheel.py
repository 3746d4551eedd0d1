"""The built wheel is the product: installed into a fresh venv, it runs from outside the checkout.

The wheel is built from a copy of the source tree (so the checkout gets no build/ folder), checked
to carry the configs and HIL fixtures as package data, and installed with ``--no-deps`` into a fresh
venv whose only other packages are this environment's (the lock's), reached through a ``.pth``
file: that folder is not a site directory, so this checkout's editable install (a ``.pth`` finder
there) is not loaded, and ``import flapinv`` must resolve to the installed wheel. From an empty
working directory it then lists the demo's stages, replays a shipped fixture and exports a tiny
run trained by the installed package.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from conftest import make_toy_dataset

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ("pyproject.toml", "README.md", "flapinv", "export", "controller", "firmware_sim", "mavlink_bridge")
SHIPPED = ("configs", "hil_fixtures")
TINY = """
dataset = "{data}"
feature_win = 32
stride = 8
eval_stride = 8
batch_size = 32
n_epochs = 1
model_name = "seq2seq"
[model_args]
enc_embedding_size = 4
enc_hidden_size = 6
dec_embedding_size = 4
dec_hidden_size = 6
[model_args.asl]
freq_threshold = 200.0
"""

pytestmark = pytest.mark.slow  # builds a wheel and a venv, trains and exports through them


def _run(argv: list[str], cwd: Path, timeout: float = 600) -> str:
    proc = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{argv}:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    return proc.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path]:
    """(the fresh venv's python, the wheel)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build")
    for name in (*SOURCE, *SHIPPED):
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    dist = tmp / "dist"
    _run(
        [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation", "-q", "-w", str(dist)],
        tmp,
    )
    (wheel,) = dist.glob("flapinv-*.whl")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp)
    python = venv / "bin" / "python"
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp).strip())
    (site / "lock-packages.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)], tmp)
    return python, wheel


def test_the_wheel_lists_the_configs_and_fixtures(installed) -> None:
    names = set(zipfile.ZipFile(installed[1]).namelist())
    for config in (ROOT / "configs").glob("*.toml"):
        assert f"flapinv/configs/{config.name}" in names
    for path in (ROOT / "hil_fixtures").rglob("*"):
        if path.is_file() and "__pycache__" not in path.parts:
            assert f"flapinv/{path.relative_to(ROOT)}" in names, path


def test_the_installed_package_runs_from_any_folder(installed, tmp_path: Path) -> None:
    python, _ = installed
    bin_dir = python.parent
    where = _run(
        [str(python), "-c", "import flapinv, flapinv.resources as r; print(flapinv.__file__, r.FIXTURES)"], tmp_path
    )
    assert str(ROOT) not in where and str(python.parents[1]) in where, where
    listing = _run([str(bin_dir / "flapinv"), "demo", "--list"], tmp_path)
    assert "controller" in listing and "hil" in listing
    fixture = Path(where.split()[1]) / "step-roll"
    _run([str(bin_dir / "flapinv"), "hil", "replay", str(fixture), "--lockstep", "--summary", "replay.json"], tmp_path)
    assert '"ok": true' in (tmp_path / "replay.json").read_text()

    from flapinv.data.npz_format import save_dataset

    save_dataset(make_toy_dataset(), tmp_path / "toy.npz")
    (tmp_path / "tiny.toml").write_text(TINY.format(data=tmp_path / "toy.npz"))
    _run([str(bin_dir / "flapinv"), "train", "tiny.toml", "--out", "run", "--no-progress"], tmp_path)
    _run([str(bin_dir / "flapinv-export"), "run", "-o", "export"], tmp_path)
    assert (tmp_path / "export" / "model_fp32.onnx").is_file() and (
        tmp_path / "export" / "c" / "flapinv_model.h"
    ).is_file()
