"""Static checks over the project: ``ruff check``, ``ruff format --check`` and ``mypy`` (all configured in
pyproject.toml) find nothing."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str) -> list[str]:
    assert importlib.util.find_spec(name) is not None, (
        f"{name} is not installed; it is a test dependency: bash scripts/setup.sh --test"
    )
    return [sys.executable, "-m", name]


def test_ruff_check_finds_nothing() -> None:
    proc = subprocess.run(
        [*_tool("ruff"), "check", "--no-cache", "--output-format", "concise", "."],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, f"ruff check found problems:\n{proc.stdout}{proc.stderr}"


def test_ruff_format_would_change_nothing() -> None:
    proc = subprocess.run(
        [*_tool("ruff"), "format", "--check", "--no-cache", "."], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, f"ruff format would reformat (run: ruff format .):\n{proc.stdout}{proc.stderr}"


@pytest.mark.slow  # about 40 s without a warm .mypy_cache (it reads numpy's and torch's types)
def test_mypy_finds_nothing_in_the_checked_modules() -> None:
    proc = subprocess.run([*_tool("mypy")], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"mypy found problems:\n{proc.stdout}{proc.stderr}"
