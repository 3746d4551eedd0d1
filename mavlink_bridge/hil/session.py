"""Lockstep sessions: autopilot and bridge on one simulated clock, no sockets, deterministic.

The clock visits every packet time and a :data:`POLL_US` grid; at each time the packets due are
delivered first, then the bridge's timers run (:meth:`BridgeCore.poll`), then its outputs go back.
Recording (:func:`record`) and lockstep replay (:func:`replay_lockstep`) use the same rule, so a
replay of an unmodified fixture reproduces the recorded outputs exactly.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from flapinv.mavlink_bridge.core import BridgeCore
from flapinv.mavlink_bridge.hil.autopilot import AutopilotSim
from flapinv.mavlink_bridge.hil.fixture import EPOCH_US
from flapinv.mavlink_bridge.hil.tlog import TlogWriter

POLL_US = 10_000
Packets = list[tuple[int, bytes]]


def record(
    autopilot: AutopilotSim,
    bridge: BridgeCore,
    tlog: TlogWriter | None = None,
    progress: Callable[[float], None] | None = None,
) -> Packets:
    """Fly ``autopilot`` with ``bridge`` in lockstep; log both directions to ``tlog``; return the
    bridge's outputs ``(t_us, packet)``."""
    ticks = {t & ~3 for t in autopilot.tick_times()}
    end = max(ticks)
    outputs: Packets = []
    for t in sorted(ticks | set(range(0, end + 1, POLL_US))):
        if t in ticks:
            autopilot.tick(t)
            for pkt in autopilot.take():
                if tlog is not None:
                    tlog.write(EPOCH_US + t, pkt)
                bridge.receive(pkt, t)
        bridge.poll(t)
        for pkt in bridge.take():
            if tlog is not None:
                tlog.write(EPOCH_US + t, pkt)
            outputs.append((t, pkt))
            autopilot.receive(pkt, t)
        if progress is not None and t in ticks:
            progress(t / end)
    return outputs


def replay_lockstep(
    packets: Sequence[tuple[int, bytes]], bridge: BridgeCore, end_us: int, rate: float | None = None, start_us: int = 0
) -> Packets:
    """Deliver ``packets`` ``(t_us, packet)`` (sorted by time) to ``bridge`` on the simulated
    clock up to ``end_us``; ``rate`` paces it against the wall clock (None = as fast as possible)."""
    grid = sorted({t for t, _ in packets} | set(range(start_us, end_us + 1, POLL_US)))
    outputs: Packets = []
    i, n = 0, len(packets)
    wall0 = time.perf_counter()
    for t in grid:
        if rate is not None:
            delay = (t - start_us) / 1e6 / rate - (time.perf_counter() - wall0)
            if delay > 0:
                time.sleep(delay)
        while i < n and packets[i][0] <= t:
            bridge.receive(packets[i][1], t)
            i += 1
        bridge.poll(t)
        outputs.extend((t, pkt) for pkt in bridge.take())
    return outputs
