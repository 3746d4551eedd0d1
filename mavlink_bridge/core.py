"""The bridge's control logic, free of sockets and clocks: bytes and a time in, packets out.

:class:`BridgeCore` is driven by :meth:`~BridgeCore.receive` (one datagram at the core's time
``now_us``) and :meth:`~BridgeCore.poll` (timers), and collects outgoing packets that the caller
sends (:mod:`flapinv.mavlink_bridge.link` over UDP in real time, the lockstep replay and the
fixture recorder with simulated time), so a lockstep run is deterministic.

From the autopilot (system/component ids in :class:`BridgeConfig`; anything else is ignored and
counted): HEARTBEAT, SYSTEM_TIME (maps the core clock to autopilot boot time, min filter over
the link delay), TIMESYNC requests (answered: tc1 = core time ns, ts1 mirrored), the state
estimate ATTITUDE_QUATERNION + LOCAL_POSITION_NED (NED/FRD, converted to the controller's NWU/FLU by
:mod:`~flapinv.mavlink_bridge.frames`) and setpoints:

- SET_ATTITUDE_TARGET (targets = the bridge): attitude quaternion, body rates and normalised
  thrust (0..1, hover = 0.5: thrust N = 2·weight·thrust; ignored throttle = hover). The bridge's
  attitude loop (:class:`~flapinv.controller.attitude.AttitudeController`, updated at the
  setpoint rate) turns it and the latest state into the torques; needs a state younger than
  ``state_timeout_s``.
- FLAPINV_WRENCH_SETPOINT: a wrench from the autopilot's own attitude loop (HOLD = on the stand).

Every accepted setpoint runs one control step: wrench → allocation → force windows → inverse
model (:class:`~flapinv.controller.chain.ControlChain`) → one FLAPINV_WING_KINEMATICS per wing for the
next wingbeat (first boundary strictly after the setpoint time; boundaries at multiples of
1/f in autopilot boot time) plus the HIL_ACTUATOR_CONTROLS mirror (per wing w, channels
4w..4w+3: Φ/π, K, φ0/(π/2), lift / weight; flags bit 0 = lockstep). FLAPINV_BRIDGE_STATUS at
``status_hz``, HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) at 1 Hz.

Failsafe: no heartbeat for ``heartbeat_timeout_s`` or no setpoint for ``setpoint_timeout_s``
after the link was up, or a control step that fails → state FAILSAFE: the lookup table's command
for ``failsafe_lift`` × the hover lift per wing (level, bounded by the envelope) once per
wingbeat; back to ACTIVE when a heartbeat and a setpoint are fresh again. Malformed frames and
CRC errors are counted (robust parsing) and never stop the loop. Well-framed messages with bad
content (NaN, ±Inf, a zero quaternion, values beyond physical limits, a time stamp off the
autopilot's clock: :mod:`~flapinv.mavlink_bridge.checks`) are rejected and counted per reason
(``rejected``, ``rejects``); a rejected state message leaves the last good state, which ages
until setpoints go stale and the failsafe takes over; a rejected setpoint does not refresh the
link. Nothing a peer sends stops the loop.
"""

from __future__ import annotations

import hashlib
import math
import time
from collections import Counter
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from flapinv.controller.attitude import AttitudeController
from flapinv.controller.chain import ControlChain
from flapinv.controller.commands import EXPORT_BACKENDS, StrokeCommand
from flapinv.errors import FlapinvError
from flapinv.mavlink_bridge import checks, dialect, wire

