"""HIL fixtures and replay: golden match, determinism, faults, real time over UDP, fuzzing, MAVProxy."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import onnx
import pytest

from flapinv.mavlink_bridge import dialect
from flapinv.mavlink_bridge.assemble import build_bridge
from flapinv.mavlink_bridge.core import BridgeConfig
from flapinv.mavlink_bridge.hil.autopilot import AutopilotConfig
from flapinv.mavlink_bridge.hil.fixture import open_fixture, read_golden
from flapinv.mavlink_bridge.hil.record import record_fixture
from flapinv.mavlink_bridge.hil.replay import (
    ReplayOptions,
    autopilot_packets,
    replay,
)
from flapinv.mavlink_bridge.link import BridgeLink

from conftest import assert_one_line_error, flapinv

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "hil_fixtures"
MODEL = FIXTURES / "hover" / "model.onnx"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("name", ["hover", "step-roll", "gust"])
def test_committed_fixture_replays_to_its_golden_outputs(name: str) -> None:
    s = replay(FIXTURES / name, ReplayOptions(lockstep=True))
    assert s["golden"]["differences"] == [] and s["ok"]
    assert s["golden"]["compared"] == open_fixture(FIXTURES / name).meta["outputs"] > 0
    assert s["bridge"]["bad_frames"] == 0 and s["bridge"]["failsafe_events"] == 0


def test_fixtures_fit_the_size_budget_and_are_readable_tlogs() -> None:
    from pymavlink import mavutil

    total = sum(p.stat().st_size for p in FIXTURES.rglob("*") if p.is_file())
    assert total < 5 * 2**20
    hover = open_fixture(FIXTURES / "hover")
    assert hover.meta["end_us"] >= 60_000_000 and hover.meta["autopilot"]["setpoint_hz"] == 50
    dialect.load()
    log = mavutil.mavlink_connection(str(hover.session), dialect=dialect.DIALECT)
    kinds = set()
    for _ in range(400):
        m = log.recv_match()
        if m is None:
            break
        kinds.add(m.get_type())
    assert {"HEARTBEAT", "SET_ATTITUDE_TARGET", "FLAPINV_WING_KINEMATICS", "HIL_ACTUATOR_CONTROLS"} <= kinds


@pytest.fixture(scope="module")
def short_fixture(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fx") / "step"
    record_fixture(out, MODEL, AutopilotConfig(scenario="step-roll", duration=1.0), progress=False)
    return out


@pytest.mark.slow
def test_recording_is_byte_identical_and_lockstep_replay_bit_identical(short_fixture: Path, tmp_path: Path) -> None:
    again = tmp_path / "step"
    record_fixture(again, MODEL, AutopilotConfig(scenario="step-roll", duration=1.0), progress=False)
    for name in ("session.tlog", "golden.json.gz", "model.onnx"):
        assert (again / name).read_bytes() == (short_fixture / name).read_bytes(), name
    a = replay(short_fixture, ReplayOptions(lockstep=True))
    b = replay(short_fixture, ReplayOptions(lockstep=True))
    assert a["ok"] and b["ok"] and a["golden"]["compared"] == len(read_golden(short_fixture / "golden.json.gz"))
    assert a["bridge"] == b["bridge"]


@pytest.mark.slow
def test_a_changed_model_fails_the_replay_with_a_readable_diff(short_fixture: Path, tmp_path: Path) -> None:
    model = onnx.load(str(MODEL))
    init = max(model.graph.initializer, key=lambda t: np.prod(t.dims))
    w = onnx.numpy_helper.to_array(init).copy()
    w *= 1.05
    init.CopyFrom(onnx.numpy_helper.from_array(w, init.name))
    changed = tmp_path / "changed.onnx"
    onnx.save(model, str(changed))
    proc = flapinv("hil", "replay", str(short_fixture), "--lockstep", "--model", str(changed))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "REGRESSION" in proc.stdout and "FLAPINV_WING_KINEMATICS" in proc.stdout and "golden" in proc.stdout


@pytest.mark.slow
def test_faults_are_counted_and_survived(short_fixture: Path) -> None:
    corrupt = replay(short_fixture, ReplayOptions(lockstep=True, inject="corrupt=0.2", seed=1))
    assert corrupt["bridge"]["bad_frames"] == corrupt["injected"]["corrupt"] > 0
    s = replay(
        short_fixture, ReplayOptions(lockstep=True, inject="drop=0.1,duplicate=0.1,reorder=0.1,jitter=8", seed=2)
    )
    inj = s["injected"]
    assert inj["drop"] > 0 and inj["duplicate"] > 0 and inj["reorder"] > 0
    sent = len([1 for _ in autopilot_packets(open_fixture(short_fixture))])
    assert s["bridge"]["datagrams"] == sent - inj["drop"] + inj["duplicate"]
    assert s["bridge"]["commands"] > 0.5 * s["bridge"]["setpoints"] > 0


@pytest.mark.slow
def test_heartbeat_loss_triggers_failsafe_within_timeout_and_recovers() -> None:
    timeout_s = open_fixture(FIXTURES / "hover").meta["bridge"]["heartbeat_timeout_s"]
    s = replay(FIXTURES / "hover", ReplayOptions(lockstep=True, inject="heartbeat-loss=10.5:4", duration_s=20))
    b = s["bridge"]
    assert s["injected"]["heartbeat-loss"] == 4  # heartbeats at 11, 12, 13, 14 s
    assert b["failsafe_events"] == 1 and b["recoveries"] == 1
    entered, recovered = b["failsafe_times_us"][0] / 1e6, b["recovery_times_us"][0] / 1e6
    assert 10.0 + timeout_s < entered <= 10.0 + timeout_s + 0.01  # last heartbeat 10 s; 10 ms poll grid
    assert recovered == pytest.approx(15.0)  # first heartbeat after the loss
    assert s["failsafe_commands"] > 0
    lossy = replay(FIXTURES / "hover", ReplayOptions(lockstep=True, inject="blackout=5:1", duration_s=8))
    assert lossy["bridge"]["failsafe_times_us"][0] / 1e6 == pytest.approx(4.98 + 0.25, abs=0.011)


@pytest.mark.slow
def test_realtime_replay_over_udp_loses_no_command() -> None:
    s = replay(FIXTURES / "hover", ReplayOptions(lockstep=False, rate=1.0, duration_s=6.0))
    assert s["missing_commands"] == 0 and s["golden"]["differences"] == [] and s["ok"]
    assert s["latency_ms"]["n"] == s["bridge"]["setpoints"] > 250


@pytest.mark.slow
def test_fuzzed_frames_are_all_counted_and_control_continues() -> None:
    mod = dialect.load()
    core = build_bridge(MODEL, "pair", BridgeConfig())
    port = free_port()
    link = BridgeLink(core, f"udpin:127.0.0.1:{port}").start()
    rng = np.random.default_rng(0)
    ap = dialect.mavlink(1, 1)
    valid = [
        ap.heartbeat_encode(16, 0, 160, 0, 4).pack(ap),
        mod.MAVLink_flapinv_wrench_setpoint_message(1, 1, 191, 0, 0.02, 0, 0, 0).pack(ap),
        ap.set_attitude_target_encode(1, 1, 191, 0, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(ap),
    ]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    n = 10_000
    try:
        for i in range(n):
            kind = i % 4
            if kind == 0:
                pkt = rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
            else:
                b = bytearray(valid[i % 3])
                if kind == 1:
                    for j in rng.integers(0, len(b), 3):
                        b[j] ^= int(rng.integers(1, 256))
                elif kind == 2:
                    b = b[: int(rng.integers(1, len(b)))]
                else:
                    b = b + bytes(rng.integers(0, 256, 20, dtype=np.uint8))
                pkt = bytes(b)
            sock.sendto(pkt, ("127.0.0.1", port))
            if i % 100 == 99:  # pace on the bridge so nothing is dropped (queue drops would be counted too)
                deadline = time.monotonic() + 5.0
                while core.stats.datagrams + link.endpoint.queue_drops < i + 1 and time.monotonic() < deadline:
                    time.sleep(0.001)
        deadline = time.monotonic() + 5.0
        while core.stats.datagrams + link.endpoint.queue_drops < n and time.monotonic() < deadline:
            time.sleep(0.01)
        assert link.endpoint.received == n
        assert core.stats.datagrams + link.endpoint.queue_drops == n
        assert link.endpoint.queue_drops == 0 and core.stats.bad_frames > n // 4
        before = core.stats.commands
        for _ in range(5):
            for pkt in valid[:2]:
                sock.sendto(pkt, ("127.0.0.1", port))
            time.sleep(0.02)
        deadline = time.monotonic() + 5.0
        while core.stats.commands == before and time.monotonic() < deadline:
            time.sleep(0.01)
        assert core.stats.commands > before
        assert not link.endpoint.errors
    finally:
        sock.close()
        link.close()


def test_a_flood_beyond_the_socket_buffer_is_dropped_by_the_kernel_and_counted() -> None:
    """The endpoint's one thread reads what the kernel holds; what does not fit in the receive
    buffer while the loop is busy is dropped there, counted (/proc/net/udp), never queued in Python."""
    from flapinv.mavlink_bridge.link import Endpoint, connect

    conn = connect(f"udpin:127.0.0.1:{free_port()}", 1, 191)
    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    busy = [True]

    def slow(data: bytes, t: float) -> None:
        while busy[0]:
            time.sleep(0.001)

    endpoint = Endpoint(conn, slow, lambda now: None).start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    n = 500
    try:
        for _ in range(n):
            sock.sendto(bytes(200), ("127.0.0.1", conn.port.getsockname()[1]))
        busy[0] = False
        deadline = time.monotonic() + 5.0
        while endpoint.received + endpoint.queue_drops < n and time.monotonic() < deadline:
            time.sleep(0.6)  # queue_drops is re-read from the kernel at most every 0.5 s
        assert endpoint.queue_drops > 0 and endpoint.received + endpoint.queue_drops == n
        assert not endpoint.errors
    finally:
        sock.close()
        endpoint.close()


@pytest.mark.slow
def test_mavproxy_routes_autopilot_and_bridge_and_its_tlog_reads_back(tmp_path: Path) -> None:
    from pymavlink import mavutil

    mavproxy = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
    if not Path(mavproxy).exists():
        pytest.fail("mavproxy.py not installed: pip install MAVProxy (scripts/setup.sh does)")
    p_master, p_out = free_port(), free_port()
    tlog = tmp_path / "mavproxy.tlog"
    router = subprocess.Popen(
        [
            sys.executable,
            mavproxy,
            f"--master=udpin:127.0.0.1:{p_master}",
            f"--out=udpout:127.0.0.1:{p_out}",
            "--daemon",
            "--nowait",
            "--non-interactive",
            f"--state-basedir={tmp_path}",
            "--default-modules=log",
            f"--logfile={tlog}",
        ],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    bridge = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flapinv",
            "bridge",
            "--autopilot",
            f"udpin:127.0.0.1:{p_out}",
            "--model",
            str(MODEL),
            "--duration",
            "25",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        time.sleep(3.0)
        summary = tmp_path / "ap.json"
        proc = flapinv(
            "autopilot-sim",
            "--bridge",
            f"udpout:127.0.0.1:{p_master}",
            "--duration",
            "1.5",
            "--tlog",
            str(tmp_path / "ap.tlog"),
            "--summary",
            str(summary),
        )
        assert proc.returncode == 0, proc.stderr
        counts = json.loads(summary.read_text())["counts"]
        assert counts["commands_accepted"] > 100 and counts.get("rejected_commands", 0) == 0
        assert counts["rx_HIL_ACTUATOR_CONTROLS"] > 50
    finally:
        for p in (bridge, router):
            os.killpg(p.pid, signal.SIGTERM)
        for p in (bridge, router):
            p.wait(timeout=20)
    dialect.load()
    log = mavutil.mavlink_connection(str(tlog), dialect=dialect.DIALECT)
    kinds = {}
    while (m := log.recv_match()) is not None:
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
    assert kinds.get("FLAPINV_WING_KINEMATICS", 0) > 100 and kinds.get("SET_ATTITUDE_TARGET", 0) > 50
    own = mavutil.mavlink_connection(str(tmp_path / "ap.tlog"), dialect=dialect.DIALECT)
    assert own.recv_match(type="FLAPINV_WING_KINEMATICS") is not None


@pytest.mark.slow
@pytest.mark.parametrize(
    "args,needle",
    [
        (["hil", "replay", "nowhere"], "not a HIL fixture"),
        (["hil", "replay", str(FIXTURES / "gust"), "--inject", "drop=7"], "--inject: 'drop=7'"),
        (["hil", "replay", str(FIXTURES / "gust"), "--rate", "max"], "--rate max needs --lockstep"),
        (["hil", "replay", str(FIXTURES / "gust"), "--lockstep", "--types", "NOPE"], "--types 'NOPE'"),
        (["hil", "replay", str(FIXTURES / "gust"), "--lockstep", "--seek", "99"], "--seek 99"),
        (["autopilot-sim", "--mode", "thrust", "--duration", "1"], "unknown mode 'thrust'"),
        (["autopilot-sim", "--bridge", "serial:/dev/none"], "expected a MAVLink URL"),
        (["bridge", "--autopilot", "udpin:256.0.0.1:1", "--duration", "1"], "cannot open"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args: list[str], needle: str) -> None:
    assert_one_line_error(flapinv(*args), needle)
