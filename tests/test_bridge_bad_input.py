"""Bad input never stops the bridge or destroys a file (issue 18, items 1–3).

1. Bad message *content* over real UDP: every consumed field of every consumed message type set to
   NaN, ±Inf, 0 and float32 extremes, mixed with good traffic; the bridge rejects and counts per
   reason, keeps answering good setpoints, never answers a rejected one, and enters and leaves its
   failsafe when only bad setpoints or only bad state arrive; the CLI bridge survives the issue's
   reproduction (a zero quaternion, then a setpoint) and shows the counter in its status line.
2. Unchecked options: refused while parsing, one line, exit 2, nothing written.
3. ``hil record --out`` onto a file or a foreign folder: refused, the file byte-identical.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import os
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flapinv.cli.main import main
from flapinv.errors import FlapinvError
from flapinv.mavlink_bridge import checks, dialect
from flapinv.mavlink_bridge.assemble import build_bridge
from flapinv.mavlink_bridge.core import ACTIVE, F_FAILSAFE, FAILSAFE, BridgeConfig
from flapinv.mavlink_bridge.hil.autopilot import AutopilotConfig, AutopilotSim
from flapinv.mavlink_bridge.hil.inject import parse_injection
from flapinv.mavlink_bridge.hil.record import record_fixture
from flapinv.mavlink_bridge.hil.replay import ReplayOptions, replay
from flapinv.mavlink_bridge.link import BridgeLink

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "hil_fixtures"
MODEL = FIXTURES / "hover" / "model.onnx"
WING = FIXTURES / "hover" / "characterization.json"  # the same nominal wing and amplitude range without a model
NAN, INF = math.nan, math.inf
F32_MAX, F32_TINY = 3.4028235e38, 1.1754944e-38
FLOATS = (NAN, INF, -INF, 0.0, F32_MAX, -F32_MAX, F32_TINY)
U32_MAX, I64_MIN, I64_MAX = 0xFFFFFFFF, -(2**63), 2**63 - 1
BOOT_S = 10.0  # the test autopilot booted this long before the test: a zero time stamp is 10 s off
CONFIG = BridgeConfig(heartbeat_timeout_s=1.0, setpoint_timeout_s=0.5, state_timeout_s=0.3)
BASE_Q = tuple(np.array([0.98, 0.1, -0.1, 0.14]) / np.linalg.norm([0.98, 0.1, -0.1, 0.14]))
STAMPED = ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "SET_ATTITUDE_TARGET", "FLAPINV_WRENCH_SETPOINT", "SYSTEM_TIME")
SETPOINTS = ("SET_ATTITUDE_TARGET", "FLAPINV_WRENCH_SETPOINT")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --- the test autopilot -------------------------------------------------------------------------
def good_fields(kind: str, ms: int) -> dict[str, Any]:
    """The fields of a good message of ``kind`` stamped ``ms`` (every float nonzero, so a 0 changes it)."""
    weight = 0.0030411
    return {
        "HEARTBEAT": dict(type=16, autopilot=0, base_mode=160, custom_mode=0, system_status=4, mavlink_version=3),
        "SYSTEM_TIME": dict(time_unix_usec=1_767_225_600_000_000, time_boot_ms=ms),
        "TIMESYNC": dict(tc1=0, ts1=123_456_789),
        "ATTITUDE_QUATERNION": dict(
            time_boot_ms=ms,
            q1=BASE_Q[0],
            q2=BASE_Q[1],
            q3=BASE_Q[2],
            q4=BASE_Q[3],
            rollspeed=0.01,
            pitchspeed=-0.02,
            yawspeed=0.005,
            repr_offset_q=[1.0, 0, 0, 0],
        ),
        "LOCAL_POSITION_NED": dict(time_boot_ms=ms, x=0.01, y=-0.02, z=-0.5, vx=0.001, vy=0.002, vz=-0.001),
        "SET_ATTITUDE_TARGET": dict(
            time_boot_ms=ms,
            target_system=1,
            target_component=191,
            type_mask=0,
            q=list(BASE_Q),
            body_roll_rate=0.01,
            body_pitch_rate=-0.01,
            body_yaw_rate=0.02,
            thrust=0.5,
        ),
        "FLAPINV_WRENCH_SETPOINT": dict(
            time_boot_ms=ms,
            target_system=1,
            target_component=191,
            flags=0,
            thrust=weight,
            torque_x=1e-6,
            torque_y=-1e-6,
            torque_z=1e-7,
        ),
    }[kind]


class Autopilot:
    """A test autopilot on a real UDP socket: messages packed by pymavlink (ids 1/1) go to a bridge
    on 127.0.0.1:``port``; what the bridge sends back is decoded and kept."""

    def __init__(self, port: int) -> None:
        self.mod = dialect.load()
        self.mav = dialect.mavlink(1, 1)
        self.rx = dialect.mavlink(255, 0)
        self.port = port
        self.boot = time.monotonic() - BOOT_S
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.005)
        self.received: list[Any] = []
        self.last_ms = 0

    def ms(self) -> int:
        """time_boot_ms now, strictly increasing (waits for the clock rather than run ahead of it)."""
        while (now := int((time.monotonic() - self.boot) * 1000)) <= self.last_ms:
            time.sleep(0.0002)
        self.last_ms = now
        return now

    def message(self, kind: str, fields: dict[str, Any]) -> Any:
        return getattr(self.mod, f"MAVLink_{kind.lower()}_message")(**fields)

    def send(self, kind: str, fields: dict[str, Any]) -> None:
        self.sock.sendto(self.message(kind, fields).pack(self.mav), ("127.0.0.1", self.port))

    def send_good(self, kind: str, ms: int) -> None:
        self.send(kind, good_fields(kind, ms))

    def drain(self) -> None:
        """Decode every datagram waiting on the socket."""
        while True:
            try:
                data = self.sock.recv(65536)
            except (TimeoutError, BlockingIOError):
                return
            self.received += self.rx.parse_buffer(data) or []

    def wait(self, done: Callable[[], bool], timeout_s: float = 5.0) -> bool:
        """Collect replies until ``done()`` (True) or ``timeout_s`` (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.drain()
            if done():
                return True
        return False

    def kinematics(self) -> list[Any]:
        return [m for m in self.received if m.get_type() == "FLAPINV_WING_KINEMATICS"]

    def answers(self) -> Counter:
        """Wing commands per answered setpoint time (failsafe commands excluded)."""
        return Counter(m.setpoint_time_ms for m in self.kinematics() if not m.flags & F_FAILSAFE)

    def failsafe_commands(self) -> int:
        return sum(bool(m.flags & F_FAILSAFE) for m in self.kinematics())

    def close(self) -> None:
        self.sock.close()


@pytest.fixture()
def udp_bridge():
    """A bridge with the hover fixture's model served on a real UDP port, and a test autopilot."""
    core = build_bridge(MODEL, "pair", CONFIG)
    port = free_port()
    link = BridgeLink(core, f"udpin:127.0.0.1:{port}").start()
    ap = Autopilot(port)
    try:
        yield core, link, ap
    finally:
        ap.close()
        link.close()


# --- bad-content variants and what the bridge must make of them ---------------------------------
@dataclass(frozen=True)
class Variant:
    """``kind`` with ``field`` (``name`` or ``name[i]``) set to ``value``; ``expect`` the reject
    reason (``MESSAGE.field: problem``, without a limit's number), None for accepted, or "ignored"."""

    kind: str
    field: str
    value: Any
    expect: str | None

    def fields(self, ms: int) -> dict[str, Any]:
        f = good_fields(self.kind, ms)
        name, _, index = self.field.partition("[")
        if index:
            f[name] = list(f[name])
            f[name][int(index[:-1])] = self.value
        else:
            f[name] = self.value
        return f


LIMITS = {
    "rollspeed": checks.MAX_RATE,
    "pitchspeed": checks.MAX_RATE,
    "yawspeed": checks.MAX_RATE,
    "body_roll_rate": checks.MAX_RATE,
    "body_pitch_rate": checks.MAX_RATE,
    "body_yaw_rate": checks.MAX_RATE,
    "x": checks.MAX_POSITION,
    "y": checks.MAX_POSITION,
    "z": checks.MAX_POSITION,
    "vx": checks.MAX_SPEED,
    "vy": checks.MAX_SPEED,
    "vz": checks.MAX_SPEED,
    "thrust": 1.0,
}


def expected(kind: str, field: str, value: Any, axis_scale: np.ndarray) -> str | None:
    """The oracle: what the bridge must do with ``kind.field = value`` (the rest good)."""
    where = f"{kind}.{field}"
    if field == "time_boot_ms":
        return f"{where}: disagrees with the autopilot clock"
    quaternion = {
        "ATTITUDE_QUATERNION": ("q1", "q2", "q3", "q4"),
        "SET_ATTITUDE_TARGET": ("q[0]", "q[1]", "q[2]", "q[3]"),
    }
    if field in quaternion.get(kind, ()):
        if not math.isfinite(value):
            return f"{where}: not finite"
        q = list(BASE_Q)
        q[quaternion[kind].index(field)] = float(np.float32(value))
        ok = abs(math.sqrt(sum(v * v for v in q)) - 1.0) <= checks.QUAT_NORM_TOL
        return None if ok else f"{kind}.{'q1..q4' if kind == 'ATTITUDE_QUATERNION' else 'q'}: not a unit quaternion"
    limit = LIMITS.get(field)
    if kind == "FLAPINV_WRENCH_SETPOINT" and field != "flags":
        limit = checks.WRENCH_LIMIT * axis_scale[("thrust", "torque_x", "torque_y", "torque_z").index(field)]
    if limit is None:
        return None  # a field the bridge does not use (display offset, ids of its heartbeat, ...)
    if not math.isfinite(value):
        return f"{where}: not finite"
    return f"{where}: beyond" if abs(value) > limit else None


def variants(axis_scale: np.ndarray) -> list[Variant]:
    """Every consumed field of every consumed message type at NaN, ±Inf, 0 and the extremes."""
    out: list[Variant] = []
    for kind in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "SET_ATTITUDE_TARGET", "FLAPINV_WRENCH_SETPOINT"):
        for name, value in good_fields(kind, 0).items():
            if name in ("target_system", "target_component", "type_mask", "flags", "time_boot_ms"):
                continue
            names = [f"{name}[{i}]" for i in range(len(value))] if isinstance(value, list) else [name]
            out += [Variant(kind, n, v, expected(kind, n, v, axis_scale)) for n in names for v in FLOATS]
    for kind in STAMPED:
        out += [Variant(kind, "time_boot_ms", v, expected(kind, "time_boot_ms", v, axis_scale)) for v in (0, U32_MAX)]
    for kind in SETPOINTS:
        out += [Variant(kind, name, v, "ignored") for name in ("target_system", "target_component") for v in (0, 255)]
    out.append(Variant("FLAPINV_WRENCH_SETPOINT", "flags", 255, None))
    attitude_ignored = "SET_ATTITUDE_TARGET.type_mask: attitude ignored (bit 128); the bridge needs an attitude"
    out += [Variant("SET_ATTITUDE_TARGET", "type_mask", m, attitude_ignored) for m in (128, 255)]
    out += [Variant("SYSTEM_TIME", "time_unix_usec", v, None) for v in (0, 2**64 - 1)]
    out += [Variant("TIMESYNC", "ts1", v, None) for v in (0, I64_MIN, I64_MAX)]
    out += [Variant("TIMESYNC", "tc1", v, None) for v in (1, I64_MIN, I64_MAX)]
    for name, top in (
        ("type", 255),
        ("autopilot", 255),
        ("base_mode", 255),
        ("custom_mode", U32_MAX),
        ("system_status", 255),
        ("mavlink_version", 255),
    ):
        out += [Variant("HEARTBEAT", name, v, None) for v in (0, top)]
    return out


