"""Option validation shared by every verb: argparse ``type=`` functions and a one-line error parser.

A ``type=`` function turns an option's text into its value or raises
:class:`argparse.ArgumentTypeError` saying what a valid value is, so a bad value is refused while
the command line is parsed, before any work starts. :class:`OneLineParser` prints argparse's
errors the way :class:`~flapinv.errors.FlapinvError` is printed: one line
``flapinv: error: argument --NAME: <problem and fix>`` on stderr, exit code 2, no usage block.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from flapinv.atomic import check_output_path
from flapinv.errors import FlapinvError


class OneLineParser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` whose errors are one line (subparsers inherit it)."""

    def error(self, message: str) -> NoReturn:
        """Print ``flapinv: error: <message> (see PROG --help)`` and exit with the user-error code."""
        root = self.prog.split(" ", 1)[0]
        line = " ".join(f"{root}: error: {message} (see {self.prog} --help)".split())
        self.exit(FlapinvError.exit_code, line + "\n")


def _interval(low: float, high: float, low_open: bool) -> str:
    """The accepted range in words: ``> 0``, ``>= 0``, ``in (0, 600]``."""
    if math.isinf(high):
        return f"{'>' if low_open else '>='} {low:g}" if math.isfinite(low) else ""
    return f"in {'(' if low_open else '['}{low:g}, {high:g}]"


def finite_float(
    low: float = -math.inf, high: float = math.inf, *, low_open: bool = False, unit: str = ""
) -> Callable[[str], float]:
    """A ``type=`` accepting a finite number in [``low``, ``high``] (``(low, high]`` with
    ``low_open``); NaN, ±Inf, words and numbers outside the range are refused naming the range."""
    want = " ".join(w for w in ("a finite number", _interval(low, high, low_open), f"({unit})" if unit else "") if w)

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        above = value > low if low_open else value >= low
        if not (math.isfinite(value) and above and value <= high):
            raise argparse.ArgumentTypeError(f"{text!r} is not {want}")
        return value

    parse.__name__ = "number"
    return parse


def int_at_least(low: int) -> Callable[[str], int]:
    """A ``type=`` accepting a whole number >= ``low``."""

    def parse(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= {low}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= {low}")
        return value

    parse.__name__ = "integer"
    return parse


positive_float = finite_float(0.0, low_open=True)
non_negative_float = finite_float(0.0)
non_negative_int = int_at_least(0)
positive_int = int_at_least(1)


def from_flapinv_error(check: Callable[[str], object], strip: str = "") -> Callable[[str], str]:
    """A ``type=`` from a validator that raises :class:`FlapinvError` (its message, less a leading
    ``strip``, becomes the argparse error); the option keeps its text."""

    def parse(text: str) -> str:
        try:
            check(text)
        except FlapinvError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(strip)) from None
        return text

    parse.__name__ = getattr(check, "__name__", "value")
    return parse


def output_path(kind: str) -> Callable[[str], Path]:
    """A ``type=`` for an output file (``kind="file"``) or folder (``"dir"``): refused while the
    command line is parsed, before any work, when :func:`~flapinv.atomic.check_output_path` would."""

    def parse(text: str) -> Path:
        try:
            return check_output_path(text, kind, "")
        except FlapinvError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = "path"
    return parse


output_file = output_path("file")
output_dir = output_path("dir")
