"""``flapinv hil replay``: drive the bridge from a fixture and check it against the golden outputs.

The autopilot's packets of ``session.tlog`` (by source system/component) are fed to a fresh
bridge built from the fixture's model (or ``model``), optionally faulted
(:mod:`~flapinv.mavlink_bridge.hil.inject`), filtered by message type and started at ``seek_s``:

- lockstep: on the simulated clock of :mod:`~flapinv.mavlink_bridge.hil.session` (deterministic; any
  speed, ``rate`` None = as fast as possible); an unfiltered, unfaulted replay must reproduce the
  golden outputs (:func:`~flapinv.mavlink_bridge.hil.fixture.compare_outputs`, floats within the
  fixture's tolerances);
- real time: the bridge runs in its own process (:mod:`~flapinv.mavlink_bridge.serve`, numeric
  libraries on one thread each) behind a real UDP socket on 127.0.0.1, as on a vehicle, and the
  replayer (the autopilot's side) sends each packet at its fixture time / ``rate``; the wing
  commands are matched to the golden ones by (setpoint time, wing) on every field but
  ``time_usec``, and the latency setpoint sent → last wing command received is measured.

The summary reports outputs, setpoints answered, missing commands, deadline misses (a command that
arrives after its wingbeat started), latency p50/p99, failsafe entries/recoveries (times), the
bridge's counters and the injected faults; ``ok`` is False on any golden difference, lost
command or crash of the bridge.
"""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from flapinv.controller.inverse import open_model
from flapinv.controller.vehicle import vehicle_by_name
from flapinv.errors import FlapinvError
from flapinv.mavlink_bridge import dialect
from flapinv.mavlink_bridge.assemble import build_bridge
from flapinv.mavlink_bridge.core import (
    F_FAILSAFE,
    FAILSAFE,
    BridgeConfig,
)
from flapinv.mavlink_bridge.hil import inject
from flapinv.mavlink_bridge.hil.fixture import (
    EPOCH_US,
    META,
    compare_outputs,
    decode_packets,
    open_fixture,
    read_golden,
)
from flapinv.mavlink_bridge.hil.session import replay_lockstep
from flapinv.mavlink_bridge.hil.tlog import read_tlog

KINEMATICS = "FLAPINV_WING_KINEMATICS"
SETPOINT_IDS = (82, 60501)  # SET_ATTITUDE_TARGET, FLAPINV_WRENCH_SETPOINT
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)


@dataclass(frozen=True)
class ReplayOptions:
    """``lockstep`` or real time, ``rate`` (× real time; None = max, lockstep only), ``inject``
    spec, ``seek_s`` start (s of fixture time), ``duration_s`` (None = to the end), ``types``
    (message types delivered; None = all), ``model`` (None = the fixture's), ``seed`` of the
    injection, ``port`` of the real-time bridge (0 = any free port), ``profile`` (real time: the
    bridge process times each stage of the hot path), ``busy_poll`` (real time: the bridge polls its
    socket instead of sleeping, :class:`~flapinv.mavlink_bridge.link.Endpoint`) and ``inference``
    (what runs the model, ``BridgeConfig.inference``; None = the fixture's bridge config)."""

    lockstep: bool = True
    rate: float | None = None
    inject: str | None = None
    seek_s: float = 0.0
    duration_s: float | None = None
    types: tuple[str, ...] | None = None
    model: Path | None = None
    seed: int = 0
    port: int = 0
    profile: bool = False
    busy_poll: bool = False
    inference: str | None = None


def autopilot_packets(fixture: Any) -> list[tuple[int, bytes]]:
    """``(boot time µs, packet)`` of the autopilot's packets in the fixture's tlog."""
    ap = fixture.meta["autopilot"]
    sys_id, comp_id = ap["system"], ap["component"]
    out = []
    for ts, pkt in read_tlog(fixture.session):
        if pkt[0] == 0xFD and pkt[5] == sys_id and pkt[6] == comp_id:
            out.append((ts - EPOCH_US, pkt))
    if not out:
        raise FlapinvError(
            f"{fixture.session}: no packet of the autopilot (system {sys_id}, component {comp_id}) in the "
            "session; not a recorded fixture — regenerate it (hil_fixtures/regenerate.sh)"
        )
    return out


def _type_ids(types: tuple[str, ...]) -> set[int]:
    mod = dialect.load()
    ids = set()
    for name in types:
        mid = getattr(mod, f"MAVLINK_MSG_ID_{name.upper()}", None)
        if mid is None:
            raise FlapinvError(
                f"--types {name!r}: not a message of the flapinv dialect; give message names such "
                "as HEARTBEAT, SET_ATTITUDE_TARGET, FLAPINV_WRENCH_SETPOINT"
            )
        ids.add(mid)
    return ids


