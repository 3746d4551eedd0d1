"""``flapinv benchmark``, ``flapinv ablate`` and ``flapinv sweep``."""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from flapinv.cli.argtypes import OneLineParser, output_dir, output_file, positive_float, positive_int
from flapinv.errors import FlapinvError
from flapinv.resources import CONFIGS
from flapinv.studies.catalog import DATASETS, MODELS, variants

# The studies (and with them torch and matplotlib) are imported by the commands that run them.


def command_line() -> str:
    """The invoking command line, for the report."""
    return "flapinv " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _datasets(name: str, data: str | None) -> list[str]:
    if name == "all" and data is not None:
        raise FlapinvError("--data replaces one dataset; name it with --dataset (not all)")
    return list(DATASETS) if name == "all" else [name]


def storage_url(text: str) -> str:
    """``--storage``: an SQLAlchemy URL (``scheme://…``, taken as is) or an SQLite file whose
    place must be writable (checked before the study is opened)."""
    if "://" not in text:
        output_file(text)
    return text


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``benchmark``, ``ablate`` and ``sweep``."""
    bm = sub.add_parser("benchmark", help="train and compare every model on one split: table, JSON, figures")
    bm.add_argument(
        "--dataset", default="all", help="bench-air, oil-bayiz or all (default all); any name with --configs"
    )
    bm.add_argument("--preset", default="quick", help="config preset (quick or paper; paper = the configs as written)")
    bm.add_argument(
        "--models",
        nargs="+",
        default=list(MODELS),
        metavar="MODEL",
        help=f"models to compare (default: {' '.join(MODELS)})",
    )
    bm.add_argument(
        "--out",
        type=output_dir,
        default=Path("out/benchmark"),
        help="root of the run directories <out>/<dataset>-<preset>/<model> (default out/benchmark)",
    )
    bm.add_argument(
        "--results", type=output_dir, default=Path("benchmarks/results"), help="where tables and figures go"
    )
    bm.add_argument("--configs", type=Path, default=CONFIGS, help="folder of <dataset>-<model>.toml configs")
    bm.add_argument("--data", default=None, help="dataset file to use instead of the configs' dataset")
    bm.add_argument(
        "--scaling",
        type=positive_float,
        nargs="*",
        default=[],
        metavar="FACTOR",
        help="extra width factors of seq2seq-asl and transformer for the scaling figure (e.g. 0.5 2)",
    )
    bm.add_argument("--latency-repeats", type=positive_int, default=100)
    bm.add_argument(
        "--closed-loop",
        action="store_true",
        help="also score each model by the force round trip and fly it as the learned policy "
        "(pair hover and step-roll): extra table columns",
    )
    bm.add_argument(
        "--seeds",
        type=positive_int,
        default=None,
        metavar="N",
        help="train every model with N seeds (config seed + 0..N-1) and report mean ± spread and a "
        "paired test over seeds x events (<results>/<dataset>-<preset>-seeds.md/.json/.png)",
    )
    bm.add_argument(
        "--storage",
        type=storage_url,
        default=None,
        help="with --seeds: share the (model, seed) grid among workers through an Optuna study on "
        "this RDB storage (SQLAlchemy URL or SQLite file); run the same command on each worker",
    )
    bm.set_defaults(func=cmd_benchmark)

    ab = sub.add_parser("ablate", help="the paper's ASL ablations of the seq2seq-asl config: one table")
    ab.add_argument("--dataset", default="all", help="bench-air, oil-bayiz or all (default all)")
    ab.add_argument("--preset", default="quick")
    ab.add_argument(
        "--variants", nargs="+", default=None, metavar="NAME", help=f"subset of: {' '.join(v[0] for v in variants())}"
    )
    ab.add_argument(
        "--out",
        type=output_dir,
        default=Path("out/ablate"),
        help="root of the run directories <out>/<dataset>-<preset>/<variant> (default out/ablate)",
    )
    ab.add_argument("--results", type=output_dir, default=Path("benchmarks/results"))
    ab.add_argument("--configs", type=Path, default=CONFIGS)
    ab.add_argument("--data", default=None, help="dataset file to use instead of the config's dataset")
    ab.set_defaults(func=cmd_ablate)

    sw = sub.add_parser("sweep", help="Optuna hyperparameter search; many workers may share one study")
    sw.add_argument("config", type=Path, help="base TOML config; an optional [sweep] table narrows the space")
    sw.add_argument(
        "--trials", type=positive_int, required=True, help="total trials of the study (over all workers and runs)"
    )
    sw.add_argument(
        "--storage", type=storage_url, default=None, help="SQLAlchemy URL or SQLite file (default out/sweep/optuna.db)"
    )
    sw.add_argument("--study", default=None, help="study name (default: config name[-preset])")
    sw.add_argument("--preset", default=None)
    sw.add_argument("--data", default=None, help="dataset file or name (overrides the config)")
    sw.add_argument(
        "--out", type=output_dir, default=Path("out/sweep"), help="trial run directories and the best config"
    )
    sw.add_argument(
        "--target",
        default=None,
        choices=["cortex-m4", "cortex-m7"],
        help="firmware target of firmware_sim/budgets.toml: cost every config before training it",
    )
    sw.add_argument(
        "--latency-ms",
        type=positive_float,
        default=None,
        help="with --target: reject configs whose predicted int8 inference is slower; write the "
        "accuracy-latency front (<out>/<study>-front.md/.json/.png)",
    )
    sw.add_argument(
        "--common-with",
        type=Path,
        nargs="+",
        default=[],
        metavar="RUN_DIR",
        help="with --target: score trials at the test instants they share with these runs",
    )
    sw.add_argument("--grid", action="store_true", help="every combination of categorical [sweep] choices once")
    sw.set_defaults(func=cmd_sweep)


def cmd_benchmark(args: argparse.Namespace) -> int:
    from flapinv.studies.benchmark import run_benchmark

    if args.seeds is not None:
        return cmd_benchmark_seeds(args)
    if args.storage is not None:
        raise FlapinvError("--storage shares the grid of --seeds; add --seeds N")
    for dataset in _datasets(args.dataset, args.data):
        out = args.out / f"{dataset}-{args.preset}"
        report = run_benchmark(
            dataset,
            args.preset,
            args.models,
            out,
            args.results,
            config_dir=args.configs,
            data=args.data,
            scaling=args.scaling,
            latency_repeats=args.latency_repeats,
            command=command_line(),
            closed_loop=args.closed_loop,
        )
        print(
            f"wrote {args.results / (dataset + '-' + args.preset)}.md/.json and figures "
            f"({len(report['models'])} models, {report['test_events']} test events)"
        )
    return 0


def cmd_benchmark_seeds(args: argparse.Namespace) -> int:
    from flapinv.studies.seeds import run_seed_benchmark

    if args.closed_loop or args.scaling:
        raise FlapinvError("--seeds reports test MAE over seeds; run --closed-loop and --scaling without it")
    storage = args.storage
    if storage is not None and "://" not in storage:
        storage = f"sqlite:///{Path(storage).resolve()}"
    for dataset in _datasets(args.dataset, args.data):
        out = args.out / f"{dataset}-{args.preset}-seeds"
        report = run_seed_benchmark(
            dataset,
            args.preset,
            args.models,
            args.seeds,
            out,
            args.results,
            config_dir=args.configs,
            data=args.data,
            storage=storage,
            command=command_line(),
        )
        if report is None:
            print(f"{dataset}: this worker's jobs are done; the last worker writes the report")
        else:
            print(
                f"wrote {args.results / (dataset + '-' + args.preset)}-seeds.md/.json/.png "
                f"({len(report['models'])} models x {len(report['seeds'])} seeds)"
            )
    return 0


def cmd_ablate(args: argparse.Namespace) -> int:
    from flapinv.studies.ablate import run_ablations

    for dataset in _datasets(args.dataset, args.data):
        out = args.out / f"{dataset}-{args.preset}"
        run_ablations(
            dataset,
            args.preset,
            out,
            args.results,
            config_dir=args.configs,
            data=args.data,
            only=args.variants,
            command=command_line(),
        )
        print(f"wrote {args.results / (dataset + '-' + args.preset)}-ablations.md/.json")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from flapinv.studies.sweep import run_sweep

    summary = run_sweep(
        args.config,
        args.trials,
        storage=args.storage,
        study_name=args.study,
        preset=args.preset,
        data=args.data,
        out=args.out,
        target=args.target,
        latency_ms=args.latency_ms,
        common_with=args.common_with,
        grid=args.grid,
        command=command_line(),
    )
    print(f"study {summary['study']}: " + ", ".join(f"{v} {k}" for k, v in summary["trials"].items() if v))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point (``python -m flapinv.studies.cli``) with the same options as ``flapinv``."""
    import torch

    from flapinv.cli.main import run_cli

    parser = OneLineParser(prog="flapinv")
    parser.add_argument("--threads", type=positive_int, default=1)
    register(parser.add_subparsers(dest="command", required=True, metavar="COMMAND"))
    args = parser.parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    return run_cli(args)


if __name__ == "__main__":
    sys.exit(main())
