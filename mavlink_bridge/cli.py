"""``flapinv bridge``, ``flapinv autopilot-sim`` and ``flapinv hil record|replay``.

Bad input (an unknown scenario or mode, a URL that cannot be opened or whose host does not
resolve, a missing fixture file, a bad ``--inject`` item, a number that is NaN, infinite or out of
range, an ``--out`` that is a file) is one line and exit 2, refused while the options are parsed
(the argparse types of :mod:`flapinv.cli.argtypes`) or before any file is touched; a replay that
differs from its golden outputs or loses commands prints the differences and exits 1.
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flapinv.atomic import write_text_atomic
from flapinv.cli.argtypes import finite_float, from_flapinv_error, non_negative_int, output_file
from flapinv.controller.commands import EXPORT_BACKENDS

if TYPE_CHECKING:
    from flapinv.mavlink_bridge.hil.autopilot import AutopilotConfig

DEFAULT_AUTOPILOT = "udpout:127.0.0.1:14550"
DEFAULT_BRIDGE = "udpin:127.0.0.1:14550"
SECONDS = finite_float(0.0, low_open=True, unit="s")
RATE_HZ = finite_float(0.0, 1000.0, low_open=True, unit="Hz")


def _check_url(text: str) -> str:
    """:func:`~flapinv.mavlink_bridge.link.check_url` (imported when a URL option is parsed)."""
    from flapinv.mavlink_bridge.link import check_url

    return check_url(text)


def _check_inject(text: str) -> object:
    """:func:`~flapinv.mavlink_bridge.hil.inject.parse_injection` (imported when ``--inject`` is parsed)."""
    from flapinv.mavlink_bridge.hil.inject import parse_injection

    return parse_injection(text)


mavlink_url = from_flapinv_error(_check_url)
inject_spec = from_flapinv_error(_check_inject, strip="--inject ")
_speed = finite_float(0.0, low_open=True)


def replay_rate(text: str) -> float | str:
    """``--rate`` of a replay: ``max`` or a finite factor of real time > 0."""
    if text == "max":
        return text
    try:
        return _speed(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"{text!r} is neither max nor a finite number > 0 (× real time)") from None


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``bridge``, ``autopilot-sim`` and ``hil``."""
    br = sub.add_parser("bridge", help="MAVLink bridge: autopilot setpoints → controller chain → wing commands")
    br.add_argument(
        "--autopilot",
        default=DEFAULT_AUTOPILOT,
        type=mavlink_url,
        help=f"pymavlink URL of the autopilot link (default {DEFAULT_AUTOPILOT}: talk first)",
    )
    br.add_argument(
        "--model", type=Path, default=None, help="run directory, export folder or .onnx (default: lookup table)"
    )
    br.add_argument("--vehicle", default="pair")
    br.add_argument(
        "--inference",
        default="auto",
        choices=list(EXPORT_BACKENDS),
        help="what runs an exported model: auto (default: its exported C kernel for an MCU-sized fp32 "
        "model, else onnxruntime), onnxruntime or c",
    )
    br.add_argument(
        "--characterization",
        type=Path,
        default=None,
        help="wing characterization file (flapinv characterize; default: characterization.json "
        "beside the model, required without --model)",
    )
    br.add_argument("--duration", type=SECONDS, default=None, help="seconds to run (default: until Ctrl-C)")
    br.add_argument(
        "--busy-poll",
        action="store_true",
        help="poll the socket instead of sleeping (one core at 100 %%; keeps the loop's caches warm)",
    )
    br.add_argument("--heartbeat-timeout", type=SECONDS, default=2.0, help="s without a heartbeat → failsafe")
    br.add_argument("--setpoint-timeout", type=SECONDS, default=0.25, help="s without a setpoint → failsafe")
    br.add_argument("--setpoint-rate", type=RATE_HZ, default=50.0, help="Hz the attitude loop is updated at")
    br.set_defaults(func=cmd_bridge, uses_torch=False)

    ap = sub.add_parser("autopilot-sim", help="simulated FW-MAV autopilot (plant in the loop) on a MAVLink link")
    ap.add_argument(
        "--bridge", default=DEFAULT_BRIDGE, type=mavlink_url, help=f"pymavlink URL (default {DEFAULT_BRIDGE}: listen)"
    )
    _autopilot_args(ap)
    ap.add_argument("--tlog", type=output_file, default=None, help="write the session (both directions) as a tlog")
    ap.add_argument("--summary", type=output_file, default=None, help="write the summary JSON here")
    ap.set_defaults(func=cmd_autopilot, uses_torch=False)

    hil = sub.add_parser("hil", help="HIL fixtures: record a lockstep session, replay it through the bridge")
    hsub = hil.add_subparsers(dest="hil_command", required=True, metavar="ACTION")
    rec = hsub.add_parser("record", help="fly a scenario in lockstep and write a fixture folder")
    rec.add_argument("--model", type=Path, required=True, help="ONNX model or export folder the bridge runs")
    rec.add_argument("--out", type=Path, required=True, help="fixture folder (replaced atomically)")
    _autopilot_args(rec)
    rec.set_defaults(func=cmd_record, uses_torch=False)
    rep = hsub.add_parser("replay", help="replay a fixture through the bridge and compare with its golden outputs")
    rep.add_argument("fixture", type=Path)
    rep.add_argument(
        "--rate", default=None, type=replay_rate, help="1, 10, … × real time, or max (lockstep only; its default)"
    )
    rep.add_argument(
        "--lockstep",
        action="store_true",
        help="simulated clock, deterministic (default: real time over UDP on 127.0.0.1)",
    )
    rep.add_argument(
        "--inject",
        default=None,
        metavar="SPEC",
        type=inject_spec,
        help="faults: drop=P,jitter=MS,reorder=P,duplicate=P,corrupt=P,heartbeat-loss=T:D,blackout=T:D",
    )
    rep.add_argument("--seek", type=finite_float(0.0, unit="s"), default=0.0, help="start at this fixture time (s)")
    rep.add_argument("--duration", type=SECONDS, default=None, help="replay this many seconds")
    rep.add_argument("--types", default=None, help="comma list of message types to deliver (default all)")
    rep.add_argument("--model", type=Path, default=None, help="replay with this model instead of the fixture's")
    rep.add_argument("--seed", type=non_negative_int, default=0, help="seed of the fault injection")
    rep.add_argument("--summary", type=output_file, default=None, help="write the summary JSON here")
    rep.set_defaults(func=cmd_replay, uses_torch=False)