def replay(path: Path, opts: ReplayOptions) -> dict[str, Any]:
    """Replay one fixture (see the module docstring); the JSON-able summary."""
    fixture = open_fixture(path)
    if opts.model is None:
        fixture.check_model()
    model = fixture.model if opts.model is None else Path(opts.model)
    if opts.rate is not None and not (opts.rate > 0 and np.isfinite(opts.rate)):
        raise FlapinvError(f"--rate {opts.rate}: must be a positive number or max")
    if not opts.lockstep and opts.rate is None:
        raise FlapinvError("--rate max needs --lockstep: a real-time replay needs a finite rate (e.g. 1 or 10)")
    if not (np.isfinite(opts.seek_s) and opts.seek_s >= 0):
        raise FlapinvError(f"--seek {opts.seek_s}: must be a finite number of seconds >= 0")
    if opts.duration_s is not None and not (np.isfinite(opts.duration_s) and opts.duration_s > 0):
        raise FlapinvError(f"--duration {opts.duration_s}: must be a finite number of seconds > 0")
    injection = inject.parse_injection(opts.inject)
    packets = autopilot_packets(fixture)
    end_us = int(fixture.meta["end_us"])
    start_us = int(round(opts.seek_s * 1e6)) & ~3
    if opts.duration_s is not None:
        end_us = min(end_us, start_us + int(round(opts.duration_s * 1e6)))
    if not 0 <= start_us < end_us:
        raise FlapinvError(f"--seek {opts.seek_s}: must lie in [0, {fixture.meta['end_us'] / 1e6:.2f}) s")
    packets = [(t, p) for t, p in packets if start_us <= t <= end_us]
    if opts.types:
        ids = _type_ids(opts.types)
        packets = [(t, p) for t, p in packets if inject.msg_id(p) in ids]
    fed = inject.apply(injection, packets, opts.seed) if injection.active else packets
    bridge_meta = dict(fixture.meta["bridge"], lockstep=opts.lockstep)
    if opts.inference is not None:
        bridge_meta["inference"] = opts.inference
    config = BridgeConfig.from_dict(bridge_meta, f"{fixture.root / META}: bridge")
    vehicle = fixture.meta["autopilot"]["vehicle"]
    golden = read_golden(fixture.golden)
    # a replay from the start of an unfaulted fixture must reproduce the golden outputs up to its end
    exact = not injection.active and not opts.types and start_us == 0
    golden = [g for g in golden if g["t_us"] <= end_us]
    if opts.lockstep:
        bridge = build_bridge(model, vehicle, config, fixture.characterization)
        t0, cpu0 = time.perf_counter(), time.thread_time()
        outputs = replay_lockstep(fed, bridge, end_us, opts.rate, start_us)
        wall, cpu = time.perf_counter() - t0, time.thread_time() - cpu0
        decoded = decode_packets(outputs)
        summary = _summary(
            fixture,
            bridge.stats.as_dict(),
            _state(bridge.state),
            decoded,
            packets,
            wall,
            (end_us - start_us) / 1e6,
            opts,
            injection,
        )
        summary["latency_ms"] = {"p50": 0.0, "p99": 0.0, "note": "lockstep: simulated time, zero by construction"}
        summary["cpu_s"] = cpu
        summary["x_real_time_cpu"] = summary["simulated_s"] / cpu if cpu > 0 else None
        if exact:
            ignore = fixture.meta.get("ignore_fields", [])
            diffs = compare_outputs(
                golden,
                decoded,
                ignore=ignore,
                abs_tol=fixture.meta["tolerance"]["abs"],
                rel_tol=fixture.meta["tolerance"]["rel"],
            )
            summary["golden"] = {"compared": len(golden), "differences": diffs}
    else:
        decoded, latency, missing, late, child, wall = _realtime(
            model, vehicle, config, fed, start_us, opts, fixture.characterization
        )
        summary = _summary(
            fixture,
            child.pop("bridge"),
            child.pop("state"),
            [d for _, d in decoded],
            packets,
            wall,
            (end_us - start_us) / 1e6,
            opts,
            injection,
        )
        summary["latency_ms"] = {
            "n": len(latency),
            "p50": _pct(latency, 50),
            "p99": _pct(latency, 99),
            "p99.9": _pct(latency, 99.9),
            "max": float(np.max(latency)) if latency else None,
        }
        summary["latencies_ms"] = latency
        summary["bridge_process"] = child
        summary["setpoints_sent"] = sum(inject.msg_id(p) in SETPOINT_IDS for _, p in fed)
        summary["lost_setpoints"] = summary["setpoints_sent"] - summary["bridge"]["setpoints"]
        summary["missing_commands"] = missing
        summary["deadline_misses"] = late
        if exact:
            diffs = _match_kinematics(golden, [d for _, d in decoded])
            summary["golden"] = {"compared": sum(map(_answer, golden)), "differences": diffs}
    lost = summary.get("missing_commands", 0) if not injection.active else 0
    summary["ok"] = bool(not summary.get("golden", {}).get("differences") and not lost)
    return summary


