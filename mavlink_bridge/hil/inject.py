"""Fault injection on the autopilot → bridge packet stream of a replay (seeded, deterministic).

Spec: comma list of ``name=value``:

- ``drop=P``: drop each packet with probability P;
- ``duplicate=P``: deliver a packet twice (the copy 1 ms later);
- ``reorder=P``: deliver a packet after the next one (swap);
- ``jitter=MS``: delay each packet by a uniform 0..MS ms (packets then arrive in delivery order);
- ``corrupt=P``: flip one random payload or CRC byte (a CRC error at the bridge);
- ``heartbeat-loss=START:DURATION``: drop every HEARTBEAT in [START, START + DURATION) s;
- ``blackout=START:DURATION``: drop every packet in that interval (link loss).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from flapinv.errors import FlapinvError

PROBABILITIES = ("drop", "duplicate", "reorder", "corrupt")
INTERVALS = ("heartbeat-loss", "blackout")
HEARTBEAT_ID = 0


@dataclass
class Injection:
    """Parsed spec (see the module docstring) and the ``counts`` of what was injected."""

    probabilities: dict[str, float] = field(default_factory=dict)
    jitter_ms: float = 0.0
    intervals: dict[str, tuple[float, float]] = field(default_factory=dict)
    counts: Counter = field(default_factory=Counter)

    @property
    def active(self) -> bool:
        return bool(self.probabilities or self.jitter_ms or self.intervals)


def parse_injection(spec: str | None) -> Injection:
    """An :class:`Injection` from ``--inject`` text; one-line error naming the bad item."""
    inj = Injection()
    if not spec:
        return inj
    for item in spec.split(","):
        try:
            _parse_item(inj, item.strip())
        except ValueError as exc:
            raise FlapinvError(f"--inject {item.strip()!r}: {exc}") from None
    return inj


def _number(text: str) -> float:
    """A finite number (ValueError for words, NaN and ±Inf)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ValueError(f"{text!r} is not a finite number")
    return value


def _parse_item(inj: Injection, item: str) -> None:
    """Add one ``name=value`` item to ``inj``; ValueError saying what a valid item looks like."""
    name, sep, value = item.partition("=")
    if not sep:
        raise ValueError("expected name=value")
    if name in PROBABILITIES:
        p = _number(value)
        if not 0.0 <= p <= 1.0:
            raise ValueError("a probability must lie in [0, 1]")
        inj.probabilities[name] = p
    elif name == "jitter":
        inj.jitter_ms = _number(value.removesuffix("ms"))
        if not 0.0 <= inj.jitter_ms <= 1000.0:
            raise ValueError("jitter must lie in [0, 1000] ms")
    elif name in INTERVALS:
        start, _, dur = value.partition(":")
        try:
            a, b = _number(start), _number(dur)
        except ValueError:
            a = b = math.nan
        if not (a >= 0 and b > 0):
            raise ValueError(
                f"START:DURATION need finite numbers of seconds, START >= 0 and DURATION > 0 (e.g. {name}=5:1)"
            )
        inj.intervals[name] = (a, b)
    else:
        raise ValueError(f"unknown fault; choose from {', '.join(PROBABILITIES + ('jitter',) + INTERVALS)}")


def msg_id(packet: bytes) -> int:
    """Message id of a MAVLink 2 packet (−1 for anything else)."""
    if len(packet) >= 10 and packet[0] == 0xFD:
        return packet[7] | packet[8] << 8 | packet[9] << 16
    return -1


def apply(injection: Injection, packets: list[tuple[int, bytes]], seed: int = 0) -> list[tuple[int, bytes]]:
    """The faulted stream ``(delivery_t_us, packet)`` sorted by delivery time; counts updated."""
    rng = np.random.default_rng(seed)
    p = injection.probabilities
    c = injection.counts
    out: list[tuple[int, bytes]] = []
    held: bytes | None = None
    for t, pkt in packets:
        u = rng.random(5)
        lost = False
        for name, (a, d) in injection.intervals.items():
            if a * 1e6 <= t < (a + d) * 1e6 and (name == "blackout" or msg_id(pkt) == HEARTBEAT_ID):
                c[name] += 1
                lost = True
        if lost:
            continue
        if u[0] < p.get("drop", 0.0):
            c["drop"] += 1
            continue
        if u[1] < p.get("corrupt", 0.0) and len(pkt) > 10:
            b = bytearray(pkt)
            i = int(rng.integers(10, len(b)))
            b[i] ^= int(rng.integers(1, 256))
            pkt = bytes(b)
            c["corrupt"] += 1
        if injection.jitter_ms:
            t = t + int(u[2] * injection.jitter_ms * 1000)
            c["jitter"] += 1
        if u[3] < p.get("duplicate", 0.0):
            out.append((t + 1000, pkt))
            c["duplicate"] += 1
        if held is None and u[4] < p.get("reorder", 0.0):
            held = pkt  # delivered right after the next packet
            c["reorder"] += 1
            continue
        out.append((t, pkt))
        if held is not None:
            out.append((t, held))
            held = None
    if held is not None:
        out.append((packets[-1][0], held))
    order = sorted(range(len(out)), key=lambda i: (out[i][0], i))
    return [out[i] for i in order]
