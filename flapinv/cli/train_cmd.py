"""``flapinv train`` and ``flapinv evaluate``: config → run directory → results."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from flapinv.atomic import check_output_path, write_text_atomic
from flapinv.cli.argtypes import output_dir, positive_int
from flapinv.data.sources import open_dataset
from flapinv.train import run_dir as run_files

if TYPE_CHECKING:
    from flapinv.train import distributed
    from flapinv.train.trainer import TrainResult

# The trainer, the evaluation and torch.distributed are imported by the commands that use them, so
# that building the parser (every ``flapinv`` verb, ``--help``) does not load torch.


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``train`` and ``evaluate``."""
    tr = sub.add_parser("train", help="train a model from a TOML config into a run directory")
    tr.add_argument("config", type=Path)
    tr.add_argument("--preset", default=None, help="apply [presets.<name>] of the config (e.g. quick)")
    tr.add_argument("--data", default=None, help="dataset file/folder or default name (overrides config)")
    tr.add_argument("--out", type=output_dir, default=None, help="run directory (default runs/<config>[-<preset>])")
    tr.add_argument("--resume", action="store_true", help="continue a killed run from its last epoch")
    tr.add_argument(
        "--control",
        action="store_true",
        help="train the config's under-trained control instead (1 epoch on 1/256 of the windows, same "
        "seed): what a closed-loop benchmark must tell apart from the trained model",
    )
    tr.add_argument("--no-progress", action="store_true")
    tr.add_argument(
        "--nproc",
        type=positive_int,
        default=1,
        help="data-parallel training processes on this machine (torch.distributed, gloo), each "
        "with --threads threads; a command started by torchrun joins its group instead",
    )
    tr.set_defaults(func=cmd_train)

    ev = sub.add_parser("evaluate", help="per-event test MAE, latency and figures of a run directory")
    ev.add_argument("run_dir", type=Path)
    ev.add_argument("--split", default="test", choices=["train", "val", "test"])
    ev.add_argument("--data", default=None, help="dataset (default: the one the run was trained on)")
    ev.add_argument("--stride", type=positive_int, default=None, help="window stride (default: config eval_stride)")
    ev.add_argument(
        "--common-with",
        type=Path,
        nargs="+",
        default=[],
        metavar="RUN_DIR",
        help="score only the target instants at which these runs have a window too (compare runs "
        "with different feature_win or intersect at the same instants); results go to "
        "eval/<split>-common.*",
    )
    ev.add_argument(
        "--round-trip",
        action="store_true",
        help="also play the predicted kinematics back through the simulator's physics and report the "
        "wingbeat-mean lift, force and moment errors (simulated bench-air data)",
    )
    ev.set_defaults(func=cmd_evaluate)


def cmd_train(args: argparse.Namespace) -> int:
    from flapinv.train import distributed
    from flapinv.train.config import load_config
    from flapinv.train.malloc import keep_freed_memory
    from flapinv.train.trainer import train

    cfg = load_config(args.config, preset=args.preset)
    if args.data is not None:
        cfg.dataset = args.data
    if args.control:
        from flapinv.train.control import control_config

        cfg = control_config(cfg)
    stem = args.config.stem + (f"-{args.preset}" if args.preset else "") + ("-control" if args.control else "")
    out = args.out or check_output_path(Path("runs") / stem, "dir", "--out (default)")
    ds = open_dataset(cfg.dataset, seed=cfg.data_seed, progress=not args.no_progress)
    world = distributed.from_environment()
    if args.nproc == 1 or world is not None:
        keep_freed_memory()  # this process trains (the --nproc workers get the same from their environment)
    if world is not None:  # started by torchrun: this process is one rank of its group
        res = train(cfg, ds, out, resume=args.resume, progress=not args.no_progress, world=world)
        if not world.leader:
            return 0
    elif args.nproc > 1:
        res = distributed.launch(
            args.nproc, distributed_train, cfg.to_dict(), out, args.resume, not args.no_progress, args.threads
        )
    else:
        res = train(cfg, ds, out, resume=args.resume, progress=not args.no_progress)
    print(
        f"trained {cfg.model_name} ({res.n_parameters:,} parameters) on {ds.name}: {res.epochs_run} epochs, "
        f"best val loss {res.best_val_loss:.5f} at epoch {res.best_epoch}"
        f"{' (early stop)' if res.stopped_early else ''} -> {out}"
    )
    return 0


def distributed_train(
    cfg_dict: dict[str, object], out: Path, resume: bool, progress: bool, threads: int
) -> TrainResult | dict[str, str]:
    """One worker of ``--nproc``: reopen the (cached) dataset and train as its rank."""
    from flapinv.train import distributed
    from flapinv.train.config import config_from_dict
    from flapinv.train.trainer import train

    def job(world: distributed.World) -> TrainResult:
        cfg = config_from_dict(dict(cfg_dict))
        ds = open_dataset(cfg.dataset, seed=cfg.data_seed, progress=False)
        return train(cfg, ds, out, resume=resume, progress=progress, world=world)

    return distributed.run_worker(job, threads)


def cmd_evaluate(args: argparse.Namespace) -> int:
    from flapinv.train.evaluate import evaluate_run, markdown_report, prediction_figure

    run = args.run_dir
    check_output_path(run / "eval", "dir", "evaluate: results folder")
    cfg = run_files.read_config(run)
    ds = open_dataset(args.data or cfg.dataset, seed=cfg.data_seed)
    res = evaluate_run(
        run, ds, split=args.split, stride=args.stride, common_with=args.common_with, round_trip=args.round_trip
    )
    out = run / "eval"
    name = args.split + ("-common" if args.common_with else "")
    run_files.write_json(out / f"{name}.json", res)
    report = markdown_report(res)
    write_text_atomic(out / f"{name}.md", report)
    fig = prediction_figure(run, ds, res, out / f"{name}_prediction.png")
    print(report)
    print(f"wrote {out / (name + '.json')}, {out / (name + '.md')}, {fig}")
    return 0
