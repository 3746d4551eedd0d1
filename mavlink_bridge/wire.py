"""MAVLink 2 frames of the bridge's per-setpoint messages, packed and parsed without pymavlink's
per-byte machinery.

pymavlink packs a message by building a message object, a header object and a bytearray
(~40 µs per wing command on this machine, three per setpoint). :func:`pack` writes the same frame
from the wire-order payload values directly: the message class's own ``struct`` (so the same
float32 rounding), trailing zero bytes of the payload stripped (MAVLink 2), the header with the
sender's ``seq``/system/component, and the CRC-16/MCRF4XX over header, payload and the class's
``crc_extra`` (fastcrc when pymavlink uses it, else pymavlink's own accumulator). Frames are
unsigned, as the bridge sends them. Byte-identical to ``cls(...).pack(mav)`` (tested on random
values for every message type used here); the HIL fixtures' golden outputs check it too.

:class:`FrameDecoder` is the other direction: one whole unsigned MAVLink 2 frame → the message
object ``MAVLink.decode`` makes of it (same class, fields, header, CRC and buffer; tested against
it; a received datagram 28 → 12 µs in ``benchmarks/bench_hotpath.py``): the header and CRC from
the bytes directly, the payload's field order and the constructor's constant attributes planned
once per message type. A CRC mismatch raises the same ``MAVError``; a signed frame, an unknown
message id or a frame whose length field disagrees go to ``MAVLink.decode`` itself.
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


def _checksum(body: bytes, cls: Any) -> int:
    """The frame checksum of ``body`` (header after the magic byte, and payload) of message class
    ``cls``: the CRC over it and the class's ``crc_extra``."""
    return _crc(body + bytes((cls.crc_extra,)))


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
    return frame + struct.pack("<H", _checksum(frame[1:], cls))


class FrameDecoder:
    """``MAVLink.decode`` of one unsigned MAVLink 2 frame for the receiving link ``mav`` (see the
    module docstring); the message plan of each type is made on its first frame."""

    def __init__(self, mav: Any, mod: Any) -> None:
        self._mav = mav
        self._mod = mod
        self._plans: dict[int, Plan] = {}

    def decode(self, frame: bytes) -> Any:
        """The message of ``frame``; raises the dialect's ``MAVError`` for a bad CRC."""
        mod, mav = self._mod, self._mav
        if frame[0] != 0xFD or frame[2] or mav.signing.secret_key is not None or len(frame) != frame[1] + 12:
            return mav.decode(bytearray(frame))
        _, mlen, _, compat, seq, system, component, low, high = _HEADER.unpack_from(frame)
        msg_id = low | high << 16
        cls = mod.mavlink_map.get(msg_id)
        if cls is None:
            return mav.decode(bytearray(frame))
        crc = frame[-2] | frame[-1] << 8
        want = _checksum(frame[1:-2], cls)
        if crc != want and not mod.MAVLINK_IGNORE_CRC:  # pymavlink's message text
            raise mod.MAVError(f"invalid MAVLink CRC in msgID {msg_id} 0x{crc:04x} should be 0x{want:04x}")
        unpacker = cls.unpacker
        payload = frame[10:-2]
        if len(payload) < unpacker.size:
            payload += bytes(unpacker.size - len(payload))
        values = unpacker.unpack(payload[: unpacker.size])
        plan = self._plans.get(msg_id)
        if plan is None:
            plan = self._plans[msg_id] = _plan(cls, values)
        fields, strings, names, constant = plan
        args: list[Any] = [values[a] if b is None else list(values[a:b]) for a, b in fields]
        for i in strings:
            args[i] = args[i].rstrip(b"\x00")
        if constant is None:
            msg = cls(*args)
            msg._signed = False
        else:  # the constructor's attributes without it: its constant ones, then the fields
            msg = cls.__new__(cls)
            msg.__dict__.update(constant)
            msg.__dict__.update(zip(names, args))
        attrs = msg.__dict__
        msgbuf = bytearray(frame)
        attrs["_msgbuf"] = msgbuf
        attrs["_payload"] = msgbuf[6:-2]
        attrs["_crc"] = crc
        attrs["_header"] = mod.MAVLink_header(msg_id, 0, compat, mlen, seq, system, component)
        return msg


Plan = tuple[list[tuple[int, int | None]], list[int], list[str], dict[str, Any] | None]


def _plan(cls: Any, values: tuple[Any, ...]) -> Plan:
    """Where each constructor argument of ``cls`` lies in its unpacked wire tuple ``values``:
    ``(first, None)`` for a single value or a string, ``(first, end)`` for an array (pymavlink's
    decode rule); which arguments are strings (NUL-terminated on the wire); the argument names;
    and the attributes the constructor sets that do not depend on the message (made once from an
    instance: class constants, ``None``s, ``_signed`` False as decode sets it), or None where the
    constructor derives more (a string field's raw bytes), so that it runs for each message."""
    lengths = cls.lengths
    fields: list[tuple[int, int | None]] = []
    strings = []
    for i, order in enumerate(cls.orders):
        n = lengths[order]
        tip = sum(lengths[:order])
        if isinstance(values[tip], bytes):
            strings.append(i)
        fields.append((tip, None) if n == 1 or isinstance(values[tip], bytes) else (tip, tip + n))
    names = list(cls.fieldnames)
    template = cls(*[values[a] if b is None else list(values[a:b]) for a, b in fields])
    extra = set(vars(template)) - {*names, "_header", "_msgbuf", "_payload", "_crc"}
    if strings or not extra <= _CONSTANT_ATTRS:  # e.g. a string's raw bytes: the constructor runs
        return fields, strings, names, None
    constant = {k: getattr(template, k) for k in sorted(extra)}
    constant["_signed"] = False
    return fields, strings, names, constant


_CONSTANT_ATTRS = {"_fieldnames", "_type", "_signed", "_link_id", "_instances", "_instance_field", "_instance_offset"}
"""Attributes pymavlink's message constructors set from the class alone (``MAVLink_message`` and
the generated classes)."""
