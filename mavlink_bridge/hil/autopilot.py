"""The simulated autopilot: the vehicle's physics plant, its estimator output and setpoints.

:class:`AutopilotSim` flies the controller layer's plant (:class:`~flapinv.controller.sim.plant.Plant`,
the dataset physics of every wing plus the rigid body) with the wing commands it receives, and,
like a flight controller in offboard mode, streams what a bridge needs — clock-free, so the same
object runs over UDP in real time (:mod:`flapinv.mavlink_bridge.link`) and in lockstep
(:mod:`flapinv.mavlink_bridge.hil.session`). Every ``1/setpoint_hz`` (tick) it integrates the plant to
the tick and sends:

- at 1 Hz HEARTBEAT (type 16 flapping wing, autopilot generic, HIL enabled), SYSTEM_TIME and a
  TIMESYNC request (ns; pymavlink's common.xml has no target fields);
- the state estimate: wingbeat-mean attitude and rates (ATTITUDE_QUATERNION) and position and
  velocity (LOCAL_POSITION_NED), NED/FRD;
- a setpoint: on the stand during spin-up a FLAPINV_WRENCH_SETPOINT with HOLD (hover thrust);
  after the release, in ``attitude`` mode SET_ATTITUDE_TARGET from the scenario (thrust from the
  autopilot's altitude loop, hover = 0.5), in ``wrench`` mode FLAPINV_WRENCH_SETPOINT from its own
  attitude + altitude loop.

Received FLAPINV_WING_KINEMATICS are checked (source ids, wing id, finite, amplitude in [0, π],
shape in [0, 1], offset within ±π/4, frequency = the vehicle's, a wingbeat boundary in the future)
and the latest accepted command per wing for wingbeat k drives the plant from k's start; a
wingbeat that starts with no command for a wing is a deadline miss (the previous one is
repeated). Latency = receive time − send time of the setpoint a command answers.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from flapinv.controller.attitude import AttitudeController, euler_to_quat
from flapinv.controller.sim.characterize import swept_chain
from flapinv.controller.sim.plant import (
    Plant,
    make_context,
    quaternion_to_euler,
    stroke_input,
)
from flapinv.controller.sim.scenarios import scenario_by_name
from flapinv.controller.sim.simulate import release_state, wingbeat_mean_state
from flapinv.errors import FlapinvError
from flapinv.mavlink_bridge import dialect
from flapinv.mavlink_bridge.core import F_FAILSAFE, HIL_MODE, MAV, WRENCH_HOLD, reset_parser
from flapinv.mavlink_bridge.frames import flip_quaternion, flip_vector

Array = np.ndarray
MODES = ("attitude", "wrench")


@dataclass(frozen=True)
class AutopilotConfig:
    """``scenario`` and setpoint ``mode`` (attitude, wrench), ``vehicle`` preset, ``duration`` after
    the release (s; None = the scenario's), ``setpoint_hz``, ``spinup_beats`` on the stand,
    ``seed``/``wing_spread`` of the plant (default the nominal vehicle: the HIL session has no
    stand trim, and an untrimmed 5 % wing spread rolls the vehicle over with the learned policy),
    ``steps_per_beat`` (plant RK4 steps; a tick must be a whole number of them), own ids and the
    bridge's."""

    scenario: str = "hover"
    mode: str = "attitude"
    vehicle: str = "pair"
    duration: float | None = None
    setpoint_hz: float = 50.0
    spinup_beats: int = 14
    seed: int = 0
    wing_spread: float = 0.0
    steps_per_beat: int = 250
    system: int = 1
    component: int = MAV.MAV_COMP_ID_AUTOPILOT1
    bridge_system: int = 1
    bridge_component: int = MAV.MAV_COMP_ID_ONBOARD_COMPUTER


class AutopilotSim:
    """See the module docstring; drive with :meth:`tick` at :meth:`tick_times` and
    :meth:`receive`, collect packets with :meth:`take`."""

    def __init__(self, config: AutopilotConfig | None = None) -> None:
        self.config = cfg = config or AutopilotConfig()
        if cfg.mode not in MODES:
            raise FlapinvError(f"autopilot: unknown mode {cfg.mode!r}; choose one of {', '.join(MODES)}")
        if not (isinstance(cfg.setpoint_hz, (int, float)) and math.isfinite(cfg.setpoint_hz) and cfg.setpoint_hz > 0):
            raise FlapinvError(f"autopilot: --rate {cfg.setpoint_hz!r} must be a finite number of Hz > 0; try 50")
        if not (isinstance(cfg.wing_spread, (int, float)) and 0.0 <= cfg.wing_spread <= 0.5):
            raise FlapinvError(f"autopilot: --wing-spread {cfg.wing_spread!r} must be a number in [0, 0.5]")
        if not (isinstance(cfg.seed, int) and cfg.seed >= 0):
            raise FlapinvError(f"autopilot: --seed {cfg.seed!r} must be a whole number >= 0")
        self.scenario = scenario_by_name(cfg.scenario)
        duration = self.scenario.duration if cfg.duration is None else float(cfg.duration)
        if not (math.isfinite(duration) and 0.0 < duration <= 600.0):
            raise FlapinvError(f"autopilot: duration {cfg.duration!r} must be a number of seconds in (0, 600]")
        self.mod = dialect.load()
        self.mav = dialect.mavlink(cfg.system, cfg.component)
        self.parser = dialect.mavlink(cfg.system, cfg.component)
        chain = swept_chain(cfg.vehicle, "lookup")
        self.nominal = chain.vehicle
        self.vehicle = self.nominal.with_wing_spread(cfg.seed, cfg.wing_spread)
        self.plant = Plant(self.vehicle, cfg.steps_per_beat)
        f = self.vehicle.flap_hz
        steps = cfg.steps_per_beat * f / cfg.setpoint_hz
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise FlapinvError(
                f"autopilot: --rate {cfg.setpoint_hz:g} Hz is not a whole number of plant steps "
                f"({cfg.steps_per_beat} per {f:g} Hz wingbeat); try 50, 60 or 100 Hz"
            )
        self.steps_per_tick = int(round(steps))
        self.tick_us = 1e6 / cfg.setpoint_hz
        self.period = 1.0 / f
        self.spin_s = cfg.spinup_beats * self.period
        self.end_s = self.spin_s + duration
        self.attitude = AttitudeController(self.nominal, 1.0 / cfg.setpoint_hz, actuated=chain.problem.actuated)
        self.b0 = self.plant.body_offset
        self.x = self.plant.initial_state()
        self.step_i = 0
        n = self.vehicle.n_wings
        self.bw_k = chain.characterization.bw_k
        self.current = np.tile([0.0, self.bw_k, 0.0], (n, 1))
        self.pending: dict[int, dict[int, Array]] = {}
        self.recent: deque[Array] = deque()
        self.beat_wrench: list[Array] = []
        self.outbox: list[bytes] = []
        self.sent_setpoints: dict[int, int] = {}
        self.latencies_us: list[int] = []
        self.counts: Counter = Counter()
        self.track: list[tuple[float, Array, Array]] = []
        self.next_1hz_us = 0

    # --- clock ------------------------------------------------------------------------------
    def tick_times(self) -> list[int]:
        """Boot times (µs) of every tick of the session."""
        n = int(math.floor(self.end_s * self.config.setpoint_hz + 1e-9)) + 1
        return [int(round(i * self.tick_us)) for i in range(n)]

    def beat_start_us(self, k: int) -> int:
        return int(round(k * self.period * 1e6))

    # --- plant ------------------------------------------------------------------------------
    def _advance(self, n_steps: int) -> None:
        spb = self.config.steps_per_beat
        while n_steps > 0:
            if self.step_i % spb == 0:
                self._start_beat(self.step_i // spb)
            chunk = min(n_steps, spb - self.step_i % spb)
            k = self.step_i // spb
            held = k < self.config.spinup_beats
            t_mid = (self.step_i + 0.5 * chunk) * self.plant.dt - self.spin_s
            force, torque = (None, None) if held else self.scenario.disturbance(t_mid, self.vehicle.weight)
            ctx = make_context(
                k * self.period,
                clamp=held,
                ramp_start=self.period,
                ramp_duration=self.period,
                disturbance_force=force,
                disturbance_torque=torque,
            )
            roll = self.plant.rollout(self.x, self.inputs, ctx, chunk / spb)
            if not np.isfinite(roll.states).all():
                raise FlapinvError(f"autopilot: plant diverged at t={self.step_i * self.plant.dt:.3f} s")
            self.x = roll.states[-1]
            self.recent.append(roll.states[1:])
            self.beat_wrench.append(roll.body_wrench)
            while sum(len(s) for s in self.recent) - len(self.recent[0]) >= spb:
                self.recent.popleft()
            self.step_i += chunk
            n_steps -= chunk

    def _start_beat(self, k: int) -> None:
        if k == self.config.spinup_beats and self.beat_wrench:
            self.x = release_state(self.x, np.concatenate(self.beat_wrench), self.plant.dt, self.vehicle, self.b0)
        self.beat_wrench = []
        new = self.current.copy()
        got = self.pending.pop(k, {})
        for w in range(len(new)):
            if w in got:
                new[w] = got[w]
            elif k > 0:
                self.counts["deadline_misses"] += 1
        self.inputs = stroke_input(self.current, new)
        self.current = new
        for old in [b for b in self.pending if b < k]:
            del self.pending[old]

    def _estimate(self) -> tuple[Array, Array, Array, Array]:
        states = np.concatenate(list(self.recent))[-self.config.steps_per_beat :]
        return wingbeat_mean_state(states, self.b0)

    # --- ticks ------------------------------------------------------------------------------
    def tick(self, now_us: int) -> None:
        """Integrate the plant to boot time ``now_us`` (a tick time) and queue this tick's packets."""
        target = int(round(now_us / self.tick_us)) * self.steps_per_tick
        if target > self.step_i:
            self._advance(target - self.step_i)
        ms = int(round(now_us / 1000))
        if now_us >= self.next_1hz_us:
            self.next_1hz_us += 1_000_000
            held = now_us * 1e-6 < self.spin_s
            self._send(
                self.mav.heartbeat_encode(
                    MAV.MAV_TYPE_FLAPPING_WING,
                    MAV.MAV_AUTOPILOT_GENERIC,
                    HIL_MODE,
                    0,
                    MAV.MAV_STATE_STANDBY if held else MAV.MAV_STATE_ACTIVE,
                )
            )
            self._send(self.mav.system_time_encode(0, ms))
            self._send(self.mav.timesync_encode(0, now_us * 1000))
        if not self.recent:
            q, rates, vel, pos = np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3), np.zeros(3)
        else:
            q, rates, vel, pos = self._estimate()
        qn, rn, pn, vn = flip_quaternion(q), flip_vector(rates), flip_vector(pos), flip_vector(vel)
        self._send(self.mav.attitude_quaternion_encode(ms, *map(float, qn), *map(float, rn), [0.0] * 4))
        self._send(self.mav.local_position_ned_encode(ms, *map(float, pn), *map(float, vn)))
        t = now_us * 1e-6 - self.spin_s
        cfg = self.config
        if t < 0.0:
            self._wrench(ms, np.array([self.nominal.weight, 0.0, 0.0, 0.0]), WRENCH_HOLD)
        else:
            sp = self.scenario.setpoint(t)
            q_ref = euler_to_quat(*sp.euler)
            cmd = self.attitude.command(q, rates, vel, pos, q_ref, sp.rates, sp.altitude)
            self.track.append((t, quaternion_to_euler(q), sp.euler))
            if cfg.mode == "wrench":
                self._wrench(ms, cmd, 0)
            else:
                thrust = float(np.clip(cmd[0] / (2.0 * self.nominal.weight), 0.0, 1.0))
                self._send(
                    self.mav.set_attitude_target_encode(
                        ms,
                        cfg.bridge_system,
                        cfg.bridge_component,
                        0,
                        flip_quaternion(q_ref).tolist(),
                        *map(float, flip_vector(sp.rates)),
                        thrust,
                    )
                )
        self.sent_setpoints[ms] = now_us
        self.counts["setpoints_sent"] += 1

    def _wrench(self, ms: int, cmd: Array, flags: int) -> None:
        self._send(
            self.mod.MAVLink_flapinv_wrench_setpoint_message(
                ms, self.config.bridge_system, self.config.bridge_component, flags, *map(float, cmd)
            )
        )

    def _send(self, msg: Any) -> None:
        self.outbox.append(msg.pack(self.mav))

    def take(self) -> list[bytes]:
        out, self.outbox = self.outbox, []
        return out

    # --- commands ---------------------------------------------------------------------------
    def receive(self, data: bytes, now_us: int) -> None:
        """Check and store the wing commands in one datagram received at boot time ``now_us``."""
        for msg in self.parser.parse_buffer(data) or []:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.counts["bad_frames"] += 1
                continue
            if (msg.get_srcSystem(), msg.get_srcComponent()) != (
                self.config.bridge_system,
                self.config.bridge_component,
            ):
                self.counts["ignored"] += 1
                continue
            self.counts["rx_" + kind] += 1
            if kind == "FLAPINV_WING_KINEMATICS":
                self._command(msg, now_us)
        if self.parser.buf_len() > 0:
            self.counts["bad_frames"] += 1
            reset_parser(self.parser)

    def _command(self, msg: Any, now_us: int) -> None:
        n = self.vehicle.n_wings
        k = int(round(msg.beat_start_usec / (self.period * 1e6)))
        values = [msg.stroke_amplitude, msg.stroke_shape, msg.stroke_offset, msg.frequency]
        ok = (
            msg.wing_id < n
            and all(math.isfinite(v) for v in values)
            and 0.0 <= msg.stroke_amplitude <= math.pi
            and 0.0 <= msg.stroke_shape <= 1.0
            and abs(msg.stroke_offset) <= math.pi / 4
            and abs(msg.frequency - self.vehicle.flap_hz) < 1e-3
        )
        if not ok:
            self.counts["rejected_commands"] += 1
            return
        if self.beat_start_us(k) != msg.beat_start_usec or msg.beat_start_usec <= now_us:
            self.counts["late_commands"] += 1
            return
        if msg.flags & F_FAILSAFE:
            self.counts["failsafe_commands"] += 1
        self.counts["commands_accepted"] += 1
        self.pending.setdefault(k, {})[msg.wing_id] = np.array(
            [msg.stroke_amplitude, msg.stroke_shape, msg.stroke_offset]
        )
        sent = self.sent_setpoints.get(msg.setpoint_time_ms)
        if sent is not None and msg.wing_id == n - 1 and not msg.flags & F_FAILSAFE:
            self.latencies_us.append(now_us - sent)

    def summary(self) -> dict[str, Any]:
        """Counters, latency percentiles (µs) and the attitude tracking after the release."""
        lat = np.asarray(self.latencies_us, dtype=np.float64)
        out: dict[str, Any] = {"config": asdict(self.config), "counts": dict(sorted(self.counts.items()))}
        out["latency_us"] = {
            "n": int(lat.size),
            "p50": float(np.percentile(lat, 50)) if lat.size else None,
            "p99": float(np.percentile(lat, 99)) if lat.size else None,
        }
        if self.track:
            err = np.array([e - r for _, e, r in self.track])
            err[:, 2] = np.angle(np.exp(1j * err[:, 2]))
            out["attitude_rms_deg"] = dict(
                zip(("roll", "pitch", "yaw"), map(float, np.degrees(np.sqrt(np.mean(err**2, axis=0)))))
            )
            out["altitude_m_final"] = float(self._estimate()[3][2])
        return out
