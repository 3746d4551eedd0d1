"""Real-time endpoints over pymavlink UDP connections (loopback in every test).

Each endpoint owns one ``mavutil`` connection (``udpin:HOST:PORT`` listens and answers the peers
it has heard, ``udpout:HOST:PORT`` talks first; any mavutil URL works) and one thread that waits
on its socket, stamps each datagram with its arrival time as it reads it, hands it to the
clock-free core and runs the core's timers (:class:`Endpoint`; the kernel's receive buffer is the
bounded queue). pymavlink sockets are non-blocking, so sending from the loop never waits on I/O. The heap alive
after set-up is frozen (:func:`freeze_heap`) so garbage collection does not stall the loop.
"""

from __future__ import annotations

import gc
import os
import select
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

from flapinv.errors import FlapinvError
from flapinv.mavlink_bridge import dialect

BURST = 64
DROPS_PERIOD_S = 0.5
SCHEMES = ("udpin", "udpout", "udp", "tcp", "tcpin")


def check_url(url: str) -> str:
    """``url`` if it is ``SCHEME:HOST:PORT`` (schemes :data:`SCHEMES`) with a host that resolves
    and a port in 1..65535; a one-line error naming the part to fix otherwise. pymavlink does not
    resolve a ``udpout`` host until it sends and then drops every packet silently, so an
    unresolvable host must be refused here, before the link starts."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in SCHEMES or not parts[1]:
        raise FlapinvError(f"{url!r}: expected a MAVLink URL such as udpin:127.0.0.1:14550 or udpout:127.0.0.1:14550")
    scheme, host, port = parts
    if not (port.isdigit() and 1 <= int(port) <= 65535):
        raise FlapinvError(f"{url!r}: cannot open: port {port!r} must be a number in 1..65535")
    kind = socket.SOCK_DGRAM if scheme.startswith("udp") else socket.SOCK_STREAM
    try:
        socket.getaddrinfo(host, int(port), socket.AF_INET, kind)
    except (OSError, UnicodeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise FlapinvError(
            f"{url!r}: cannot open: host {host!r} does not resolve ({reason}); "
            "give an IPv4 address or a known host name"
        ) from None
    return url


def connect(url: str, system: int, component: int) -> Any:
    """A pymavlink connection of ``url`` (checked by :func:`check_url`) with the flapinv dialect;
    one-line error if it cannot open."""
    check_url(url)
    dialect.load()
    from pymavlink import mavutil

    try:
        return mavutil.mavlink_connection(
            url, source_system=system, source_component=component, dialect=dialect.DIALECT, autoreconnect=False
        )
    except (OSError, ValueError) as exc:
        raise FlapinvError(f"{url}: cannot open the MAVLink connection ({exc})") from None


def freeze_heap() -> None:
    """Collect, then move every object alive after set-up (torch, onnxruntime, CasADi, the model)
    out of the collector's reach: a full collection of that heap took up to 150 ms, which showed
    up as control-step spikes; afterwards collections only scan what the loop allocates."""
    gc.collect()
    gc.freeze()


def socket_drops(sock: socket.socket) -> int:
    """Datagrams the kernel dropped on ``sock`` because its receive buffer was full (the ``drops``
    column of Linux's /proc/net/udp for the socket's inode; 0 for a stream socket or where the
    table cannot be read)."""
    try:
        inode = os.fstat(sock.fileno()).st_ino
        with open("/proc/net/udp", encoding="ascii") as table:
            for line in table.readlines()[1:]:
                fields = line.split()
                if len(fields) > 12 and int(fields[9]) == inode:
                    return int(fields[12])
    except (OSError, ValueError):
        pass
    return 0


class Endpoint:
    """One loop thread that waits on the connection's socket (``select``), hands each datagram to
    ``on_datagram(data, t_arrival)`` as it reads it, and calls ``on_idle(now)`` after every burst
    and at least every ``poll_s``; ``clock`` gives seconds (monotonic).

    One thread, no hand-off: a datagram is processed by the thread that read it, so no second
    thread has to be woken and given the GIL in between (a reader thread feeding a queue cost the
    bridge 0.4–0.5 ms p99 between arrival and processing). The kernel's receive buffer is the
    bounded queue: a flood fills it and the kernel drops (and counts, :attr:`queue_drops`) what
    does not fit, so memory never grows; at most ``burst`` datagrams are read before the timers
    run again, so a flood does not starve them either.

    ``busy_poll``: never sleep in ``select`` (poll the socket in a loop; the timers still run every
    ``poll_s``). It keeps one core at 100 % so that the loop's caches are not handed to other work
    while it waits: on a virtual machine whose host reuses an idle vCPU's caches, the setpoint that
    follows a 20 ms sleep is processed ~2× slower than a hot loop would (docs/realtime.md §4). For a
    dedicated core (a companion computer's); off by default."""

    def __init__(
        self,
        conn: Any,
        on_datagram: Callable[[bytes, float], None],
        on_idle: Callable[[float], None],
        clock: Callable[[], float] = time.monotonic,
        poll_s: float = 0.002,
        burst: int = BURST,
        busy_poll: bool = False,
    ) -> None:
        self.conn = conn
        self.on_datagram, self.on_idle, self.clock, self.poll_s = on_datagram, on_idle, clock, poll_s
        self.burst, self.busy_poll = burst, busy_poll
        self.received = 0
        self.errors: list[BaseException] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True, name="mav-loop")
        self._drops_base = socket_drops(conn.port)
        self._drops, self._drops_next = 0, 0.0

    @property
    def queue_drops(self) -> int:
        """Datagrams the kernel dropped since the endpoint opened (receive buffer full), read
        from the kernel at most every ``DROPS_PERIOD_S`` (the loop asks on every timer run)."""
        now = self.clock()
        if now >= self._drops_next:
            self._drops = socket_drops(self.conn.port) - self._drops_base
            self._drops_next = now + DROPS_PERIOD_S
        return self._drops

    def start(self) -> Endpoint:
        self._thread.start()
        return self

    def alive(self) -> bool:
        """Whether the loop thread still runs (it stops on :meth:`stop` or an error)."""
        return self._thread.is_alive()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._thread.join(timeout)

    def close(self) -> None:
        self.stop()
        self.conn.close()

    def send(self, packet: bytes) -> None:
        self.conn.write(packet)

    def _loop(self) -> None:
        port, recv, clock = self.conn.port, self.conn.recv, self.clock
        wait = 0.0 if self.busy_poll else self.poll_s
        next_idle = 0.0
        try:
            while not self._stop.is_set():
                ready, _, _ = select.select([port], [], [], wait)
                for _ in range(self.burst if ready else 0):
                    data = recv()
                    if not data:
                        break
                    self.received += 1
                    self.on_datagram(bytes(data), clock())
                now = clock()
                if ready or now >= next_idle:
                    self.on_idle(now)
                    next_idle = now + self.poll_s
        except BaseException as exc:  # reported by the owner; the thread must not die silently
            self.errors.append(exc)
            self._stop.set()


