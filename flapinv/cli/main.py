"""The ``flapinv`` command: one entry point, one subcommand module per stage."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from flapinv import __version__
from flapinv.cli import data_cmd, train_cmd
from flapinv.cli.argtypes import OneLineParser, positive_int
from flapinv.controller import cli as controller_cli
from flapinv.demo import cli as demo_cli
from flapinv.errors import FlapinvError
from flapinv.firmware_sim import cli as firmware_cli
from flapinv.mavlink_bridge import cli as bridge_cli
from flapinv.studies import cli as studies_cli


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (each stage registers its own subcommands); argparse's errors
    are one line and exit 2, like every other user error."""
    parser = OneLineParser(
        prog="flapinv",
        description="Learned inverse-mapping control of flapping-wing MAVs: data, models, export.",
    )
    parser.add_argument("--version", action="version", version=f"flapinv {__version__}")
    parser.add_argument(
        "--threads",
        type=positive_int,
        default=1,
        help="torch intra-op threads (default 1: the small recurrent models gain little from more, "
        "and several processes sharing cores slow down sharply when each spins several threads)",
    )
    parser.set_defaults(uses_torch=True)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    data_cmd.register(sub)
    train_cmd.register(sub)
    studies_cli.register(sub)
    controller_cli.register(sub)
    firmware_cli.register(sub)
    bridge_cli.register(sub)
    demo_cli.register(sub)
    return parser


def run_cli(handler_args: argparse.Namespace) -> int:
    """Run a parsed command; user errors become one line on stderr and exit code 2."""
    try:
        return int(handler_args.func(handler_args) or 0)
    except FlapinvError as exc:
        print(f"flapinv: error: {exc}", file=sys.stderr)
        return exc.exit_code


def main(argv: Sequence[str] | None = None) -> int:
    """Console-script entry point."""
    args = build_parser().parse_args(argv)
    if args.uses_torch:  # the MAVLink and firmware verbs run ONNX or C: they do not pay torch's import
        import torch

        torch.set_num_threads(args.threads)
    return run_cli(args)


if __name__ == "__main__":
    sys.exit(main())
