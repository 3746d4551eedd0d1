"""MAVLink bridge parts: dialect ids and framing, frames, tlogs, the core's parsing and failsafe."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flapinv.controller.attitude import euler_to_quat
from flapinv.controller.sim.plant import quaternion_to_euler
from flapinv.errors import FlapinvError
from flapinv.mavlink_bridge import dialect
from flapinv.mavlink_bridge.assemble import build_bridge
from flapinv.mavlink_bridge.core import ACTIVE, FAILSAFE, BridgeConfig
from flapinv.mavlink_bridge.frames import flip_quaternion, flip_vector
from flapinv.mavlink_bridge.hil import inject
from flapinv.mavlink_bridge.hil.tlog import TlogWriter, read_tlog

FIXTURES = Path(__file__).resolve().parents[1] / "hil_fixtures"
AP = dialect.mavlink(1, 1)


def test_dialect_ids_are_outside_every_allocated_range() -> None:
    from pymavlink.dialects import v20

    xml = Path(dialect.__file__).with_name("flapinv.xml").read_text()
    ours = [int(i) for i in re.findall(r'<message id="(\d+)"', xml)]
    assert ours == [60500, 60501, 60502]
    taken = set()
    for path in Path(v20.__file__).parent.glob("*.xml"):
        taken |= {int(i) for i in re.findall(r'<message id="(\d+)"', path.read_text())}
    assert not set(ours) & taken
    for lo, hi in ((50000, 50099), (52000, 52619), (53000, 53999), (60000, 60099), (42000, 42999)):
        assert all(not lo <= i <= hi for i in ours)


def test_messages_are_mavlink2_and_round_trip() -> None:
    mod = dialect.load()
    msg = mod.MAVLink_flapinv_wrench_setpoint_message(1234, 1, 191, 1, 0.05, 1e-4, -2e-4, 3e-5)
    pkt = msg.pack(AP)
    assert pkt[0] == 0xFD  # MAVLink 2 (ids > 255 need it)
    (back,) = dialect.mavlink(1, 191).parse_buffer(pkt)
    assert back.get_type() == "FLAPINV_WRENCH_SETPOINT"
    assert back.time_boot_ms == 1234 and back.flags == 1
    assert back.thrust == pytest.approx(0.05) and back.torque_y == pytest.approx(-2e-4)
    assert (back.get_srcSystem(), back.get_srcComponent()) == (1, 1)


def test_frame_flip_is_an_involution_and_negates_pitch_and_yaw() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        r, p, y = rng.uniform(-1.2, 1.2, 3)
        q = euler_to_quat(r, p, y)
        assert np.allclose(flip_quaternion(flip_quaternion(q)), q)
        assert np.allclose(quaternion_to_euler(flip_quaternion(q)), [r, -p, -y])
        v = rng.standard_normal(3)
        assert np.allclose(flip_vector(v), [v[0], -v[1], -v[2]])


def test_tlog_round_trip_and_pymavlink_reads_it(tmp_path: Path) -> None:
    from pymavlink import mavutil

    mod = dialect.load()
    path = tmp_path / "s.tlog"
    w = TlogWriter(path)
    assert not path.exists()  # appears on close only
    packets = []
    for i in range(50):
        pkt = mod.MAVLink_flapinv_wrench_setpoint_message(20 * i, 1, 191, 0, 0.01 * i, 0, 0, 0).pack(AP)
        packets.append((1_767_225_600_000_000 + 20_000 * i, pkt))
        w.write(*packets[-1])
    w.write(1_767_225_601_000_000, AP.heartbeat_encode(16, 0, 160, 0, 4).pack(AP))
    w.close()
    assert list(read_tlog(path))[:50] == packets
    log = mavutil.mavlink_connection(str(path), dialect=dialect.DIALECT)
    got = []
    while (m := log.recv_match(type="FLAPINV_WRENCH_SETPOINT")) is not None:
        got.append(m.time_boot_ms)
    assert got == [20 * i for i in range(50)]


def test_truncated_tlog_is_a_one_line_error(tmp_path: Path) -> None:
    from flapinv.errors import FlapinvError

    path = tmp_path / "bad.tlog"
    pkt = AP.heartbeat_encode(16, 0, 160, 0, 4).pack(AP)
    path.write_bytes(b"\0" * 8 + pkt + b"\0" * 8 + pkt[:5])
    with pytest.raises(FlapinvError, match="truncated record"):
        list(read_tlog(path))


@pytest.fixture(scope="module")
def bridge_factory():
    model = FIXTURES / "hover" / "model.onnx"

    def make(**cfg):
        return build_bridge(model, "pair", BridgeConfig(lockstep=True, **cfg))

    return make


def _setpoint(ms: int, sys_id: int = 1, comp: int = 1) -> list[bytes]:
    mod = dialect.load()
    mav = dialect.mavlink(sys_id, comp)
    return [
        mav.heartbeat_encode(16, 0, 160, 0, 4).pack(mav),
        mod.MAVLink_flapinv_wrench_setpoint_message(ms, 1, 191, 0, 0.02, 0.0, 0.0, 0.0).pack(mav),
    ]


def test_core_answers_setpoints_and_ignores_foreign_ids(bridge_factory) -> None:
    core = bridge_factory()
    for pkt in _setpoint(0, sys_id=7):  # another vehicle
        core.receive(pkt, 0)
    core.poll(0)
    assert core.stats.ignored == 2 and core.stats.commands == 0
    for pkt in _setpoint(20):
        core.receive(pkt, 20_000)
    out = [m.get_type() for p in core.take() for m in dialect.mavlink(1, 1).parse_buffer(p)]
    assert out.count("FLAPINV_WING_KINEMATICS") == 2 and out.count("HIL_ACTUATOR_CONTROLS") == 1
    assert core.state == ACTIVE and core.stats.commands == 1


def test_core_counts_garbage_and_crc_errors_and_keeps_controlling(bridge_factory) -> None:
    core = bridge_factory()
    good = _setpoint(0)
    bad = bytearray(good[1])
    bad[-1] ^= 0xFF  # CRC byte
    core.receive(bytes(bad), 0)
    core.receive(b"\xfd\x09garbage that is not a frame", 0)
    core.receive(good[1][:7], 0)  # truncated frame: never completed by a later datagram
    assert core.stats.bad_frames >= 3 and core.stats.crc_errors >= 1 and core.stats.commands == 0
    for t, pkt in enumerate(good):
        core.receive(pkt, t)
    assert core.stats.commands == 1


def test_failsafe_on_setpoint_loss_is_bounded_and_recovers(bridge_factory) -> None:
    core = bridge_factory(setpoint_timeout_s=0.1)
    for pkt in _setpoint(0):
        core.receive(pkt, 0)
    core.poll(0)
    for t in range(10_000, 200_001, 10_000):
        core.poll(t)
    assert core.state == FAILSAFE and core.stats.failsafe_times_us == [110_000]
    msgs = [m for p in core.take() for m in dialect.mavlink(1, 1).parse_buffer(p)]
    fs = [m for m in msgs if m.get_type() == "FLAPINV_WING_KINEMATICS" and m.flags & 4]
    assert fs, "no failsafe command"
    bounds = core.chain.table.bounds
    assert all(bounds[0] - 1e-6 <= m.stroke_amplitude <= bounds[1] + 1e-6 and m.stroke_offset == 0 for m in fs)
    for pkt in _setpoint(210):
        core.receive(pkt, 210_000)
    assert core.state == ACTIVE and core.stats.recovery_times_us == [210_000]


def test_injection_spec_errors_name_the_item() -> None:
    from flapinv.errors import FlapinvError

    with pytest.raises(FlapinvError, match="'drop=2'"):
        inject.parse_injection("drop=2")
    with pytest.raises(FlapinvError, match="unknown fault"):
        inject.parse_injection("explode=1")
    spec = inject.parse_injection("drop=0.1,jitter=5ms,heartbeat-loss=1:2")
    assert spec.probabilities == {"drop": 0.1} and spec.jitter_ms == 5 and spec.intervals["heartbeat-loss"] == (1, 2)


def test_injection_is_seeded_and_counts_what_it_did() -> None:
    pkts = [(20_000 * i, _setpoint(20 * i)[1]) for i in range(500)]
    a = inject.parse_injection("drop=0.1,duplicate=0.1,reorder=0.1,corrupt=0.1,jitter=3")
    b = inject.parse_injection("drop=0.1,duplicate=0.1,reorder=0.1,corrupt=0.1,jitter=3")
    out_a, out_b = inject.apply(a, pkts, seed=3), inject.apply(b, pkts, seed=3)
    assert out_a == out_b and a.counts == b.counts
    assert len(out_a) == 500 - a.counts["drop"] + a.counts["duplicate"]
    assert all(x[0] <= y[0] for x, y in zip(out_a, out_a[1:]))
    originals = {q for _, q in pkts}
    alien = sum(p not in originals for _, p in out_a)  # corrupted packets (and copies of them)
    assert 0 < a.counts["corrupt"] <= alien <= a.counts["corrupt"] + a.counts["duplicate"]


def test_frame_decoder_gives_pymavlinks_messages() -> None:
    """:class:`wire.FrameDecoder` against ``MAVLink.decode``: every frame of a HIL fixture's
    session log (both directions), a string message, zero-stripped payloads, and corrupted CRCs
    (the same MAVError text)."""
    from flapinv.mavlink_bridge import wire

    mod = dialect.load()
    mav = dialect.mavlink(1, 1)
    decoder = wire.FrameDecoder(mav, mod)
    frames = [p for _, p in read_tlog(Path(__file__).parents[1] / "hil_fixtures" / "hover" / "session.tlog")][:3000]
    frames.append(mod.MAVLink_statustext_message(4, b"wing 1 hinge hot", 7, 2).pack(dialect.mavlink(3, 4)))
    frames.append(mod.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0).pack(dialect.mavlink(9, 1)))  # zero tail
    assert len({wire_id(f) for f in frames}) >= 5

    def view(msg: Any) -> tuple[Any, ...]:
        attrs = {k: v for k, v in vars(msg).items() if k != "_header"}
        return type(msg), msg.to_dict(), vars(msg._header), attrs

    for frame in frames:
        assert view(decoder.decode(frame)) == view(mav.decode(bytearray(frame)))
    for frame in frames[:50]:
        bad = frame[:-1] + bytes(((frame[-1] + 1) % 256,))
        with pytest.raises(mod.MAVError) as fast:
            decoder.decode(bad)
        with pytest.raises(mod.MAVError) as ref:
            mav.decode(bytearray(bad))
        assert fast.value.message == ref.value.message


def wire_id(frame: bytes) -> int:
    return frame[7] | frame[8] << 8 | frame[9] << 16


def test_fast_frames_equal_pymavlinks_bytes() -> None:
    """:func:`wire.pack` against pymavlink's own packing of the bridge's per-setpoint messages:
    random values, zero tails (MAVLink 2 strips them) and an all-zero payload."""
    from flapinv.mavlink_bridge import wire

    mod = dialect.load()
    rng = np.random.default_rng(8)
    for k in range(200):
        mav = dialect.mavlink(int(rng.integers(0, 256)), int(rng.integers(0, 256)))
        mav.seq = int(rng.integers(0, 256))
        zero = k % 10 == 0
        v = np.zeros(11) if zero else rng.standard_normal(11) * 10.0 ** rng.integers(-3, 4)
        ints = (
            [0] * 6 if zero else [int(rng.integers(0, 2**40)), int(rng.integers(0, 2**40)), *rng.integers(0, 2**31, 2)]
        )
        wing, flags = (0, 0) if zero else (int(rng.integers(0, 4)), int(rng.integers(0, 64)) if k % 3 else 0)
        ref = mod.MAVLink_flapinv_wing_kinematics_message(
            *ints[:4], wing, flags, *v[:5], [0.25, 0.75], v[5:7].tolist(), v[7:9].tolist(), v[9:11].tolist()
        ).pack(mav)
        got = wire.pack(
            mav, mod.MAVLink_flapinv_wing_kinematics_message, *ints[:4], *v[:5], 0.25, 0.75, *v[5:], wing, flags
        )
        assert got == ref
        controls = np.zeros(16) if zero else np.clip(rng.standard_normal(16), -1, 1)
        controls[12:] = 0.0
        mode, lock = (0, 0) if zero else (int(rng.integers(0, 256)), k % 2)
        ref = mav.hil_actuator_controls_encode(ints[0], controls.tolist(), mode, lock).pack(mav)
        assert wire.pack(mav, mod.MAVLink_hil_actuator_controls_message, ints[0], lock, *controls.tolist(), mode) == ref
    mav.signing.sign_outgoing = True  # signed frames are pymavlink's job, never silently unsigned
    with pytest.raises(FlapinvError, match="unsigned"):
        wire.pack(mav, mod.MAVLink_hil_actuator_controls_message, 0, 0, *([0.0] * 16), 0)
