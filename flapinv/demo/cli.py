"""``flapinv demo [--out OUT] [--from STAGE] [--list]``: every stage, cached, then the report."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from flapinv.cli.argtypes import output_dir


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = sub.add_parser("demo", help="the whole toolchain end to end (cached stages) and one report")
    p.add_argument(
        "--out",
        type=output_dir,
        default=Path(os.environ.get("FLAPINV_OUT", "out")),
        help="output folder (default $FLAPINV_OUT or out)",
    )
    p.add_argument("--from", dest="start", default=None, metavar="STAGE", help="rerun from this stage on")
    p.add_argument(
        "--data",
        default=None,
        metavar="PATH",
        help="a recording (forces_clean.pt + kinematics_clean.pt folder, stacked .pt, Bayiz .mat or "
        ".npz) to train on instead of the simulated bench-air data",
    )
    p.add_argument("--list", action="store_true", help="list the stages and whether each is cached")
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    from flapinv.demo.pipeline import Paths, stages
    from flapinv.demo.stages import Runner, source_hash, stage_key

    paths = Paths(args.out.resolve())
    runner = Runner(stages(paths, args.data), paths.out)
    if args.list:
        code, previous = source_hash(), ""
        for st in runner.stages:
            key = stage_key(st, previous, code)
            print(f"{st.name:10s} {'cached' if runner.cached(st, key) else 'to run':7s} {st.description}")
            previous = key
        return 0
    t0 = time.perf_counter()
    runner.run(args.start)
    print(
        f"demo: all stages done in {time.perf_counter() - t0:.0f} s; report: {paths.report / 'index.md'} "
        f"and {paths.report / 'index.html'}"
    )
    return 0
