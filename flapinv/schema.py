"""One reader and one shape check for every JSON and TOML file the project reads.

:func:`read_json` / :func:`read_toml` turn a missing, unreadable, non-UTF-8 or malformed file
into one :class:`~flapinv.errors.FlapinvError` line naming the file and the fix;
:func:`check` then verifies the fields a reader is about to use against a small spec, so a
wrong-typed or incomplete file is refused naming the field instead of failing later with a
``KeyError`` or ``TypeError``.

Spec language: a type (``str``, ``int``, ``float``, ``bool``, ``dict``, ``list``; ``int``
never accepts ``True``/``False``, ``float`` accepts finite ints and floats), a one-element
list ``[spec]`` (a list whose every item matches), a dict ``{"key": spec}`` (an object with at
least these keys; a key ending in ``?`` is optional), or a tuple of specs (any one matches).
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any

from flapinv.errors import FlapinvError

Spec = Any
_NAMES = {
    str: "a string",
    int: "a whole number",
    float: "a finite number",
    bool: "true or false",
    dict: "an object",
    list: "a list",
}


def read_text(path: str | Path, what: str, fix: str) -> str:
    """The UTF-8 text of ``path``; missing, a folder, unreadable or not UTF-8 is one line."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FlapinvError(f"{path}: missing {what}; {fix}") from None
    except IsADirectoryError:
        raise FlapinvError(f"{path}: is a folder, not the {what} file; {fix}") from None
    except UnicodeDecodeError as exc:
        raise FlapinvError(f"{path}: {what} is not UTF-8 text ({exc.reason} at byte {exc.start}); {fix}") from None
    except OSError as exc:
        raise FlapinvError(f"{path}: cannot read {what} ({exc.strerror}); {fix}") from None


def read_json(path: str | Path, what: str, fix: str, spec: Spec = None) -> Any:
    """The JSON value of ``path`` (checked against ``spec`` if given); any problem is one line."""
    path = Path(path)
    return parse_json(read_text(path, what, fix), str(path), what, fix, spec)


def parse_json(text: str, source: str, what: str, fix: str, spec: Spec = None) -> Any:
    """The JSON value of ``text`` (``what`` read from ``source``; NaN/Infinity refused), checked
    against ``spec`` if given; any problem is one line."""
    try:
        value = json.loads(text, parse_constant=_no_constant)
    except (json.JSONDecodeError, ValueError) as exc:
        raise FlapinvError(f"{source}: corrupt {what} ({exc}); {fix}") from None
    return value if spec is None else check(value, spec, f"{source}: {what}", fix)


def read_json_lines(path: str | Path, what: str, fix: str, spec: Spec = None) -> list[Any]:
    """Every non-empty line of a JSON-lines file, each checked like :func:`read_json`."""
    path = Path(path)
    rows = []
    for n, line in enumerate(read_text(path, what, fix).splitlines(), 1):
        if not line.strip():
            continue
        try:
            value = json.loads(line, parse_constant=_no_constant)
        except (json.JSONDecodeError, ValueError) as exc:
            raise FlapinvError(f"{path}: line {n}: corrupt {what} ({exc}); {fix}") from None
        rows.append(value if spec is None else check(value, spec, f"{path}: line {n}: {what}", fix))
    return rows


def read_toml(path: str | Path, what: str, fix: str, spec: Spec = None) -> dict[str, Any]:
    """The tables of a TOML file (checked against ``spec`` if given); any problem is one line."""
    path = Path(path)
    text = read_text(path, what, fix)
    try:
        value = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FlapinvError(f"{path}: {what} is not valid TOML ({exc}); {fix}") from None
    return value if spec is None else check(value, spec, f"{path}: {what}", fix)


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not JSON")


def _describe(spec: Spec) -> str:
    if isinstance(spec, tuple):
        return " or ".join(_describe(s) for s in spec)
    if isinstance(spec, list):
        return f"a list of {_describe(spec[0]).removeprefix('a ').removeprefix('an ')}s"
    if isinstance(spec, dict):
        return "an object"
    return _NAMES.get(spec, getattr(spec, "__name__", str(spec)))


def _matches(value: Any, spec: Spec) -> bool:
    if isinstance(spec, tuple):
        return any(_matches(value, s) for s in spec)
    if isinstance(spec, list):
        return isinstance(value, list)
    if isinstance(spec, dict):
        return isinstance(value, dict)
    if spec is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if spec is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, spec)


def _short(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, float) or math.isfinite(value) else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def check(value: Any, spec: Spec, source: str, fix: str, field: str = "") -> Any:
    """``value`` if it matches ``spec``; otherwise one line naming ``source``, the field and ``fix``."""
    where = f"field '{field}'" if field else "the file"
    if not _matches(value, spec):
        raise FlapinvError(f"{source}: {where} must be {_describe(spec)}, not {_short(value)}; {fix}")
    if isinstance(spec, tuple):
        spec = next(s for s in spec if _matches(value, s))
    if isinstance(spec, list):
        for i, item in enumerate(value):
            check(item, spec[0], source, fix, f"{field}[{i}]")
    elif isinstance(spec, dict):
        for key, sub in spec.items():
            name, optional = key.removesuffix("?"), key.endswith("?")
            full = f"{field}.{name}" if field else name
            if name not in value:
                if optional:
                    continue
                raise FlapinvError(f"{source}: missing field '{full}'; {fix}")
            check(value[name], sub, source, fix, full)
    return value
