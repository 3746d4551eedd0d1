"""Write requirements.lock: the exact versions installed in this environment of every package that
flapinv and its test extra need (directly or through another package), as ``pip freeze`` prints
them; torch without its local label (``+cpu``): scripts/setup.sh installs the CPU build first.

Run it with the environment the tests passed in: ``.venv/bin/python scripts/lock.py``.
"""

from __future__ import annotations

import importlib.metadata as md
import subprocess
import sys
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from flapinv.atomic import write_text_atomic

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"
HEADER = """\
# Exact versions the test suite passed with (Python 3.11, Linux x86-64), installed by scripts/setup.sh
# with `pip install -r requirements.lock` after the pinned CPU build of torch. Regenerate from a
# working .venv after changing the dependencies in pyproject.toml: .venv/bin/python scripts/lock.py
"""


def needed(root: str = "flapinv", extras: frozenset[str] = frozenset({"test"})) -> set[str]:
    """Canonical names of every installed distribution ``root[extras]`` depends on, transitively."""
    seen: set[tuple[str, frozenset[str]]] = set()
    todo = [(canonicalize_name(root), extras)]
    while todo:
        name, wanted = todo.pop()
        if (name, wanted) in seen:
            continue
        seen.add((name, wanted))
        for text in md.distribution(name).requires or []:
            req = Requirement(text)
            if req.marker is None or any(req.marker.evaluate({"extra": e}) for e in wanted | {""}):
                todo.append((canonicalize_name(req.name), frozenset(req.extras)))
    return {name for name, _ in seen} - {canonicalize_name(root)}


def main() -> int:
    frozen = subprocess.run(
        [sys.executable, "-m", "pip", "freeze", "--exclude-editable"], check=True, capture_output=True, text=True
    ).stdout.splitlines()
    keep = needed()
    pins = []
    for line in frozen:
        if line.startswith("#") or "==" not in line:
            continue
        name, version = line.split("==", 1)
        if canonicalize_name(name) in keep:
            pins.append(f"{name}=={version.split('+', 1)[0] if canonicalize_name(name) == 'torch' else version}")
    write_text_atomic(LOCK, HEADER + "\n".join(sorted(pins, key=str.lower)) + "\n")
    print(f"wrote {LOCK}: {len(pins)} packages")
    return 0


if __name__ == "__main__":
    sys.exit(main())
