"""Time the simulator: build each default dataset and report the time per dataset and in total.

Reproduce with ``python benchmarks/bench_sim.py`` (add ``--repeats 3`` for a median of three).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np

from flapinv.sim import SIM_VERSION
from flapinv.sim.registry import DATASET_NAMES, build_dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1, help="builds per dataset (median reported)")
    parser.add_argument("--seed", type=int, default=3407)
    args = parser.parse_args()
    cpu = platform.processor() or platform.machine()
    print(f"flapinv.sim {SIM_VERSION} | numpy {np.__version__} | {cpu}")
    total = 0.0
    for name in DATASET_NAMES:
        times = []
        for _ in range(max(1, args.repeats)):
            start = time.perf_counter()
            ds = build_dataset(name, seed=args.seed)
            times.append(time.perf_counter() - start)
        median = statistics.median(times)
        total += median
        samples = int(ds.lengths.sum())
        print(
            f"{name:10s} {median:7.2f} s  ({len(ds)} events, {samples} samples, "
            f"runs: {', '.join(f'{t:.2f}' for t in times)})"
        )
    print(f"{'total':10s} {total:7.2f} s")
    print("reproduce: python benchmarks/bench_sim.py")


if __name__ == "__main__":
    main()