def _autopilot_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="hover", help="hover, step-roll, step-pitch, yaw-turn, gust")
    p.add_argument(
        "--mode", default="attitude", help="attitude (SET_ATTITUDE_TARGET) or wrench (FLAPINV_WRENCH_SETPOINT)"
    )
    p.add_argument(
        "--duration",
        type=finite_float(0.0, 600.0, low_open=True, unit="s"),
        default=None,
        help="seconds after the release (default: the scenario's)",
    )
    p.add_argument("--rate", type=RATE_HZ, default=50.0, help="setpoint rate, Hz (default 50)")
    p.add_argument("--vehicle", default="pair")
    p.add_argument("--seed", type=non_negative_int, default=0)
    p.add_argument(
        "--wing-spread",
        type=finite_float(0.0, 0.5),
        default=0.0,
        help="manufacturing spread of the plant's wings, share of each parameter (default 0)",
    )


def _autopilot_config(args: argparse.Namespace) -> AutopilotConfig:
    from flapinv.mavlink_bridge.hil.autopilot import AutopilotConfig

    return AutopilotConfig(
        scenario=args.scenario,
        mode=args.mode,
        vehicle=args.vehicle,
        duration=args.duration,
        setpoint_hz=args.rate,
        seed=args.seed,
        wing_spread=args.wing_spread,
    )