class BridgeLink:
    """A :class:`~flapinv.mavlink_bridge.core.BridgeCore` served over ``url`` in real time (core
    time = µs of ``clock`` since start × ``rate``)."""

    def __init__(self, core: Any, url: str, rate: float = 1.0, busy_poll: bool = False) -> None:
        self.core = core
        self.rate = rate
        self.conn = connect(url, core.config.system, core.config.component)
        self.t0 = time.monotonic()
        self.lock = threading.Lock()
        self.endpoint = Endpoint(self.conn, self._datagram, self._idle, busy_poll=busy_poll)
        self.step_times: list[tuple[float, float, float]] = []

    def now_us(self, t: float) -> int:
        return int((t - self.t0) * 1e6 * self.rate)

    def _datagram(self, data: bytes, t: float) -> None:
        """Hand one datagram (read at ``t``) to the core and send what it answers; for a datagram
        that produced wing commands, :attr:`step_times` gets (s from its read to the start of its
        processing, s of processing until the last command was sent, CPU s of this thread in that
        processing: what it costs whatever else the machine runs)."""
        with self.lock:
            start, cpu = self.endpoint.clock(), time.thread_time()
            commands = self.core.stats.commands
            self.core.receive(data, self.now_us(t))
            self._flush()
            if self.core.stats.commands != commands:
                self.step_times.append((start - t, self.endpoint.clock() - start, time.thread_time() - cpu))

    def _idle(self, t: float) -> None:
        with self.lock:
            self.core.stats.queue_drops = self.endpoint.queue_drops
            self.core.poll(self.now_us(t))
            self._flush()

    def _flush(self) -> None:
        for pkt in self.core.take():
            self.endpoint.send(pkt)

    def start(self) -> BridgeLink:
        freeze_heap()
        self.t0 = time.monotonic()
        self.endpoint.start()
        return self

    def close(self) -> None:
        self.endpoint.close()
        if self.endpoint.errors:
            raise self.endpoint.errors[0]


class AutopilotLink:
    """A :class:`~flapinv.mavlink_bridge.hil.autopilot.AutopilotSim` served over ``url`` in real time:
    ticks paced by the wall clock, every packet both ways logged to ``tlog`` (if given)."""

    def __init__(self, sim: Any, url: str, tlog: Any = None, epoch_us: int | None = None) -> None:
        self.sim = sim
        self.conn = connect(url, sim.config.system, sim.config.component)
        self.ticks = [t & ~3 for t in sim.tick_times()]
        self.next = 0
        self.tlog = tlog
        self.epoch_us = int(time.time() * 1e6) if epoch_us is None else epoch_us
        self.lock = threading.Lock()
        self.done = threading.Event()
        self.t0 = time.monotonic()
        self.endpoint = Endpoint(self.conn, self._datagram, self._idle)

    def now_us(self, t: float) -> int:
        return int((t - self.t0) * 1e6)

    def _log(self, t_us: int, pkt: bytes) -> None:
        if self.tlog is not None:
            self.tlog.write(self.epoch_us + t_us, pkt)

    def _datagram(self, data: bytes, t: float) -> None:
        with self.lock:
            now = self.now_us(t)
            self._log(now, data)
            self.sim.receive(data, now)

    def _idle(self, t: float) -> None:
        with self.lock:
            now = self.now_us(t)
            while self.next < len(self.ticks) and self.ticks[self.next] <= now:
                self.sim.tick(self.ticks[self.next])
                self.next += 1
                for pkt in self.sim.take():
                    self._log(self.now_us(time.monotonic()), pkt)
                    self.endpoint.send(pkt)
            if self.next >= len(self.ticks):
                self.done.set()

    def run(self, grace_s: float = 0.3) -> dict[str, Any]:
        """Fly the whole session in real time; the autopilot's summary."""
        freeze_heap()
        self.t0 = time.monotonic()
        self.endpoint.start()
        try:
            total = self.ticks[-1] / 1e6 + 10.0
            while not self.done.wait(0.1):
                if self.endpoint.errors:
                    raise self.endpoint.errors[0]
                if time.monotonic() - self.t0 > total:
                    raise FlapinvError("autopilot-sim: the session overran its duration by 10 s (machine overloaded?)")
            time.sleep(grace_s)
        finally:
            self.endpoint.close()
        if self.endpoint.errors:
            raise self.endpoint.errors[0]
        out = self.sim.summary()
        out["queue_drops"] = self.endpoint.queue_drops
        return out