def _answer(d: dict[str, Any]) -> bool:
    """A wing command that answers a setpoint (not a failsafe command)."""
    return d["type"] == KINEMATICS and not d["fields"]["flags"] & F_FAILSAFE


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _state(state: int) -> str:
    return "failsafe" if state == FAILSAFE else ("active" if state else "waiting")


def _summary(
    fixture: Any,
    stats: dict[str, Any],
    state: str,
    decoded: list[dict[str, Any]],
    packets: list,
    wall: float,
    sim_s: float,
    opts: ReplayOptions,
    injection: inject.Injection,
) -> dict[str, Any]:
    kin = [d for d in decoded if d["type"] == KINEMATICS]
    return {
        "fixture": str(fixture.root),
        "mode": "lockstep" if opts.lockstep else "real-time",
        "rate": "max" if opts.rate is None else opts.rate,
        "model": str(opts.model or fixture.meta["model"]),
        "seek_s": opts.seek_s,
        "simulated_s": sim_s,
        "wall_s": wall,
        "x_real_time": sim_s / wall if wall > 0 else None,
        "packets_in": len(packets),
        "outputs": len(decoded),
        "outputs_by_type": dict(
            sorted({t: sum(d["type"] == t for d in decoded) for t in {d["type"] for d in decoded}}.items())
        ),
        "wing_commands": len(kin),
        "failsafe_commands": sum(bool(d["fields"]["flags"] & F_FAILSAFE) for d in kin),
        "bridge": stats,
        "bridge_final_state": state,
        "injected": dict(sorted(injection.counts.items())),
    }


def _match_kinematics(golden: list[dict[str, Any]], got: list[dict[str, Any]], limit: int = 10) -> list[str]:
    want = {(g["fields"]["setpoint_time_ms"], g["fields"]["wing_id"]): g for g in golden if _answer(g)}
    have = {(d["fields"]["setpoint_time_ms"], d["fields"]["wing_id"]): d for d in got if _answer(d)}
    diffs = [
        f"command for setpoint t={k[0] / 1e3:.3f} s wing {k[1]} missing in the replay"
        for k in sorted(set(want) - set(have))
    ][:limit]
    keys = sorted(set(want) & set(have))
    diffs += compare_outputs(
        [want[k] for k in keys], [have[k] for k in keys], ignore=("time_usec", "seq"), compare_time=False, limit=limit
    )
    return diffs


def _drain(arrivals: list[tuple[float, bytes]], last_ms: int | None, n_wings: int, limit_s: float = 10.0) -> None:
    """Wait (at most ``limit_s``) until the last wing command of the last setpoint sent has arrived, so
    a bridge that fell behind can answer its backlog; then a short grace for stragglers."""
    deadline = time.monotonic() + limit_s
    checked = 0
    while last_ms is not None and time.monotonic() < deadline:
        new, checked = arrivals[checked:], len(arrivals)
        if any(
            _answer(d) and d["fields"]["setpoint_time_ms"] == last_ms and d["fields"]["wing_id"] == n_wings - 1
            for d in decode_packets([(0, pkt) for _, pkt in new])
        ):
            break
        time.sleep(0.05)
    time.sleep(0.1)


def _start_bridge(spec: dict[str, Any], timeout_s: float = 300.0) -> subprocess.Popen:
    """The bridge process of ``spec`` (:mod:`~flapinv.mavlink_bridge.serve`), once it listens."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "flapinv.mavlink_bridge.serve", json.dumps(spec)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    line = _read_line(proc, timeout_s)
    if line.strip() != "ready":
        proc.kill()
        proc.wait()
        raise FlapinvError(f"real-time replay: the bridge process did not start ({_child_error(line)})")
    return proc


def _pipe(stream: IO[str] | None) -> IO[str]:
    """A pipe of the bridge process (started with stdin and stdout pipes)."""
    if stream is None:
        raise FlapinvError("real-time replay: the bridge process has no pipe to talk through")
    return stream


def _read_line(proc: subprocess.Popen, timeout_s: float) -> str:
    out = _pipe(proc.stdout)
    ready, _, _ = select.select([out], [], [], timeout_s)
    return out.readline() if ready else ""


def _child_error(line: str) -> str:
    try:
        return json.loads(line)["error"]
    except (ValueError, KeyError, TypeError):
        return line.strip() or "no answer"


def _stop_bridge(proc: subprocess.Popen, timeout_s: float = 60.0) -> dict[str, Any]:
    """Close the bridge process's stdin; its summary."""
    _pipe(proc.stdin).close()
    line = _read_line(proc, timeout_s)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    try:
        out = json.loads(line)
    except ValueError:
        out = {"error": line.strip() or f"exit code {proc.returncode}"}
    if "error" in out:
        raise FlapinvError(f"real-time replay: the bridge process failed ({out['error']})")
    return out


