"""MAVLink 2 frames of the bridge's per-setpoint messages, packed without pymavlink's objects.

pymavlink packs a message by building a message object, a header object and a bytearray
(~40 µs per wing command on this machine, three per setpoint). :func:`pack` writes the same frame
from the wire-order payload values directly: the message class's own ``struct`` (so the same
float32 rounding), trailing zero bytes of the payload stripped (MAVLink 2), the header with the
sender's ``seq``/system/component, and the CRC-16/MCRF4XX over header, payload and the class's
``crc_extra`` (fastcrc when pymavlink uses it, else pymavlink's own accumulator). Frames are
unsigned, as the bridge sends them. Byte-identical to ``cls(...).pack(mav)`` (tested on random
values for every message type used here); the HIL fixtures' golden outputs check it too.
"""

from __future__ import annotations

import struct
from typing import Any

from flapinv.errors import FlapinvError

_HEADER = struct.Struct("<BBBBBBBHB")


def _crc_function() -> Any:
    """CRC-16/MCRF4XX of a byte string, as pymavlink computes it."""
    from pymavlink.generator import mavcrc

    if mavcrc.mcrf4xx is not None:
        fast = mavcrc.mcrf4xx
        return lambda data: fast(data, 0xFFFF)
    return lambda data: mavcrc.x25crc(data).crc


_crc = _crc_function()


def pack(mav: Any, cls: Any, *wire_values: Any) -> bytes:
    """The MAVLink 2 frame of message class ``cls`` with payload fields ``wire_values`` (in the
    class's wire order, arrays flattened: the order of its generated ``pack``) from sender ``mav``."""
    if mav.signing.sign_outgoing:
        raise FlapinvError("wire.pack writes unsigned frames; pack signed ones with pymavlink (msg.pack(mav))")
    payload = cls.unpacker.pack(*wire_values)
    payload = payload.rstrip(b"\x00") or payload[:1]
    msg_id = cls.id
    frame = (
        _HEADER.pack(253, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF, msg_id >> 16)
        + payload
    )
    return frame + struct.pack("<H", _crc(frame[1:] + bytes((cls.crc_extra,))))
