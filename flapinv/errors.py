"""User-facing errors: one line naming the file/field, the problem and the fix."""

from __future__ import annotations


class FlapinvError(Exception):
    """Bad input or configuration. The CLI prints ``flapinv: error: <message>`` and exits 2."""

    exit_code = 2


class DataFormatError(FlapinvError):
    """A data file is malformed (wrong shape, NaN/Inf, missing key, truncated, bad hash)."""
