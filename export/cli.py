"""``flapinv-export [--int8] RUN_DIR -o OUT_DIR``: a trained run → ONNX, C and a parity report."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from flapinv import __version__
from flapinv.cli.argtypes import OneLineParser, output_dir, positive_int
from flapinv.errors import FlapinvError
from flapinv.export.pipeline import DEFAULT_CALIBRATION, DEFAULT_METHOD, ExportOptions, export_run
from flapinv.export.quantize import CALIBRATION_METHODS


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="flapinv-export",
        description="Export a trained run directory to ONNX fp32 (and int8 with --int8), C arrays and a portable "
        "C99 kernel, with a parity report (report.md, report.json) and sha256 manifest.",
    )
    p.add_argument("--version", action="version", version=f"flapinv-export {__version__}")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="run directory written by 'flapinv train'")
    p.add_argument(
        "-o", "--out", type=output_dir, required=True, metavar="OUT_DIR", help="output folder (must not exist)"
    )
    p.add_argument("--int8", action="store_true", help="also export ONNX int8 (QDQ) and the C int8 path")
    p.add_argument("--force", action="store_true", help="replace OUT_DIR if it exists")
    p.add_argument(
        "--calibration",
        type=positive_int,
        default=None,
        metavar="N",
        help=f"training windows for int8 calibration (default {DEFAULT_CALIBRATION}; needs --int8)",
    )
    p.add_argument(
        "--calibration-method",
        default=None,
        choices=CALIBRATION_METHODS,
        help=f"activation range method (default {DEFAULT_METHOD}; needs --int8)",
    )
    p.add_argument(
        "--data",
        default=None,
        metavar="PATH",
        help="dataset file/name if not the one recorded in the run (must match its fingerprint)",
    )
    return p


def options_from_args(args: argparse.Namespace) -> ExportOptions:
    """Validated options; calibration flags without --int8 are an unsupported combination."""
    if not args.int8 and (args.calibration is not None or args.calibration_method is not None):
        raise FlapinvError("--calibration/--calibration-method only apply to the int8 export; add --int8")
    return ExportOptions(
        int8=args.int8,
        force=args.force,
        data=args.data,
        calibration=DEFAULT_CALIBRATION if args.calibration is None else args.calibration,
        calibration_method=args.calibration_method or DEFAULT_METHOD,
    )


def _summary(rep: dict, out: Path) -> str:
    lines = [f"exported {rep['model']['name']} -> {out}"]
    for key, row in rep["parity"].items():
        lines.append(
            f"  {key:20s} max|err| {row['max_abs_err']:.3g} rad   test median MAE {row['test_median_mae']:.6f} rad"
        )
    failed = [k for k, v in rep["checks"].items() if not v]
    lines.append("  checks: " + ("all pass" if not failed else "FAILED " + ", ".join(failed)))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Console-script entry point: one-line errors and exit code 2 on bad input (option errors
    included: returned, not raised, like every other error)."""
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    try:
        opts = options_from_args(args)
        rep = export_run(args.run_dir, args.out, opts)
    except FlapinvError as exc:
        print(f"flapinv-export: error: {exc}", file=sys.stderr)
        return exc.exit_code
    print(_summary(rep, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