Array = np.ndarray
# Enum values from the generated dialect (flapinv.xml and the common.xml it includes), short names.
MAV = dialect.load()
WAITING, ACTIVE, FAILSAFE = (
    MAV.FLAPINV_BRIDGE_STATE_WAITING,
    MAV.FLAPINV_BRIDGE_STATE_ACTIVE,
    MAV.FLAPINV_BRIDGE_STATE_FAILSAFE,
)
STATE_NAMES = {WAITING: "waiting", ACTIVE: "active", FAILSAFE: "failsafe"}
HIL_MODE = MAV.MAV_MODE_FLAG_HIL_ENABLED | MAV.MAV_MODE_FLAG_SAFETY_ARMED
F_POLICY_FALLBACK = MAV.FLAPINV_WING_FLAGS_POLICY_FALLBACK
F_CLIPPED = MAV.FLAPINV_WING_FLAGS_CLIPPED
F_FAILSAFE = MAV.FLAPINV_WING_FLAGS_FAILSAFE
F_ALLOC_FALLBACK = MAV.FLAPINV_WING_FLAGS_ALLOCATION_FALLBACK
F_SATURATED = MAV.FLAPINV_WING_FLAGS_SATURATED
F_NO_PREDICTION = MAV.FLAPINV_WING_FLAGS_NO_PREDICTION
WRENCH_HOLD = MAV.FLAPINV_WRENCH_FLAGS_HOLD
KINEMATICS_MSG = MAV.MAVLink_flapinv_wing_kinematics_message
ACTUATORS_MSG = MAV.MAVLink_hil_actuator_controls_message


@dataclass(frozen=True)
class BridgeConfig:
    """Ids (``system``/``component`` of the bridge, ``autopilot_system``/``autopilot_component``
    it listens to), timeouts (s), ``failsafe_lift`` (share of the hover lift, –),
    ``setpoint_hz`` (the rate the attitude loop is updated at), ``status_hz``,
    ``clock_tolerance_s`` (how far a time stamp may lie from the autopilot's clock),
    ``lockstep`` (simulated time: status reports no compute time, the mirror sets flag 1) and
    ``inference`` (what runs an exported model: ``auto``, the exported C kernel for an MCU-sized
    fp32 model and onnxruntime otherwise; ``onnxruntime``; ``c``; see
    :func:`flapinv.controller.inverse.open_model`). Checked on construction: one-line error naming
    the field."""

    system: int = 1
    component: int = MAV.MAV_COMP_ID_ONBOARD_COMPUTER
    autopilot_system: int = 1
    autopilot_component: int = MAV.MAV_COMP_ID_AUTOPILOT1
    heartbeat_timeout_s: float = 2.0
    setpoint_timeout_s: float = 0.25
    state_timeout_s: float = 0.1
    failsafe_lift: float = 0.9
    setpoint_hz: float = 50.0
    status_hz: float = 2.0
    clock_tolerance_s: float = 0.5
    lockstep: bool = False
    inference: str = "auto"

    def __post_init__(self) -> None:
        if self.inference not in EXPORT_BACKENDS:
            raise FlapinvError(
                f"bridge config: inference = {self.inference!r} must be one of {', '.join(EXPORT_BACKENDS)}"
            )
        for name in ("system", "component", "autopilot_system", "autopilot_component"):
            value = getattr(self, name)
            if not (isinstance(value, int) and 0 <= value <= 255):
                raise FlapinvError(f"bridge config: {name} = {value!r} must be a MAVLink id in 0..255")
        for name in (
            "heartbeat_timeout_s",
            "setpoint_timeout_s",
            "state_timeout_s",
            "failsafe_lift",
            "setpoint_hz",
            "status_hz",
            "clock_tolerance_s",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise FlapinvError(f"bridge config: {name} = {value!r} must be a finite number > 0")

    @classmethod
    def from_dict(cls, table: dict[str, Any], where: str) -> BridgeConfig:
        """The config of a recorded ``table`` (``where`` names it in errors): an unknown
        field is a one-line error listing the known ones, not a ``TypeError``."""
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(table) - set(known))
        if unknown:
            raise FlapinvError(
                f"{where}: unknown field {unknown[0]!r} (known: {', '.join(known)}); regenerate the fixture "
                "(hil_fixtures/regenerate.sh) or remove the field"
            )
        return cls(**table)


@dataclass
class BridgeStats:
    """Counters of one bridge run (reported by FLAPINV_BRIDGE_STATUS or the replay summary);
    ``rejected`` messages with bad content, ``rejects`` of them per reason (message.field: problem)."""

    datagrams: int = 0
    messages: int = 0
    bad_frames: int = 0
    crc_errors: int = 0
    ignored: int = 0
    setpoints: int = 0
    stale_setpoints: int = 0
    commands: int = 0
    allocation_fallbacks: int = 0
    policy_fallbacks: int = 0
    failsafe_events: int = 0
    recoveries: int = 0
    queue_drops: int = 0
    rejected: int = 0
    control_failures: int = 0
    by_type: Counter = field(default_factory=Counter)
    rejects: Counter = field(default_factory=Counter)
    failsafe_times_us: list[int] = field(default_factory=list)
    recovery_times_us: list[int] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k not in ("by_type", "rejects")}
        d["by_type"] = dict(sorted(self.by_type.items()))
        d["rejects"] = dict(sorted(self.rejects.items()))
        return d


