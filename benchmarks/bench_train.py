"""Training throughput (windows/s) and batch-1 inference latency of the paper's configurations.

Runs the shipped configs' models on random windows of the right shape (the numbers do
not depend on the data values), in one process, after warm-up; prints medians.

    python benchmarks/bench_train.py [--batches 3] [--repeats 100] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

from flapinv.models.registry import build_model, count_parameters
from flapinv.train.config import load_config
from flapinv.train.evaluate import measure_latency

ROOT = Path(__file__).resolve().parents[1]
CASES = (("bench-air", "configs/bench-air-seq2seq-asl.toml", 4, 5000.0),
         ("oil-bayiz", "configs/oil-bayiz-seq2seq-asl.toml", 5, 25.0))


def throughput(model: torch.nn.Module, batch: int, h: int, f: int, batches: int) -> float:
    """Median training windows/s (forward + L1 backward + Adam step) over ``batches`` batches."""
    opt = torch.optim.Adam(model.parameters())
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(batch, h, f, generator=gen)
    rates = []
    model.train()
    for i in range(batches + 1):
        t0 = time.perf_counter()
        loss = model(x).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i > 0:
            rates.append(batch / (time.perf_counter() - t0))
    return statistics.median(rates)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=100)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (flapinv's default is 1)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(f"{'dataset':<10} {'H':>4} {'params':>9} {'batch':>5} {'train win/s':>12} "
          f"{'b1 p50 ms':>10} {'b1 p99 ms':>10}")
    for name, cfg_path, f, fs in CASES:
        cfg = load_config(ROOT / cfg_path)
        model = build_model(cfg.model_name, cfg.model_args, f, cfg.feature_win, cfg.target_win, fs)
        rate = throughput(model, cfg.batch_size, cfg.feature_win, f, args.batches)
        model.eval()
        lat = measure_latency(model, f, cfg.feature_win, repeats=args.repeats)
        print(f"{name:<10} {cfg.feature_win:>4} {count_parameters(model):>9,} {cfg.batch_size:>5} "
              f"{rate:>12.1f} {lat['p50_ms']:>10.3f} {lat['p99_ms']:>10.3f}")
    print(f"reproduce: python {Path(sys.argv[0]).as_posix()} --batches {args.batches} --repeats {args.repeats} "
          f"--threads {args.threads}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
