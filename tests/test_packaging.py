"""Packaging invariants: one import namespace, every package folder shipped."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_under_the_flapinv_namespace() -> None:
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = set()
    for pkg, folder in setup["package-dir"].items():
        for init in (ROOT / folder).rglob("__init__.py"):
            found.add(".".join((pkg, *init.parent.relative_to(ROOT / folder).parts)))
    assert found == set(setup["packages"]), found ^ set(setup["packages"])
    assert all(p == "flapinv" or p.startswith("flapinv.") for p in found)


def _imports(path: Path) -> set[str]:
    """Every module a Python file imports (top level or inside functions)."""
    import ast

    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return names


def test_flight_code_never_imports_the_offline_rig() -> None:
    """What would run on the vehicle (controller/ and mavlink_bridge/ outside their sim/ and hil/
    rigs and CLIs) imports neither the physics plant's rig nor the HIL rig: the bridge reads the
    wing characterization from its file instead of sweeping the plant at start-up."""
    rigs = ("flapinv.controller.sim", "flapinv.mavlink_bridge.hil")
    flight = [
        p
        for folder in ("controller", "mavlink_bridge")
        for p in sorted((ROOT / folder).glob("*.py"))
        if p.name != "cli.py"
    ]
    assert len(flight) > 15
    bad = {
        f"{p.relative_to(ROOT)}: {name}"
        for p in flight
        for name in _imports(p)
        if any(name == r or name.startswith(r + ".") for r in rigs)
    }
    assert not bad, sorted(bad)


def test_the_lock_pins_every_declared_dependency_within_its_range() -> None:
    """requirements.lock (scripts/lock.py) holds one exact pin per package, and every dependency of
    pyproject.toml (the test extra included) is pinned at a version its specifier allows."""
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    lines = [ln for ln in (ROOT / "requirements.lock").read_text().splitlines() if ln and not ln.startswith("#")]
    pins = {}
    for line in lines:
        name, _, version = line.partition("==")
        assert version and canonicalize_name(name) not in pins, line
        pins[canonicalize_name(name)] = version
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = [*project["dependencies"], *project["optional-dependencies"]["test"]]
    for text in declared:
        req = Requirement(text)
        version = pins.get(canonicalize_name(req.name))
        assert version is not None, f"{req.name} is not in requirements.lock; run scripts/lock.py"
        assert req.specifier.contains(version, prereleases=True), (text, version)
    assert pins["torch"] == "2.13.0"