def ignored_masks() -> list[tuple[dict[str, Any], str]]:
    """SET_ATTITUDE_TARGET fields that its type_mask says to ignore: garbage there is accepted."""
    return [
        ({"type_mask": 64, "thrust": NAN}, "throttle ignored"),
        ({"type_mask": 7, "body_roll_rate": NAN, "body_pitch_rate": INF, "body_yaw_rate": -F32_MAX}, "rates ignored"),
    ]


def normalized(reason: str) -> str:
    """A reject reason without its limit's number (``…: beyond ±100 rad/s`` → ``…: beyond``)."""
    return reason.split(" ±")[0]


# --- 1. bad content over UDP --------------------------------------------------------------------
def good_tick(ap: Autopilot, tick: int, extra: Callable[[int], None] | None = None) -> int:
    """One tick: heartbeat, good state, ``extra(ms)`` (the variant), then a good setpoint stamped
    ms + 1 (attitude or wrench, alternating); returns the setpoint's time."""
    ms = ap.ms()
    ap.send_good("HEARTBEAT", ms)
    ap.send_good("ATTITUDE_QUATERNION", ms)
    ap.send_good("LOCAL_POSITION_NED", ms)
    if extra is not None:
        extra(ms)
    kind = SETPOINTS[tick % 2]
    ap.send_good(kind, ms + 1)
    ap.last_ms = ms + 1
    return ms + 1


