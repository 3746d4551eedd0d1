"""``flapinv firmware build|run EXPORT_DIR --target host|cortex-m4|cortex-m7``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flapinv.atomic import check_output_path, write_text_atomic
from flapinv.cli.argtypes import OneLineParser, finite_float, output_dir, output_file
from flapinv.errors import FlapinvError
from flapinv.firmware_sim.build import PATHS, S8_KERNELS, TARGETS, build_firmware
from flapinv.firmware_sim.report import BudgetItem, check_budget, firmware_report, format_report, memory_items

CONTROL_HZ = finite_float(1.0, 1_000_000.0, unit="Hz")


def _events(value: str) -> str | int:
    if value == "test":
        return value
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r}: give 'test' or a number of windows") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{value!r}: the number of windows must be positive")
    return n


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("export_dir", type=Path, metavar="EXPORT_DIR", help="OUT_DIR written by flapinv-export")
    p.add_argument("--target", required=True, help=f"one of {', '.join(TARGETS)}")
    p.add_argument("--path", default="int8", choices=PATHS, help="inference path compiled in (default int8)")
    p.add_argument(
        "--control-hz", type=CONTROL_HZ, default=None, help="control rate of the loop (default: budgets.toml, 50 Hz)"
    )
    p.add_argument(
        "--s8-kernel",
        default="auto",
        choices=S8_KERNELS,
        help="int8 kernel: auto (the DSP-optimized one on Cortex-M4F/M7, the reference on the host), "
        "fast or ref (default auto)",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``firmware build`` and ``firmware run`` to the flapinv command."""
    fw = subparsers.add_parser("firmware", help="build/run the exported C as firmware on host or emulated Cortex-M")
    sub = fw.add_subparsers(dest="firmware_command", required=True, metavar="ACTION")
    b = sub.add_parser("build", help="compile and link; print flash, RAM and worst-case stack against the budget")
    _common(b)
    b.add_argument(
        "-o",
        "--out",
        type=output_dir,
        default=None,
        help="build folder (default EXPORT_DIR-firmware/TARGET-PATH, beside the export)",
    )
    b.set_defaults(func=cmd_build, uses_torch=False)
    r = sub.add_parser("run", help="feed recorded test windows; report parity, instructions, ms, memory, misses")
    _common(r)
    r.add_argument("--events", type=_events, default="test", help="'test' (all test windows, default) or N windows")
    r.add_argument(
        "--timeout",
        type=finite_float(0.0, low_open=True, unit="s"),
        default=600.0,
        help="seconds each firmware run may take (default 600)",
    )
    r.add_argument("--json", type=output_file, default=None, help="also write the report as JSON here")
    r.add_argument(
        "--check-budget",
        action="store_true",
        help="exit 2 when the latency budget is exceeded (flash/RAM overflow always exits 2)",
    )
    r.set_defaults(func=cmd_run, uses_torch=False)


def cmd_build(args: argparse.Namespace) -> int:
    export = Path(args.export_dir)
    out = args.out or check_output_path(
        export.parent / f"{export.name}-firmware" / f"{args.target}-{args.path}", "dir", "-o (default)"
    )
    img = build_firmware(args.export_dir, args.target, out, args.path, args.control_hz, args.s8_kernel)
    print(f"built {img.path}" + (f" ({img.s8_kernel} int8 kernel)" if img.path_kind == "int8" else ""))
    if img.target != "host":
        s, st = img.sizes, img.stack
        print(
            f"  flash {s['flash']:,} B of {img.budget['flash_bytes']:,}  RAM {s['ram']:,} B of "
            f"{img.budget['ram_bytes']:,}  worst-case stack {st['worst_case_bytes']:,} B of {s['stack_reserved']:,}"
        )
        check_budget(img.target, memory_items(img))
        print("  memory budget: fits")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    rep = firmware_report(
        args.export_dir, args.target, args.path, args.events, args.control_hz, args.timeout, s8_kernel=args.s8_kernel
    )
    print(format_report(rep))
    if args.json:
        write_text_atomic(args.json, json.dumps(rep, indent=1, default=str) + "\n")
    failed = []
    if args.path == "int8" and not rep["parity_vs_host"]["bit_identical"]:
        failed.append("target vs host build not bit-identical")
    if "parity_vs_golden" in rep and not rep["parity_vs_golden"]["ok"]:
        failed.append(f"target vs golden model ({rep['parity_vs_golden']['expected']})")
    if failed:
        raise FlapinvError(f"firmware parity failed: {'; '.join(failed)}")
    if args.check_budget and not rep.get("fits_budget", True):
        over = [BudgetItem(it["name"], it["need"], it["limit"], it["unit"]) for it in rep["budget"]]
        check_budget(args.target, over)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Standalone entry (``python -m flapinv.firmware_sim.cli``) until the flapinv command hooks it in."""
    parser = OneLineParser(prog="flapinv")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FlapinvError as exc:
        print(f"flapinv: error: {exc}", file=sys.stderr)
        return exc.exit_code


if __name__ == "__main__":
    sys.exit(main())