def _command() -> str:
    return "flapinv " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def cmd_bridge(args: argparse.Namespace) -> int:
    from flapinv.mavlink_bridge.assemble import build_bridge
    from flapinv.mavlink_bridge.core import BridgeConfig
    from flapinv.mavlink_bridge.link import BridgeLink

    cfg = BridgeConfig(
        heartbeat_timeout_s=args.heartbeat_timeout,
        setpoint_timeout_s=args.setpoint_timeout,
        setpoint_hz=args.setpoint_rate,
        inference=args.inference,
    )
    core = build_bridge(args.model, args.vehicle, cfg, args.characterization)
    # Ctrl-C (SIGINT) and SIGTERM stop the bridge cleanly, even when it was started with SIGINT
    # ignored (a background job of a non-interactive shell inherits SIG_IGN, and Python keeps it).
    previous = {sig: signal.signal(sig, signal.default_int_handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    link = BridgeLink(core, args.autopilot, busy_poll=args.busy_poll).start()
    backend = getattr(core.chain.policy, "model", None)
    print(
        f"bridge: {args.autopilot}, model {core.model_name} ({getattr(backend, 'backend_used', 'lookup table')}), "
        f"vehicle {args.vehicle}",
        flush=True,
    )
    t0 = time.monotonic()
    try:
        while args.duration is None or time.monotonic() - t0 < args.duration:
            time.sleep(min(1.0, args.duration or 1.0))
            with link.lock:  # the loop thread updates the counters
                line = status_line(core)
            print(line, flush=True)
            if link.endpoint.errors:
                raise link.endpoint.errors[0]
    except KeyboardInterrupt:
        pass
    finally:
        link.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def cmd_autopilot(args: argparse.Namespace) -> int:
    from flapinv.mavlink_bridge.hil.autopilot import AutopilotSim
    from flapinv.mavlink_bridge.hil.tlog import TlogWriter
    from flapinv.mavlink_bridge.link import AutopilotLink

    sim = AutopilotSim(_autopilot_config(args))
    tlog = TlogWriter(args.tlog) if args.tlog else None
    try:
        summary = AutopilotLink(sim, args.bridge, tlog).run()
    except BaseException:
        if tlog is not None:
            tlog.abort()
        raise
    if tlog is not None:
        tlog.close()
    text = json.dumps(summary, indent=2, sort_keys=True)
    if args.summary:
        write_text_atomic(args.summary, text + "\n")
    print(text)
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    from flapinv.mavlink_bridge.hil.record import record_fixture

    meta = record_fixture(args.out, args.model, _autopilot_config(args), command=_command())
    s = meta["autopilot_summary"]
    print(
        f"wrote {args.out}: {meta['records']} tlog records, {meta['outputs']} bridge outputs; "
        f"attitude RMS {s.get('attitude_rms_deg')} deg, deadline misses {s['counts'].get('deadline_misses', 0)}"
    )
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from flapinv.mavlink_bridge.hil.replay import ReplayOptions, replay

    rate = None if args.rate == "max" else args.rate
    if args.rate is None and not args.lockstep:
        rate = 1.0
    types = tuple(t.strip() for t in args.types.split(",") if t.strip()) if args.types else None
    opts = ReplayOptions(
        lockstep=args.lockstep,
        rate=rate,
        inject=args.inject,
        seek_s=args.seek,
        duration_s=args.duration,
        types=types,
        model=args.model,
        seed=args.seed,
    )
    summary = replay(args.fixture, opts)
    if args.summary:
        write_text_atomic(args.summary, json.dumps(summary, indent=2, sort_keys=True) + "\n")
    print(format_summary(summary))
    return 0 if summary["ok"] else 1


def format_rejects(stats: dict) -> str:
    """``rejected N`` and, if any, the count per reason (message.field: problem)."""
    reasons = ", ".join(f"{k} {v}" for k, v in stats["rejects"].items())
    return f"rejected {stats['rejected']}" + (f" ({reasons})" if reasons else "")


def status_line(core: Any) -> str:
    """One line of the running bridge's state and counters."""
    s = core.stats
    return (
        f"bridge: state {['waiting', 'active', 'failsafe'][core.state]}, setpoints {s.setpoints}, "
        f"commands {s.commands}, bad frames {s.bad_frames}, ignored {s.ignored}, "
        f"{format_rejects(s.as_dict())}, failsafes {s.failsafe_events}"
    )


def format_summary(s: dict) -> str:
    """The replay summary as a few readable lines."""
    b = s["bridge"]
    lat = s["latency_ms"]
    lines = [
        f"replay {s['fixture']} ({s['mode']}, rate {s['rate']}): {s['simulated_s']:.2f} s in {s['wall_s']:.2f} s "
        f"({s['x_real_time']:.1f}× real time)",
        f"  in {s['packets_in']} packets, out {s['outputs']} ({s['wing_commands']} wing commands, "
        f"{s['failsafe_commands']} failsafe)",
        f"  bridge: setpoints {b['setpoints']}, commands {b['commands']}, bad frames {b['bad_frames']} "
        f"(CRC {b['crc_errors']}), ignored {b['ignored']}, stale setpoints {b['stale_setpoints']}, "
        f"failsafe entries {b['failsafe_events']} at {[round(t / 1e6, 3) for t in b['failsafe_times_us']]} s, "
        f"recoveries {b['recoveries']} at {[round(t / 1e6, 3) for t in b['recovery_times_us']]} s",
        f"  bridge: {format_rejects(b)}",
        f"  latency setpoint → command p50 {lat.get('p50')} ms, p99 {lat.get('p99')} ms",
    ]
    if "missing_commands" in s:
        lines.append(f"  missing commands {s['missing_commands']}, deadline misses {s['deadline_misses']}")
    if s["injected"]:
        lines.append(f"  injected: {s['injected']}")
    if "golden" in s:
        g = s["golden"]
        lines.append(f"  golden: {g['compared']} outputs compared, {len(g['differences'])} differences")
        lines += [f"    {d}" for d in g["differences"]]
    else:
        lines.append("  golden: not compared (faults, type filter or seek)")
    lines.append("  OK" if s["ok"] else "  REGRESSION")
    return "\n".join(lines)