def answered(ap: Autopilot, sp_ms: int, n_wings: int = 2) -> bool:
    return ap.wait(lambda: ap.answers()[sp_ms] >= n_wings)


@pytest.mark.slow
def test_bad_content_of_every_field_is_rejected_counted_and_good_setpoints_answered(udp_bridge) -> None:
    core, link, ap = udp_bridge
    ap.send_good("SYSTEM_TIME", ap.ms())
    for tick in range(4):  # the autopilot's clock is known and three stamps form its centre
        assert answered(ap, good_tick(ap, tick)), "the bridge does not answer good setpoints"
    offset = core.boot_offset_us
    table = variants(core.chain.problem.axis_scale)
    assert len(table) > 200
    sent: dict[int, Variant] = {}
    good: list[int] = []
    for tick, var in enumerate(table):

        def extra(ms: int, var: Variant = var) -> None:
            sent[ms] = var
            ap.send(var.kind, var.fields(ms))

        sp = good_tick(ap, tick, extra)
        good.append(sp)
        assert answered(ap, sp), f"good setpoint after {var} not answered"
    for tick, (fields, _) in enumerate(ignored_masks()):

        def extra(ms: int, fields: dict[str, Any] = fields) -> None:
            sent[ms] = Variant("SET_ATTITUDE_TARGET", "type_mask", fields["type_mask"], None)
            ap.send("SET_ATTITUDE_TARGET", dict(good_fields("SET_ATTITUDE_TARGET", ms), **fields))

        assert answered(ap, good_tick(ap, tick, extra))
    ap.wait(lambda: False, 0.3)  # stragglers: timesync replies, status

    answers = ap.answers()
    for ms, var in sent.items():
        wanted = 2 if var.kind in SETPOINTS and var.expect is None else 0
        assert answers[ms] == wanted, f"{var}: {answers[ms]} wing commands, expected {wanted}"
    assert all(answers[ms] == 2 for ms in good)
    want = Counter(normalized(v.expect) for v in sent.values() if v.expect not in (None, "ignored"))
    got = Counter({normalized(k): n for k, n in core.stats.rejects.items()})
    assert got == want
    assert core.stats.rejected == sum(want.values()) > 100
    assert core.stats.ignored >= sum(v.expect == "ignored" for v in table)
    assert core.stats.failsafe_events == 0 and core.state == ACTIVE and core.stats.control_failures == 0
    assert abs(core.boot_offset_us - offset) < 50_000, "a bad SYSTEM_TIME moved the bridge's clock"
    echoed = {m.ts1 for m in ap.received if m.get_type() == "TIMESYNC"}
    assert {0, I64_MIN, I64_MAX} <= echoed  # every tc1 = 0 request answered, ts1 mirrored
    status = [m for m in ap.received if m.get_type() == "FLAPINV_BRIDGE_STATUS"]
    assert status and 0 < status[-1].rejected <= core.stats.rejected
    assert not link.endpoint.errors and link.endpoint.alive()


