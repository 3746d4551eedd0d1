"""Training throughput (windows/s) and batch-1 inference latency of the paper's configurations.

Part 1 runs the shipped configs' models on random windows of the right shape (the numbers do
not depend on the data values), in one process, after warm-up, with glibc's malloc thresholds
raised as ``flapinv train`` raises them; prints medians. At batch 64 and 512 it times training
steps (forward, L1 backward, Adam) with ``nn.GRU`` (``recurrence = "reference"``) and with
:mod:`flapinv.models.fast_gru` (``"fast"``, opt-in), interleaved step by step so that both see
the same machine load, and prints the ratio; and the encoder's GRU layer alone (forward and
backward), ``nn.GRU`` against :func:`~flapinv.models.fast_gru.gru_forward`.

Part 2 (``--trainer``) times the real trainer on bench-air: ``flapinv train`` of the paper
configuration at batch 64 and 512 for two short epochs (a fixed share of the training windows).
The baseline is the trainer before the fast recurrence: one process, one thread, ``recurrence =
"reference"``, glibc's malloc defaults (``FLAPINV_MALLOC=system``). Its other rows: two threads,
glibc malloc keeping freed memory (what ``--nproc`` workers get), ``--nproc 2`` data-parallel
processes of one thread each (all with ``nn.GRU``); then today's trainer (fast recurrence, malloc
kept in-process) with one process and with ``--nproc 2``. It prints the second epoch's training
windows/s (validation excluded) and the ratio to the baseline, all in this one invocation; with
``--trainer-repeats R`` every row runs R times, interleaved, and the medians are printed.

    python benchmarks/bench_train.py [--batches 3] [--repeats 100] [--threads 1] [--trainer]
        [--trainer-repeats 1]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch

from flapinv.models.fast_gru import gru_forward, use_fast_recurrence
from flapinv.models.registry import build_model, count_parameters
from flapinv.train.config import load_config
from flapinv.train.distributed import WORKER_MALLOC_ENV
from flapinv.train.evaluate import measure_latency
from flapinv.train.malloc import OPT_OUT, keep_freed_memory

ROOT = Path(__file__).resolve().parents[1]
CASES = (
    ("bench-air", "configs/bench-air-seq2seq-asl.toml", 4, 5000.0),
    ("oil-bayiz", "configs/oil-bayiz-seq2seq-asl.toml", 5, 25.0),
)


def alternating(steps: dict[str, Callable[[], None]], batches: int) -> dict[str, float]:
    """Median seconds of each of ``steps`` over ``batches`` calls, the steps taking turns (after one
    warm-up round) so that all of them see the same machine load."""
    times: dict[str, list[float]] = {name: [] for name in steps}
    for i in range(batches + 1):
        for name, step in steps.items():
            t0 = time.perf_counter()
            step()
            if i > 0:
                times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(v) for name, v in times.items()}


def throughput(model: torch.nn.Module, batch: int, h: int, f: int, batches: int) -> tuple[float, float]:
    """Median training windows/s (forward + L1 backward + Adam step) of the reference and the fast
    recurrence over ``batches`` batches each, the two alternating step by step."""
    opt = torch.optim.Adam(model.parameters())
    x = torch.randn(batch, h, f, generator=torch.Generator().manual_seed(0))
    model.train()

    def step(fast: bool) -> Callable[[], None]:
        def run() -> None:
            use_fast_recurrence(model, fast)
            loss = model(x).abs().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()

        return run

    sec = alternating({"reference": step(False), "fast": step(True)}, batches)
    use_fast_recurrence(model, False)
    return batch / sec["reference"], batch / sec["fast"]


def layer_ratio(gru: torch.nn.GRU, batch: int, h: int, batches: int) -> float:
    """Median time of the encoder's ``nn.GRU`` over that of :func:`gru_forward` (forward and
    backward of one window batch, the two alternating)."""
    x = torch.randn(batch, h, gru.input_size, generator=torch.Generator().manual_seed(1), requires_grad=True)
    sec = alternating(
        {"reference": lambda: gru(x)[0].sum().backward(), "fast": lambda: gru_forward(gru, x)[0].sum().backward()},
        batches,
    )
    return sec["reference"] / sec["fast"]


TRAINER_BATCHES = {64: 16, 512: 6}  # batches per timed epoch
# (label, processes, threads per process, glibc malloc keeps freed memory, recurrence)
TRAINER_MODES = (
    ("before: 1 process x 1 thread", 1, 1, False, "reference"),
    ("before: 1 process x 2 threads", 1, 2, False, "reference"),
    ("before: 1 x 1 thread, malloc env", 1, 1, True, "reference"),
    ("before: --nproc 2 x 1 thread", 2, 1, True, "reference"),
    ("fast GRU: 1 process x 1 thread", 1, 1, True, "fast"),
    ("fast GRU: --nproc 2 x 1 thread", 2, 1, True, "fast"),
)


def trainer_throughput(batch: int, nproc: int, threads: int, malloc_env: bool, recurrence: str, work: Path) -> float:
    """Training windows/s of the second epoch of ``flapinv train`` (paper config, bench-air)."""
    n_train = 145_732  # bench-air training windows at feature_win 512 (data.json of any run)
    stride = n_train // (TRAINER_BATCHES[batch] * batch)
    text = f'recurrence = "{recurrence}"\n' + (ROOT / "configs/bench-air-seq2seq-asl.toml").read_text(encoding="utf-8")
    for key, value in (("batch_size", batch), ("stride", stride), ("n_epochs", 2)):
        text = re.sub(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.M)
    config = work / f"b{batch}-n{nproc}-t{threads}-{recurrence}.toml"
    config.write_text(text, encoding="utf-8")
    run = work / f"{config.stem}-m{int(malloc_env)}"
    if run.exists():
        shutil.rmtree(run)
    env = {k: v for k, v in os.environ.items() if k not in WORKER_MALLOC_ENV and k != OPT_OUT}
    if malloc_env:
        env.update(WORKER_MALLOC_ENV)
    else:
        env[OPT_OUT] = "system"  # the single-process trainer would keep freed memory itself
    subprocess.run(
        [
            str(Path(sys.executable).parent / "flapinv"),
            "--threads",
            str(threads),
            "train",
            str(config),
            "--out",
            str(run),
            "--no-progress",
            "--nproc",
            str(nproc),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
        env=env,
    )
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return float(rows[-1]["train_windows_per_s"])


def trainer_table(repeats: int) -> None:
    print(
        f"\ntrainer on bench-air, paper configuration ({TRAINER_BATCHES} batches per epoch), "
        f"training windows/s of epoch 2, median of {repeats} interleaved run(s):"
    )
    print(f"{'batch':>5} {'mode':<32} {'win/s':>8} {'ratio':>6}")
    with tempfile.TemporaryDirectory() as tmp:
        for batch in TRAINER_BATCHES:
            rates: dict[str, list[float]] = {mode[0]: [] for mode in TRAINER_MODES}
            for _ in range(repeats):
                for label, nproc, threads, malloc_env, recurrence in TRAINER_MODES:
                    rates[label].append(trainer_throughput(batch, nproc, threads, malloc_env, recurrence, Path(tmp)))
            base = statistics.median(rates[TRAINER_MODES[0][0]])
            for label, values in rates.items():
                rate = statistics.median(values)
                print(f"{batch:>5} {label:<32} {rate:>8.1f} {rate / base:>5.2f}x", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (flapinv's default is 1)")
    ap.add_argument("--trainer", action="store_true", help="also time the real trainer (part 2, a few minutes)")
    ap.add_argument("--trainer-repeats", type=int, default=1, help="interleaved runs of every trainer row")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    keep_freed_memory()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(
        f"{'dataset':<10} {'H':>4} {'params':>9} {'batch':>5} {'nn.GRU win/s':>13} {'fast win/s':>11} {'fast/ref':>9} "
        f"{'GRU layer alone':>16}"
    )
    latency = {}
    for name, cfg_path, f, fs in CASES:
        cfg = load_config(ROOT / cfg_path)
        model = build_model(cfg.model_name, cfg.model_args, f, cfg.feature_win, cfg.target_win, fs)
        for batch in TRAINER_BATCHES:
            rate, fast = throughput(model, batch, cfg.feature_win, f, args.batches)
            layer = layer_ratio(model.encoder, batch, cfg.feature_win, args.batches)
            print(
                f"{name:<10} {cfg.feature_win:>4} {count_parameters(model):>9,} {batch:>5} "
                f"{rate:>13.1f} {fast:>11.1f} {fast / rate:>8.2f}x {layer:>15.2f}x",
                flush=True,
            )
        model.eval()
        latency[name] = measure_latency(model, f, cfg.feature_win, repeats=args.repeats)
    for name, lat in latency.items():
        print(f"{name}: batch-1 inference p50 {lat['p50_ms']:.3f} ms, p99 {lat['p99_ms']:.3f} ms")
    if args.trainer:
        trainer_table(args.trainer_repeats)
    print(
        f"reproduce: python {Path(sys.argv[0]).as_posix()} --batches {args.batches} --repeats {args.repeats} "
        f"--threads {args.threads}{' --trainer' if args.trainer else ''}"
        f"{f' --trainer-repeats {args.trainer_repeats}' if args.trainer and args.trainer_repeats != 1 else ''}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