def _realtime(
    model: Path | None,
    vehicle: str,
    config: BridgeConfig,
    fed: list[tuple[int, bytes]],
    start_us: int,
    opts: ReplayOptions,
    characterization: Path,
) -> tuple[list[tuple[float, dict[str, Any]]], list[float], int, int, dict[str, Any], float]:
    """Send ``fed`` to a bridge process over UDP at fixture time / rate; returns (decoded outputs
    with their arrival time, latencies ms, setpoints without a complete command, late commands,
    the bridge process's summary, wall seconds). Arrival times are the kernel's receive stamps
    (SO_TIMESTAMPNS), send times are taken right before each send, both on CLOCK_REALTIME: a stamp
    taken after ``sendto`` came late whenever the woken bridge preempted this process on a busy
    machine (the bridge's own read → sent time was then longer than the latency)."""
    if opts.rate is None:
        raise FlapinvError("--rate max needs --lockstep: a real-time replay needs a finite rate (e.g. 1 or 10)")
    rate = float(opts.rate)
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", opts.port))
    port = listener.getsockname()[1]
    listener.close()
    n_wings = vehicle_by_name(vehicle).n_wings
    if model is not None:
        open_model(model)  # a bad model path is this process's one-line error, before any process starts
    spec = {
        "model": str(model) if model is not None else None,
        "vehicle": vehicle,
        "characterization": str(characterization),
        "config": asdict(config),
        "port": port,
        "rate": rate,
        "profile": opts.profile,
        "busy_poll": opts.busy_poll,
    }
    proc = _start_bridge(spec)
    arrivals: list[tuple[float, bytes]] = []
    stop = threading.Event()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    sock.settimeout(0.05)

    def receive() -> None:
        while not stop.is_set():
            try:
                data, anc, _, _ = sock.recvmsg(65536, 64)
            except TimeoutError:
                continue
            except OSError:
                return
            stamp = next(
                (
                    int.from_bytes(d[:8], "little") + int.from_bytes(d[8:16], "little") * 1e-9
                    for lvl, typ, d in anc
                    if lvl == socket.SOL_SOCKET and typ == SO_TIMESTAMPNS
                ),
                time.time(),
            )
            arrivals.append((stamp, data))

    rx = threading.Thread(target=receive, daemon=True)
    sent_at: dict[int, float] = {}
    child: dict[str, Any] | None = None
    try:
        sock.sendto(b"", ("127.0.0.1", port))  # let the bridge learn our address before the first packet
        rx.start()
        wall0 = time.time()
        for t, pkt in fed:
            due = wall0 + (t - start_us) / 1e6 / rate
            delay = due - time.time()
            if delay > 0:
                time.sleep(delay)
            t_send = time.time()
            sock.sendto(pkt, ("127.0.0.1", port))
            if inject.msg_id(pkt) in SETPOINT_IDS:
                sent_at.setdefault(int.from_bytes(pkt[10:14], "little"), t_send)
            if proc.poll() is not None:
                raise FlapinvError(f"real-time replay: the bridge process exited (code {proc.returncode})")
        _drain(arrivals, max(sent_at, default=None), n_wings)
        wall = time.time() - wall0
        child = _stop_bridge(proc)
    finally:
        stop.set()
        rx.join(1.0)
        sock.close()
        if child is None and proc.poll() is None:
            proc.kill()
            proc.wait()
    decoded = []
    for t_arr, data in arrivals:
        for d in decode_packets([(0, data)]):
            decoded.append((t_arr, d))
    done: dict[int, float] = {}
    first_arrival: dict[tuple[int, int], float] = {}
    for t_arr, d in decoded:
        if not _answer(d):
            continue
        f = d["fields"]
        ms = f["setpoint_time_ms"]
        if f["wing_id"] == n_wings - 1 and ms in sent_at:
            done[ms] = t_arr
        fixture_us = start_us + (t_arr - wall0) * 1e6 * rate
        key = (f["beat_start_usec"], f["wing_id"])
        first_arrival[key] = min(first_arrival.get(key, fixture_us), fixture_us)
    # a deadline miss: a wingbeat that started before any command for it arrived
    late = sum(t >= beat for (beat, _), t in first_arrival.items())
    latency = [(done[ms] - sent_at[ms]) * 1e3 for ms in sorted(done)]
    missing = len(set(sent_at) - set(done))
    return decoded, latency, missing, late, child, wall