def bad_phase(ap: Autopilot, seconds: float, send: Callable[[int, int], None]) -> list[int]:
    """``send(ms, i)`` every 20 ms for ``seconds`` with a heartbeat; returns the times used."""
    used = []
    end = time.monotonic() + seconds
    i = 0
    while time.monotonic() < end:
        ms = ap.ms()
        ap.send_good("HEARTBEAT", ms)
        send(ms, i)
        used.append(ms)
        i += 1
        ap.wait(lambda: False, 0.02)
    return used


@pytest.mark.slow
def test_failsafe_is_entered_on_bad_setpoints_or_bad_state_and_left_on_good_ones(udp_bridge) -> None:
    core, link, ap = udp_bridge
    ap.send_good("SYSTEM_TIME", ap.ms())
    for tick in range(4):
        assert answered(ap, good_tick(ap, tick))
    bad_setpoints = [
        v for v in variants(core.chain.problem.axis_scale) if v.kind in SETPOINTS and v.expect not in (None, "ignored")
    ]

    def only_bad_setpoints(ms: int, i: int) -> None:
        ap.send_good("ATTITUDE_QUATERNION", ms)
        ap.send_good("LOCAL_POSITION_NED", ms)
        var = bad_setpoints[i % len(bad_setpoints)]
        ap.send(var.kind, var.fields(ms))

    fs_before = ap.failsafe_commands()
    used = bad_phase(ap, 1.5, only_bad_setpoints)
    assert core.state == FAILSAFE and core.stats.failsafe_events == 1
    assert ap.failsafe_commands() > fs_before, "no failsafe command while only bad setpoints arrived"
    assert all(ap.answers()[ms] == 0 for ms in used), "a rejected setpoint was answered"
    assert answered(ap, good_tick(ap, 0)), "no answer after the failsafe"
    assert core.state == ACTIVE and core.stats.recoveries == 1

    def only_bad_state(ms: int, i: int) -> None:
        ap.send(
            "ATTITUDE_QUATERNION",
            dict(good_fields("ATTITUDE_QUATERNION", ms), q1=0.0, q2=0.0, q3=0.0, q4=0.0)
            if i % 2
            else dict(good_fields("ATTITUDE_QUATERNION", ms), q3=NAN, rollspeed=INF),
        )
        ap.send("LOCAL_POSITION_NED", dict(good_fields("LOCAL_POSITION_NED", ms), z=NAN))
        ap.send_good("SET_ATTITUDE_TARGET", ms)

    stale_before, t_good = core.stats.stale_setpoints, ap.last_ms
    fs_before = ap.failsafe_commands()
    used = bad_phase(ap, 1.5, only_bad_state)
    assert core.state == FAILSAFE and core.stats.failsafe_events == 2
    assert core.stats.stale_setpoints > stale_before and ap.failsafe_commands() > fs_before
    hold_ms = 1000 * (CONFIG.state_timeout_s + 0.2)  # the last good state is held this long, no longer
    assert all(ap.answers()[ms] == 0 for ms in used if ms - t_good > hold_ms)
    assert core.stats.rejects["ATTITUDE_QUATERNION.q1..q4: not a unit quaternion"] > 10
    assert core.stats.rejects["LOCAL_POSITION_NED.z: not finite"] > 20
    assert answered(ap, good_tick(ap, 0)), "no answer after good state returned"
    assert core.state == ACTIVE and core.stats.recoveries == 2
    assert not link.endpoint.errors


