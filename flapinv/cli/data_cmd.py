"""``flapinv data``: build the default datasets, summarize and plot any dataset file."""

from __future__ import annotations

import argparse
import shutil
import time

from flapinv.atomic import atomic_path
from flapinv.cli.argtypes import non_negative_int, output_dir, output_file, positive_int
from flapinv.data.npz_format import load_npz
from flapinv.data.plot import plot_event
from flapinv.data.sources import DEFAULT_SEED, ensure_built, open_dataset
from flapinv.data.summary import check_trainable, summarize
from flapinv.sim.registry import DATASET_NAMES


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``data`` command group."""
    data = sub.add_parser("data", help="build, inspect and plot datasets")
    dsub = data.add_subparsers(dest="data_command", required=True, metavar="ACTION")

    build = dsub.add_parser("build", help="simulate a default dataset (cached)")
    build.add_argument("name", choices=[*DATASET_NAMES, "all"])
    build.add_argument("--out", type=output_dir, default=None, help="also write DIR/<name>.npz")
    build.add_argument("--seed", type=non_negative_int, default=DEFAULT_SEED)
    build.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    build.set_defaults(func=cmd_build)

    info = dsub.add_parser("info", help="summarize a dataset (file or default name)")
    info.add_argument("path", help="a dataset file/folder, or bench-air / oil-bayiz")
    info.add_argument(
        "--feature-win",
        type=positive_int,
        default=None,
        help="also check that some event is long enough for this window (samples); exit 2 if none is",
    )
    info.set_defaults(func=cmd_info)

    plot = dsub.add_parser("plot", help="plot one event: forces above, angles below")
    plot.add_argument("path", help="a dataset file/folder, or bench-air / oil-bayiz")
    plot.add_argument("--event", type=non_negative_int, default=0)
    plot.add_argument("-o", "--output", type=output_file, required=True, help="PNG to write")
    plot.set_defaults(func=cmd_plot)


def cmd_build(args: argparse.Namespace) -> int:
    names = DATASET_NAMES if args.name == "all" else (args.name,)
    for name in names:
        start = time.perf_counter()
        path, built = ensure_built(name, seed=args.seed, progress=not args.no_progress)
        took = time.perf_counter() - start
        print(f"{'built' if built else 'cached'} {name} (seed {args.seed}) -> {path} [{took:.1f} s]")
        if args.out is not None:
            dest = args.out / f"{name}.npz"
            with atomic_path(dest, suffix=".npz") as tmp:
                shutil.copyfile(path, tmp)
            print(f"wrote {dest}")
        print(summarize(load_npz(path)))
        print()
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    ds = open_dataset(args.path)
    check_trainable(ds, args.path, args.feature_win)
    print(summarize(ds))
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    out = plot_event(open_dataset(args.path), args.event, args.output)
    print(f"wrote {out}")
    return 0