def _nearest(values: tuple[float, ...], target: float) -> int:
    """The index of the value nearest to ``target`` (the first of a tie, as ``np.argmin``)."""
    return min(range(len(values)), key=lambda i: abs(values[i] - target))


def reset_parser(parser: Any) -> None:
    """Drop a partial frame from a pymavlink parser (its state after construction)."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = dialect.load().HEADER_LEN_V1 + 2
    parser.have_prefix_error = False


def model_id(path: Path | None) -> tuple[int, str]:
    """(first 4 bytes of the sha256 of the model's files, short name) for the status message."""
    if path is None:
        return 0, "none"
    path = Path(path)
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    h = hashlib.sha256()
    for p in files:
        if p.suffix in (".onnx", ".safetensors", ".json"):
            h.update(p.read_bytes())
    return int.from_bytes(h.digest()[:4], "big"), path.stem if path.is_file() else path.name


class BridgeCore:
    """One bridge (see the module docstring): ``chain`` of the vehicle, ``config``, and the
    ``model_name``/``model_id`` it reports."""

    def __init__(
        self, chain: ControlChain, config: BridgeConfig | None = None, model_name: str = "", model_ident: int = 0
    ) -> None:
        self.chain = chain
        self.config = cfg = config or BridgeConfig()
        self.mod = dialect.load()
        self.mav = dialect.mavlink(cfg.system, cfg.component)
        self.parser = dialect.mavlink(cfg.system, cfg.component)
        self.decoder = wire.FrameDecoder(self.parser, self.mod)
        self._picks: dict[tuple[float, ...], list[int]] = {}  # decoded phases → the two sent
        vehicle = chain.vehicle
        self.period_us = 1e6 / vehicle.flap_hz
        self.attitude = self._attitude_controller()
        chain.allocator.reset(chain.problem.preferred)
        self.model_name = model_name[:16]
        self.model_ident = int(model_ident) & 0xFFFFFFFF
        self.stats = BridgeStats()
        self.state = WAITING
        self.outbox: list[bytes] = []
        self.clock = checks.BootClock(cfg.clock_tolerance_s * 1e6)
        self.last_heartbeat_us: int | None = None
        self.last_setpoint_us: int | None = None
        self.attitude_state: tuple[int, tuple[float, ...], tuple[float, ...]] | None = None
        self.position_state: tuple[int, tuple[float, ...], tuple[float, ...]] | None = None
        self.last_saturated = False
        self.seq = 0
        self.next_heartbeat_us = 0
        self.next_status_us = 0
        self.next_failsafe_beat = -1
        self.last_step_us = 0

    def _attitude_controller(self) -> AttitudeController:
        """A fresh attitude loop (zero integrators) updated at the setpoint rate."""
        return AttitudeController(
            self.chain.vehicle, 1.0 / self.config.setpoint_hz, actuated=self.chain.problem.actuated
        )

    # --- time -------------------------------------------------------------------------------
    @property
    def boot_offset_us(self) -> float | None:
        """Core time − autopilot boot time (µs), None before an accepted SYSTEM_TIME."""
        return self.clock.offset

    def boot_time_us(self, now_us: int) -> int:
        """The autopilot boot time at core time ``now_us`` (0-offset before any SYSTEM_TIME)."""
        return int(round(now_us - (self.boot_offset_us or 0.0)))

    def next_beat(self, boot_us: float) -> int:
        """Index of the first wingbeat boundary strictly after ``boot_us``."""
        return int(math.floor(boot_us / self.period_us + 1e-9)) + 1

    def beat_start_us(self, k: int) -> int:
        return int(round(k * self.period_us))

    # --- input ------------------------------------------------------------------------------
    def receive(self, data: bytes, now_us: int) -> None:
        """Parse one datagram received at ``now_us`` and act on each message in it."""
        self.stats.datagrams += 1
        try:
            msgs = self._one_frame(data) or self.parser.parse_buffer(data) or []
        except Exception:  # robust parsing should not raise; a parser bug must not stop control
            self.stats.bad_frames += 1
            reset_parser(self.parser)
            return
        for msg in msgs:
            self._dispatch(msg, now_us)
        if self.parser.buf_len() > 0:  # a datagram never continues in the next one
            self.stats.bad_frames += 1
            reset_parser(self.parser)

    def _one_frame(self, data: bytes) -> list[Any] | None:
        """A datagram that is exactly one unsigned MAVLink 2 frame, decoded as the robust parser
        does it (a MAVError → BAD_DATA) without its byte-wise buffering (~40 µs a message), by
        :class:`~flapinv.mavlink_bridge.wire.FrameDecoder`; None for anything else, which goes
        through the parser."""
        if len(data) < 12 or data[0] != 0xFD or data[2] != 0 or len(data) != data[1] + 12 or self.parser.buf_len():
            return None
        try:
            return [self.decoder.decode(data)]
        except self.mod.MAVError as exc:
            return [self.mod.MAVLink_bad_data(bytearray(data), exc.message)]

    def _dispatch(self, msg: Any, now_us: int) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.stats.bad_frames += 1
            if "CRC" in str(getattr(msg, "reason", "")):
                self.stats.crc_errors += 1
            return
        self.stats.messages += 1
        cfg = self.config
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (cfg.autopilot_system, cfg.autopilot_component):
            self.stats.ignored += 1
            return
        self.stats.by_type[kind] += 1
        handler = getattr(self, "_on_" + kind.lower(), None)
        if handler is None:
            self.stats.ignored += 1
            return
        try:
            handler(msg, now_us)
        except checks.Rejected as exc:
            self._reject(exc.reason)

    def _reject(self, reason: str) -> None:
        """Count a message whose content cannot be used (``reason``: message.field: problem)."""
        self.stats.rejected += 1
        self.stats.rejects[reason] += 1

    def _targets_me(self, msg: Any) -> bool:
        ok = (msg.target_system, msg.target_component) == (self.config.system, self.config.component)
        if not ok:
            self.stats.ignored += 1
        return ok

    def _on_heartbeat(self, msg: Any, now_us: int) -> None:
        self.last_heartbeat_us = now_us
        self._maybe_recover(now_us)

    def _on_system_time(self, msg: Any, now_us: int) -> None:
        self.clock.system_time(msg.time_boot_ms, now_us)

    def _on_timesync(self, msg: Any, now_us: int) -> None:
        if msg.tc1 == 0:
            self._send(self.mav.timesync_encode(now_us * 1000, msg.ts1))

    def _on_attitude_quaternion(self, msg: Any, now_us: int) -> None:
        q, rates = checks.attitude_state(msg)
        self.clock.stamp("ATTITUDE_QUATERNION", msg.time_boot_ms, now_us)
        self.attitude_state = (now_us, q, rates)

    def _on_local_position_ned(self, msg: Any, now_us: int) -> None:
        pos, vel = checks.position_state(msg)
        self.clock.stamp("LOCAL_POSITION_NED", msg.time_boot_ms, now_us)
        self.position_state = (now_us, pos, vel)

    def _on_set_attitude_target(self, msg: Any, now_us: int) -> None:
        if not self._targets_me(msg):
            return
        q_ref, rates_ref, thrust = checks.attitude_setpoint(msg)
        self.clock.stamp("SET_ATTITUDE_TARGET", msg.time_boot_ms, now_us)
        fresh = self.config.state_timeout_s * 1e6
        att, posn = self.attitude_state, self.position_state
        if att is None or posn is None or now_us - att[0] > fresh or now_us - posn[0] > fresh:
            self.stats.stale_setpoints += 1
            return
        _, q, rates = att
        _, pos, vel = posn
        wrench = self.attitude.command(
            q, rates, vel, pos, q_ref, rates_ref, float(pos[2]), saturated=self.last_saturated
        )
        weight = self.chain.vehicle.weight
        wrench[0] = weight if thrust is None else 2.0 * weight * min(max(thrust, 0.0), 1.0)
        self._control(wrench, msg.time_boot_ms, now_us)

    def _on_flapinv_wrench_setpoint(self, msg: Any, now_us: int) -> None:
        if not self._targets_me(msg):
            return
        wrench = checks.wrench_setpoint(msg, self.chain.problem.axis_scale)
        self.clock.stamp("FLAPINV_WRENCH_SETPOINT", msg.time_boot_ms, now_us)
        self._control(wrench, msg.time_boot_ms, now_us)

    # --- control ----------------------------------------------------------------------------
    def _control(self, wrench: Array, setpoint_ms: int, now_us: int) -> None:
        self.stats.setpoints += 1
        self.last_setpoint_us = now_us
        self._maybe_recover(now_us)
        if self.state == WAITING and self.last_heartbeat_us is not None:
            self.state = ACTIVE
        if self.state != ACTIVE:
            return
        t0 = time.perf_counter()
        k = self.next_beat(setpoint_ms * 1000.0)
        try:
            alloc, stroke = self.chain.allocate_and_command(wrench, k * self.period_us * 1e-6)
        except (FlapinvError, ArithmeticError, np.linalg.LinAlgError):
            self._control_failed(now_us)
            return
        n = self.chain.vehicle.n_wings
        saturated = alloc.saturated[:n].tolist()
        self.last_saturated = any(saturated)
        if alloc.fallback:
            self.stats.allocation_fallbacks += 1
        common = F_ALLOC_FALLBACK if alloc.fallback else 0
        flags = [common | (F_SATURATED if s else 0) for s in saturated]
        self._emit_command(stroke, alloc.u[:n], flags, k, setpoint_ms, now_us)
        self.last_step_us = 0 if self.config.lockstep else int((time.perf_counter() - t0) * 1e6)

    def _emit_command(
        self, stroke: StrokeCommand, lifts: Array, flags: list[int], k: int, setpoint_ms: int, now_us: int
    ) -> None:
        """The wing commands and the actuator controls of one control step into the outbox (per-wing
        values as Python floats: a few wings, where numpy's per-call cost would dominate)."""
        wing_flags = list(flags)
        if stroke.fallback is not None:
            fallback = stroke.fallback.tolist()
            wing_flags = [f | (F_POLICY_FALLBACK if b else 0) for f, b in zip(wing_flags, fallback, strict=True)]
            self.stats.policy_fallbacks += sum(fallback)
        if stroke.clipped is not None:
            wing_flags = [f | (F_CLIPPED if b else 0) for f, b in zip(wing_flags, stroke.clipped.tolist(), strict=True)]
        at = [0.25, 0.75]
        predicted = None
        if stroke.predicted is None:
            wing_flags = [f | F_NO_PREDICTION for f in wing_flags]
        else:  # the predicted phases nearest to 1/4 and 3/4 of the wingbeat (the first of a tie)
            phases = tuple(np.asarray(stroke.phases, dtype=np.float64).tolist())
            pick = self._picks.get(phases)
            if pick is None:
                pick = self._picks[phases] = [_nearest(phases, a) for a in at]
            at = [phases[i] for i in pick]
            predicted = [[wing[i] for i in pick] for wing in stroke.predicted.tolist()]
        t_us = self.boot_time_us(now_us)
        f = self.chain.vehicle.flap_hz
        weight = self.chain.vehicle.weight
        beat_us = self.beat_start_us(k)
        seq = self.seq & 0xFFFFFFFF
        controls = [0.0] * 16
        for w, ((amp, shape, offset, *_), lift) in enumerate(zip(stroke.strokes.tolist(), lifts.tolist(), strict=True)):
            if predicted is None:
                stroke_at, elev, pitch = [offset + 0.5 * amp, offset - 0.5 * amp], [0.0, 0.0], [0.0, 0.0]
            else:
                (s0, e0, p0), (s1, e1, p1) = predicted[w]
                stroke_at, elev, pitch = [s0, s1], [e0, e1], [p0, p1]
            self.outbox.append(
                wire.pack(
                    self.mav,
                    KINEMATICS_MSG,
                    t_us,
                    beat_us,
                    setpoint_ms,
                    seq,
                    f,
                    amp,
                    shape,
                    offset,
                    lift,
                    *at,
                    *stroke_at,
                    *elev,
                    *pitch,
                    w,
                    wing_flags[w],
                )
            )
            if w < 4:
                controls[4 * w : 4 * w + 4] = [amp / np.pi, shape, offset / (np.pi / 2.0), lift / weight]
        self.outbox.append(
            wire.pack(
                self.mav,
                ACTUATORS_MSG,
                t_us,
                1 if self.config.lockstep else 0,
                *[min(max(v, -1.0), 1.0) for v in controls[: 4 * len(wing_flags)]],  # np.clip's, NaN kept
                *controls[4 * len(wing_flags) :],
                HIL_MODE,
            )
        )
        self.seq += 1
        self.stats.commands += 1

    def _control_failed(self, now_us: int) -> None:
        """A control step that raised (the checks should make this impossible): count it, restart
        the attitude loop (its integrators may hold the bad value) and fly the failsafe until the
        next accepted setpoint tries again."""
        self.stats.control_failures += 1
        self.attitude = self._attitude_controller()
        self._enter_failsafe(now_us)

    # --- timers -----------------------------------------------------------------------------
    def _maybe_recover(self, now_us: int) -> None:
        if self.state == FAILSAFE and self._link_fresh(now_us):
            self.state = ACTIVE
            self.stats.recoveries += 1
            self.stats.recovery_times_us.append(now_us)

    def _link_fresh(self, now_us: int) -> bool:
        cfg = self.config
        return (
            self.last_heartbeat_us is not None
            and self.last_setpoint_us is not None
            and now_us - self.last_heartbeat_us <= cfg.heartbeat_timeout_s * 1e6
            and now_us - self.last_setpoint_us <= cfg.setpoint_timeout_s * 1e6
        )

    def poll(self, now_us: int) -> None:
        """Timers at core time ``now_us``: heartbeat, status, failsafe entry and its commands."""
        if self.state == ACTIVE and not self._link_fresh(now_us):
            self._enter_failsafe(now_us)
        if self.state == FAILSAFE:
            k = self.next_beat(self.boot_time_us(now_us))
            if k != self.next_failsafe_beat:
                self.next_failsafe_beat = k
                self._failsafe_command(k, now_us)
        if now_us >= self.next_heartbeat_us:
            self.next_heartbeat_us = now_us + 1_000_000
            self._send(
                self.mav.heartbeat_encode(
                    MAV.MAV_TYPE_ONBOARD_CONTROLLER,
                    MAV.MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    MAV.MAV_STATE_CRITICAL if self.state == FAILSAFE else MAV.MAV_STATE_ACTIVE,
                )
            )
        if now_us >= self.next_status_us:
            self.next_status_us = now_us + int(1e6 / self.config.status_hz)
            self._send(self.status_message(now_us))

    def _enter_failsafe(self, now_us: int) -> None:
        """State FAILSAFE from ``now_us`` (its commands start at the next :meth:`poll`)."""
        self.state = FAILSAFE
        self.stats.failsafe_events += 1
        self.stats.failsafe_times_us.append(now_us)
        self.next_failsafe_beat = -1

    def _failsafe_command(self, k: int, now_us: int) -> None:
        n = self.chain.vehicle.n_wings
        lift = self.config.failsafe_lift * self.chain.vehicle.weight / n
        lifts = np.full(n, lift)
        stroke = self.chain.table.command(lifts, np.zeros(n), k * self.period_us * 1e-6)
        self._emit_command(stroke, lifts, [F_FAILSAFE] * n, k, 0, now_us)

    def status_message(self, now_us: int) -> Any:
        s = self.stats
        return self.mod.MAVLink_flapinv_bridge_status_message(
            self.boot_time_us(now_us),
            self.state,
            min(s.failsafe_events, 0xFFFF),
            s.commands,
            s.setpoints,
            s.allocation_fallbacks,
            s.policy_fallbacks,
            s.bad_frames,
            s.ignored,
            s.queue_drops,
            self.model_ident,
            min(self.last_step_us, 0xFFFFFFFF),
            self.model_name.encode("ascii", "replace"),
            min(s.rejected, 0xFFFFFFFF),
        )

    def _send(self, msg: Any) -> None:
        self.outbox.append(msg.pack(self.mav))

    def take(self) -> list[bytes]:
        """The packets produced since the last call, in order."""
        out, self.outbox = self.outbox, []
        return out