@pytest.mark.slow
def test_cli_bridge_survives_a_zero_quaternion_and_shows_the_counter(tmp_path: Path) -> None:
    """The issue's reproduction: rc 2 after one ATTITUDE_QUATERNION q = 0 and a setpoint."""
    port = free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flapinv",
            "bridge",
            "--autopilot",
            f"udpin:127.0.0.1:{port}",
            "--duration",
            "120",
            "--characterization",
            str(WING),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    ap = Autopilot(port)
    try:
        up = False
        for _ in range(600):  # until the bridge listens (it answers our heartbeat with its own)
            ap.send_good("HEARTBEAT", ap.ms())
            if ap.wait(lambda: any(m.get_type() == "HEARTBEAT" for m in ap.received), 0.1):
                up = True
                break
            assert proc.poll() is None, proc.communicate()
        assert up, "the bridge never came up"
        ap.send_good("SYSTEM_TIME", ap.ms())
        ms = ap.ms()
        ap.send("ATTITUDE_QUATERNION", dict(good_fields("ATTITUDE_QUATERNION", ms), q1=0.0, q2=0.0, q3=0.0, q4=0.0))
        ap.send_good("LOCAL_POSITION_NED", ms)
        ap.send_good("SET_ATTITUDE_TARGET", ms)
        ap.send("SET_ATTITUDE_TARGET", dict(good_fields("SET_ATTITUDE_TARGET", ms + 1), q=[NAN, 0, 0, 0]))
        ap.send("FLAPINV_WRENCH_SETPOINT", dict(good_fields("FLAPINV_WRENCH_SETPOINT", ms + 2), thrust=INF))
        ap.last_ms = ms + 2
        for tick in range(3):
            assert answered(ap, good_tick(ap, tick)), "no answer after the bad messages"
        assert ap.answers()[ms] == ap.answers()[ms + 1] == ap.answers()[ms + 2] == 0
        ap.wait(lambda: False, 1.5)  # the next status line
        assert proc.poll() is None, "the bridge exited"
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        ap.close()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    last = [line for line in out.splitlines() if "rejected" in line][-1]
    assert "rejected 3" in last and "ATTITUDE_QUATERNION.q1..q4: not a unit quaternion 1" in last, last
    assert "SET_ATTITUDE_TARGET.q[0]: not finite 1" in last and "FLAPINV_WRENCH_SETPOINT.thrust: not finite 1" in last


