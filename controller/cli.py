"""``flapinv simulate``: closed-loop runs of the controller chain against the physics plant;
``flapinv characterize``: the wing characterization file the bridge flies with.

One scenario and controller writes ``metrics.json``, ``wingbeats.csv``, ``timeseries.npz`` and
the plots into ``--out``; several (comma lists or ``all``) write one subfolder per run plus
``comparison.md``/``comparison.json`` with the command that made them. Bad input (unknown
scenario, controller or vehicle, a model whose force channels are not the vehicle's, a
non-finite duration) is a one-line :class:`FlapinvError` (exit 2).

``characterize`` sweeps the nominal wing of ``--vehicle`` through the plant physics over the
training amplitude range of ``--model`` (the bench-air defaults without one) and writes
``characterization.json`` (:mod:`flapinv.controller.characterization`) beside the model, or to
``--out``.
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path

from flapinv.atomic import write_text_atomic
from flapinv.cli.argtypes import finite_float, non_negative_int, output_dir, output_file, positive_int
from flapinv.controller.commands import BACKENDS
from flapinv.errors import FlapinvError

DEFAULT_OUT = Path("sim")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand to the ``flapinv`` parser."""
    p = sub.add_parser("simulate", help="fly the controller chain in closed loop against the physics plant")
    p.add_argument(
        "--scenario",
        default="hover",
        help="hover, step-roll, step-pitch, yaw-turn, gust; a comma list or 'all' (default hover)",
    )
    p.add_argument(
        "--controller",
        default=None,
        help="learned (the model's own answer), learned-calibrated (calibrated on the plant's sweep), "
        "qs-inversion, lookup; a comma list or 'all' (default: learned with --model, else lookup)",
    )
    p.add_argument(
        "--model",
        type=Path,
        default=None,
        help="run directory (flapinv train) or export folder / .onnx (flapinv-export)",
    )
    p.add_argument(
        "--backend",
        default="onnxruntime",
        choices=list(BACKENDS),
        help="for a run directory: onnxruntime (in-memory export, checked) or torch; for an fp32 export: "
        "onnxruntime, c (its exported C kernel) or auto (C for an MCU-sized model)",
    )
    p.add_argument("--vehicle", default="pair", help="pair (default) or quad")
    p.add_argument(
        "--duration",
        type=finite_float(0.0, 600.0, low_open=True, unit="s"),
        default=None,
        help="seconds (default: the scenario's)",
    )
    p.add_argument("--out", type=output_dir, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--seed", type=non_negative_int, default=0, help="draws the plant's wing spread (default 0)")
    p.add_argument(
        "--wing-spread", type=finite_float(0.0, 0.5), default=0.05, help="relative wing parameter spread (default 0.05)"
    )
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--threads", type=positive_int, default=1, help="torch intra-op threads (default 1)")
    p.add_argument(
        "--no-split-cycle",
        action="store_true",
        help="learned policy with a model trained on bench-air-split: fly symmetric strokes only "
        "(no split-cycle yaw channel)",
    )
    p.set_defaults(func=cmd_simulate)

    c = sub.add_parser(
        "characterize",
        help="sweep the vehicle's wing through the physics and write the characterization the bridge reads",
    )
    c.add_argument(
        "--model",
        type=Path,
        default=None,
        help="run directory, export folder or .onnx whose training ranges the sweep covers "
        "(default: the bench-air defaults, for the lookup-table bridge)",
    )
    c.add_argument("--vehicle", default="pair", help="pair (default) or quad")
    c.add_argument(
        "-o",
        "--out",
        type=output_file,
        default=None,
        help="output file (default: characterization.json beside the model; required without --model)",
    )
    c.set_defaults(func=cmd_characterize)


def _names(value: str, allowed: tuple[str, ...], what: str) -> list[str]:
    names = list(allowed) if value == "all" else [v.strip() for v in value.split(",") if v.strip()]
    for n in names:
        if n not in allowed:
            raise FlapinvError(f"unknown {what} {n!r}; choose one of {', '.join(allowed)} (or all)")
    if not names:
        raise FlapinvError(f"--{what}: give at least one of {', '.join(allowed)}")
    return names


def cmd_simulate(args: argparse.Namespace) -> int:
    from flapinv.controller.chain import CONTROLLERS, LEARNED
    from flapinv.controller.inverse import check_channels, open_model
    from flapinv.controller.sim.compare import comparison_markdown
    from flapinv.controller.sim.scenarios import SCENARIO_NAMES
    from flapinv.controller.sim.simulate import SimOptions, run, write_outputs
    from flapinv.controller.vehicle import FORCE_CHANNELS, FORCE_FS, FORCE_UNITS, VEHICLES

    scenarios = _names(args.scenario, SCENARIO_NAMES, "scenario")
    controllers = _names(args.controller or ("learned" if args.model else "lookup"), CONTROLLERS, "controller")
    if args.vehicle not in VEHICLES:
        raise FlapinvError(f"unknown vehicle {args.vehicle!r}; choose one of {', '.join(VEHICLES)}")
    if args.wing_spread >= 0.5:
        raise FlapinvError(f"--wing-spread {args.wing_spread}: must lie in [0, 0.5); give a smaller spread")
    if set(LEARNED) & set(controllers) and args.model is None:
        raise FlapinvError("the learned controller needs a model: pass --model RUN_DIR|EXPORT_DIR")
    import torch

    torch.set_num_threads(args.threads)
    model = None
    if args.model is not None:
        model = open_model(args.model, args.backend)
        check_channels(model.info, FORCE_CHANNELS, FORCE_UNITS, FORCE_FS)
        model.load()
    combos = [(s, c) for s in scenarios for c in controllers]
    results = []
    for scenario, controller in combos:
        opts = SimOptions(
            scenario=scenario,
            controller=controller,
            vehicle=args.vehicle,
            duration=args.duration,
            seed=args.seed,
            wing_spread=args.wing_spread,
            split_cycle=not args.no_split_cycle,
        )
        res = run(opts, model if controller in LEARNED else None)
        out = args.out if len(combos) == 1 else args.out / f"{scenario}-{controller}"
        write_outputs(res, out, plots=not args.no_plots)
        m = res.metrics
        print(
            f"{scenario:10s} {controller:18s} wrench error {m['wrench']['tracking_error']:.3f}  attitude RMS "
            f"{m['attitude']['angle_rms_deg']:.2f}°  alloc fallbacks {m['allocation']['fallbacks']}  "
            f"policy NaN fallbacks {m['policy']['nan_fallbacks']}  {m['speed']['x_real_time']:.1f}× real time "
            f"-> {out}"
        )
        results.append(m)
    if len(combos) > 1:
        command = "flapinv simulate " + _argv(args)
        note = (
            "" if model is None else f"Model: `{model.info.source}` ({model.info.kind}, backend {model.backend_used})."
        )
        write_text_atomic(args.out / "comparison.md", comparison_markdown(results, command, note))
        write_text_atomic(
            args.out / "comparison.json",
            json.dumps({"command": command, "runs": results}, indent=2, sort_keys=True) + "\n",
        )
        print(f"wrote {args.out / 'comparison.md'}")
    return 0


def cmd_characterize(args: argparse.Namespace) -> int:
    from flapinv.controller.chain import training_ranges
    from flapinv.controller.characterization import default_path, write_characterization
    from flapinv.controller.inverse import check_channels, open_model
    from flapinv.controller.sim.characterize import vehicle_characterization
    from flapinv.controller.vehicle import FORCE_CHANNELS, FORCE_FS, FORCE_UNITS, vehicle_by_name

    vehicle = vehicle_by_name(args.vehicle)
    if args.out is None and args.model is None:
        raise FlapinvError(
            "-o/--out: missing, and there is no --model folder to write characterization.json into; "
            "give the output file"
        )
    model = None
    if args.model is not None:
        model = open_model(args.model)
        check_channels(model.info, FORCE_CHANNELS, FORCE_UNITS, FORCE_FS)
    out = args.out if args.out is not None else default_path(args.model)
    wing = vehicle_characterization(vehicle, training_ranges(model))
    write_characterization(out, wing)
    lo, hi = wing.lift_range
    print(
        f"wrote {out}: {len(wing.amplitudes)} amplitudes, lift {lo * 1e3:.3f}–{hi * 1e3:.3f} mN per wing at "
        f"{wing.flap_hz:g} Hz, K={wing.bw_k:g} (vehicle {vehicle.name})"
    )
    return 0


def _argv(args: argparse.Namespace) -> str:
    parts = [f"--scenario {args.scenario}"]
    if args.controller:
        parts.append(f"--controller {args.controller}")
    if args.model:
        parts.append(f"--model {shlex.quote(str(args.model))}")
        parts.append(f"--backend {args.backend}")
        if args.no_split_cycle:
            parts.append("--no-split-cycle")
    parts += [
        f"--vehicle {args.vehicle}",
        f"--seed {args.seed}",
        f"--wing-spread {args.wing_spread:g}",
        f"--out {shlex.quote(str(args.out))}",
    ]
    if args.duration is not None:
        parts.append(f"--duration {args.duration:g}")
    return " ".join(parts)
