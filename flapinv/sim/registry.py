"""The default datasets by name: build them, and describe everything that determines them."""

from __future__ import annotations

from typing import Any

from flapinv.data.dataset import Dataset
from flapinv.errors import FlapinvError
from flapinv.sim import SIM_VERSION, bench_air, oil_bayiz
from flapinv.sim import bayiz_kinematics as bk

DATASET_NAMES: tuple[str, ...] = ("bench-air", "oil-bayiz", "bench-air-control", "bench-air-split")


_BENCH_AIR_VARIANTS = {bench_air.CONTROL_NAME: bench_air.control_config, bench_air.SPLIT_NAME: bench_air.split_config}
"""The bench-air rigs besides the paper-faithful one, by dataset name."""


def _check(name: str) -> None:
    if name not in DATASET_NAMES:
        raise FlapinvError(f"unknown dataset {name!r}; choose one of {', '.join(DATASET_NAMES)}")


def build_dataset(name: str, seed: int = 3407, progress: bool = False) -> Dataset:
    """Simulate the default dataset ``name`` with ``seed`` (same seed → identical arrays).

    ``progress`` shows a tqdm bar on stderr over the integration chunks.
    """
    _check(name)
    if name == "bench-air":
        return bench_air.build(bench_air.BenchAirConfig(), seed=seed, progress=progress)
    if name in _BENCH_AIR_VARIANTS:
        return bench_air.build(_BENCH_AIR_VARIANTS[name](), seed=seed, progress=progress, name=name)
    return oil_bayiz.build(oil_bayiz.OilBayizConfig(), seed=seed, progress=progress)


def dataset_config(name: str) -> dict[str, Any]:
    """JSON-able description of everything besides the seed that determines dataset ``name``:
    the simulator version, the builder and its full default config (and the input file hash)."""
    _check(name)
    if name == "bench-air" or name in _BENCH_AIR_VARIANTS:
        cfg = bench_air.BenchAirConfig() if name == "bench-air" else _BENCH_AIR_VARIANTS[name]()
        return {
            "name": name,
            "simulator_version": SIM_VERSION,
            "builder": "flapinv.sim.bench_air",
            "config": bench_air.config_dict(cfg),
        }
    return {
        "name": name,
        "simulator_version": SIM_VERSION,
        "builder": "flapinv.sim.oil_bayiz",
        "config": oil_bayiz.config_dict(oil_bayiz.OilBayizConfig()),
        "kinematics_sha256": bk.SHA256,
    }