# --- 1. the clock, the control step and the configuration (core level, pymavlink bytes) ----------
def _feed(core: Any, kind: str, fields: dict[str, Any], now_us: int) -> None:
    mod, mav = dialect.load(), dialect.mavlink(1, 1)
    core.receive(getattr(mod, f"MAVLink_{kind.lower()}_message")(**fields).pack(mav), now_us)


def _lockstep_tick(core: Any, t_us: int, boot_ms: int) -> None:
    for kind in ("HEARTBEAT", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "FLAPINV_WRENCH_SETPOINT"):
        _feed(core, kind, good_fields(kind, boot_ms), t_us)
    core.poll(t_us)


def test_system_time_at_uint32_max_never_moves_the_clock_even_as_first_sample() -> None:
    core = build_bridge(None, "pair", dataclasses.replace(CONFIG, lockstep=True), WING)
    boot0 = 10_000  # autopilot boot time (ms) at core time 0
    _feed(core, "SYSTEM_TIME", good_fields("SYSTEM_TIME", U32_MAX), 0)  # bad, and nothing to judge it by
    for i in range(1, 40):
        t = i * 20_000
        _lockstep_tick(core, t, boot0 + t // 1000)
        if i % 10 == 0:
            _feed(core, "SYSTEM_TIME", good_fields("SYSTEM_TIME", boot0 + t // 1000), t)
    assert core.boot_offset_us == pytest.approx(-boot0 * 1000.0)  # corrected by the good samples
    _feed(core, "SYSTEM_TIME", good_fields("SYSTEM_TIME", U32_MAX), 800_000)
    _feed(core, "SYSTEM_TIME", good_fields("SYSTEM_TIME", 0), 800_000)
    assert core.boot_offset_us == pytest.approx(-boot0 * 1000.0)
    assert core.stats.rejects["SYSTEM_TIME.time_boot_ms: disagrees with the autopilot clock"] == 2
    assert core.stats.commands == 39


def _answered_setpoints(core: Any) -> list[int]:
    """setpoint_time_ms of the (non-failsafe) wing commands the core sent since the last call."""
    msgs = [m for p in core.take() for m in dialect.mavlink(255, 0).parse_buffer(p)]
    return [m.setpoint_time_ms for m in msgs if m.get_type() == "FLAPINV_WING_KINEMATICS" and not m.flags & F_FAILSAFE]


def test_a_failing_control_step_enters_the_failsafe_and_the_next_setpoint_recovers() -> None:
    core = build_bridge(None, "pair", dataclasses.replace(CONFIG, lockstep=True), WING)
    _lockstep_tick(core, 0, 0)
    assert core.state == ACTIVE and _answered_setpoints(core) == [0, 0]
    real = core.chain.allocate_and_command

    def broken(*args: Any, **kw: Any) -> Any:
        raise FlapinvError("allocation: wrench command [nan] must be 4 finite numbers")

    core.chain.allocate_and_command = broken
    _lockstep_tick(core, 20_000, 20)
    assert core.state == FAILSAFE and core.stats.control_failures == 1 and core.stats.failsafe_events == 1
    assert _answered_setpoints(core) == []
    core.chain.allocate_and_command = real
    _lockstep_tick(core, 40_000, 40)
    assert core.state == ACTIVE and core.stats.recoveries == 1 and _answered_setpoints(core) == [40, 40]


@pytest.mark.parametrize(
    "change",
    [
        dict(setpoint_hz=NAN),
        dict(setpoint_hz=0.0),
        dict(heartbeat_timeout_s=-1.0),
        dict(setpoint_timeout_s=INF),
        dict(status_hz=0),
        dict(system=256),
    ],
)
def test_bridge_config_refuses_bad_numbers(change: dict[str, Any]) -> None:
    with pytest.raises(FlapinvError, match=f"bridge config: {next(iter(change))} = "):
        BridgeConfig(**change)


def test_library_callers_get_one_line_errors_too() -> None:
    with pytest.raises(FlapinvError, match="--rate 0 must be a finite number of Hz"):
        AutopilotSim(AutopilotConfig(setpoint_hz=0))
    with pytest.raises(FlapinvError, match="'blackout=nan:1'"):
        parse_injection("blackout=nan:1")
    with pytest.raises(FlapinvError, match="--seek nan"):
        replay(FIXTURES / "gust", ReplayOptions(seek_s=NAN))


# --- 2. options -------------------------------------------------------------------------------
def run_main(argv: list[str]) -> tuple[int, str]:
    """``flapinv ARGV`` in this process: (exit code, stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
    return int(rc), err.getvalue()


GUST = str(FIXTURES / "gust")


@pytest.mark.parametrize(
    "argv,option",
    [
        (["bridge", "--setpoint-rate", "nan"], "--setpoint-rate"),
        (["bridge", "--setpoint-rate", "0"], "--setpoint-rate"),
        (["bridge", "--setpoint-rate", "inf"], "--setpoint-rate"),
        (["bridge", "--setpoint-timeout", "-1"], "--setpoint-timeout"),
        (["bridge", "--heartbeat-timeout", "-1"], "--heartbeat-timeout"),
        (["bridge", "--heartbeat-timeout", "nan"], "--heartbeat-timeout"),
        (["bridge", "--duration", "nan"], "--duration"),
        (["bridge", "--autopilot", "udpout:nohost.invalid:1"], "--autopilot"),
        (["bridge", "--autopilot", "udpout:127.0.0.1:0"], "--autopilot"),
        (["bridge", "--autopilot", "udpout:127.0.0.1"], "--autopilot"),
        (["hil", "replay", GUST, "--inject", "blackout=nan:1"], "--inject"),
        (["hil", "replay", GUST, "--inject", "heartbeat-loss=0:inf"], "--inject"),
        (["hil", "replay", GUST, "--inject", "jitter=nan"], "--inject"),
        (["hil", "replay", GUST, "--seek", "nan"], "--seek"),
        (["hil", "replay", GUST, "--seek", "-1"], "--seek"),
        (["hil", "replay", GUST, "--duration", "inf"], "--duration"),
        (["hil", "replay", GUST, "--rate", "0"], "--rate"),
        (["hil", "replay", GUST, "--rate", "nan"], "--rate"),
        (["hil", "replay", GUST, "--seed", "-1"], "--seed"),
        (["autopilot-sim", "--rate", "0"], "--rate"),
        (["autopilot-sim", "--rate", "-50"], "--rate"),
        (["autopilot-sim", "--duration", "nan"], "--duration"),
        (["autopilot-sim", "--seed", "-1"], "--seed"),
        (["autopilot-sim", "--wing-spread", "nan"], "--wing-spread"),
        (["autopilot-sim", "--bridge", "udpin:nohost.invalid:14550"], "--bridge"),
        (["hil", "record", "--model", str(MODEL), "--out", "x", "--rate", "0"], "--rate"),
    ],
)
def test_bad_options_are_refused_before_any_work(argv: list[str], option: str, tmp_path: Path) -> None:
    if argv[:2] == ["hil", "replay"]:
        argv = [*argv, "--summary", str(tmp_path / "summary.json")]
    elif argv[0] == "autopilot-sim":
        argv = [*argv, "--tlog", str(tmp_path / "s.tlog"), "--summary", str(tmp_path / "summary.json")]
    elif argv[:2] == ["hil", "record"]:
        argv = [a if a != "x" else str(tmp_path / "fx") for a in argv]
    rc, err = run_main(argv)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"flapinv: error: argument {option}: ") and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []


# --- 3. hil record --out --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "make,needle",
    [
        (lambda p: p.write_bytes(b"the user's data\x00\xff"), "is a file"),
        (lambda p: (p.mkdir(), (p / "notes.txt").write_text("keep me")), "is not a HIL fixture"),
    ],
)
def test_record_refuses_an_out_that_is_not_a_fixture_and_touches_nothing(
    make: Callable[[Path], Any], needle: str, tmp_path: Path
) -> None:
    out = tmp_path / "target"
    make(out)
    before = snapshot(tmp_path)
    rc, err = run_main(["hil", "record", "--model", str(MODEL), "--out", str(out), "--duration", "0.2"])
    assert rc == 2 and len(err.strip().splitlines()) == 1 and needle in err and "Traceback" not in err, err
    assert snapshot(tmp_path) == before


def test_record_below_a_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    before = snapshot(tmp_path)
    rc, err = run_main(["hil", "record", "--model", str(MODEL), "--out", str(tmp_path / "file" / "fx")])
    assert rc == 2 and "is a file, not a folder" in err and "Traceback" not in err, err
    assert snapshot(tmp_path) == before


def test_record_replaces_a_fixture_and_nothing_next_to_it(tmp_path: Path) -> None:
    out = tmp_path / "fx"
    decoy = tmp_path / ".fx.old"  # the name the old code deleted unasked
    decoy.write_text("not yours")
    record_fixture(out, MODEL, AutopilotConfig(duration=0.1), progress=False)
    first = snapshot(out)
    record_fixture(out, MODEL, AutopilotConfig(duration=0.1), progress=False)
    assert snapshot(out) == first and decoy.read_text() == "not yours"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".fx.old", "fx"]


def snapshot(root: Path) -> dict[str, bytes | None]:
    """Every path under ``root`` with its bytes (None for folders)."""
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))}
