"""``.tlog`` files: records of an 8-byte big-endian µs timestamp followed by one raw MAVLink packet.

The same layout MAVProxy and QGroundControl write and ``pymavlink.mavutil`` reads. Written here
(pymavlink's ``setup_logfile`` writes nothing on UDP links) into a temporary file that is
renamed on :meth:`TlogWriter.close`, so a crash never leaves a half-written log. The reader
splits records by the MAVLink 2 (0xFD) or 1 (0xFE) frame length, so it needs no dialect.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from flapinv.atomic import atomic_path
from flapinv.errors import FlapinvError

_TS = struct.Struct(">Q")


class TlogWriter:
    """Append ``(timestamp_us, packet)`` records; the file appears at ``path`` on ``close()``."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._ctx = atomic_path(self.path)
        self._tmp = self._ctx.__enter__()
        self._f: BinaryIO = open(self._tmp, "wb")
        self.records = 0

    def write(self, timestamp_us: int, packet: bytes) -> None:
        self._f.write(_TS.pack(int(timestamp_us) & ~3))
        self._f.write(packet)
        self.records += 1

    def close(self) -> None:
        self._f.close()
        self._ctx.__exit__(None, None, None)

    def abort(self) -> None:
        """Discard the log (the target is left as it was)."""
        self._f.close()
        try:
            self._ctx.__exit__(RuntimeError, RuntimeError("aborted"), None)
        except RuntimeError:
            pass


def frame_length(buf: bytes, at: int) -> int:
    """Length of the MAVLink frame starting at ``buf[at]`` (header, payload, CRC, signature)."""
    magic = buf[at]
    if magic == 0xFD:
        n = buf[at + 1]
        signed = buf[at + 2] & 0x01
        return 10 + n + 2 + (13 if signed else 0)
    if magic == 0xFE:
        return 6 + buf[at + 1] + 2
    raise ValueError(f"byte 0x{magic:02x} at offset {at} is not a MAVLink start marker")


def read_tlog(path: Path) -> Iterator[tuple[int, bytes]]:
    """``(timestamp_us, packet)`` of every record of a ``.tlog``."""
    path = Path(path)
    try:
        buf = path.read_bytes()
    except OSError as exc:
        raise FlapinvError(f"{path}: cannot read the tlog ({exc.strerror})") from None
    i = 0
    while i < len(buf):
        if i + _TS.size + 2 > len(buf):
            raise FlapinvError(f"{path}: truncated record at byte {i}; regenerate the fixture")
        (ts,) = _TS.unpack_from(buf, i)
        try:
            n = frame_length(buf, i + _TS.size)
        except (ValueError, IndexError) as exc:
            raise FlapinvError(f"{path}: not a tlog at byte {i} ({exc})") from None
        end = i + _TS.size + n
        if end > len(buf):
            raise FlapinvError(f"{path}: truncated record at byte {i}; regenerate the fixture")
        yield ts, buf[i + _TS.size : end]
        i = end
