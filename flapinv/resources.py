"""Where the shipped configs and HIL fixtures are: package data (``flapinv.configs``,
``flapinv.hil_fixtures``) found through :mod:`importlib.resources`, so a checkout and an installed
wheel read the same files from any working directory."""

from __future__ import annotations

import importlib.util
from importlib.resources import files
from pathlib import Path

from flapinv.errors import FlapinvError


def package_dir(package: str) -> Path:
    """The folder of ``package`` (a checkout's source folder or the installed one), not imported."""
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise FlapinvError(f"{package}: not installed with flapinv; reinstall the package (pip install .)")
    return Path(next(iter(spec.submodule_search_locations)))


CONFIGS = Path(str(files("flapinv.configs")))
"""The shipped training configs (``configs/*.toml`` in a checkout; every ``--configs`` default)."""
FIXTURES = Path(str(files("flapinv.hil_fixtures")))
"""The shipped HIL fixtures (``hil_fixtures/`` in a checkout)."""
