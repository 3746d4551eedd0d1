"""Data-parallel training over processes: ``torch.distributed`` (gloo on the CPU).

``flapinv train --nproc N`` starts N local workers through torch's elastic launcher (the engine
behind ``torchrun``); a command already started by ``torchrun`` (``WORLD_SIZE`` in the
environment) joins that process group instead, so the same trainer runs over several machines.

Every worker holds the whole model and draws the same seeded window order; each global batch is
cut into contiguous per-rank slices, and DistributedDataParallel averages the gradients. The loss
of a slice is scaled by its share of the batch, so the averaged gradient is the gradient of the
global batch mean: N processes at batch B follow one process at batch B up to float rounding
(and dropout masks, which are drawn per rank).
"""

from __future__ import annotations

import os
import socket
import uuid
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

from flapinv.errors import FlapinvError


@dataclass(frozen=True)
class World:
    """This process's rank in a group of ``size`` training processes (``size`` 1: no group)."""

    rank: int = 0
    size: int = 1

    @property
    def leader(self) -> bool:
        """Rank 0 writes the run directory and shows progress."""
        return self.rank == 0

    def rows(self, n: int) -> slice:
        """This rank's contiguous share of ``n`` rows (sizes differ by at most one)."""
        base, extra = divmod(n, self.size)
        start = self.rank * base + min(self.rank, extra)
        return slice(start, start + base + (1 if self.rank < extra else 0))

    def sum(self, values: list[float]) -> list[float]:
        """Element-wise sum of ``values`` over all ranks (float64)."""
        if self.size == 1:
            return values
        t = torch.tensor(values, dtype=torch.float64)
        dist.all_reduce(t)
        return [float(v) for v in t]

    def barrier(self) -> None:
        if self.size > 1:
            dist.barrier()


SINGLE = World()


def from_environment() -> World | None:
    """The world of a process started by ``torchrun`` or :func:`launch` (None outside one)."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1:
        return None
    # DDP warns once per run that a [1, H] parameter's gradient (the attention vector) has the other
    # of its two valid stride layouts; harmless (the gradient is copied into its bucket).
    warnings.filterwarnings("ignore", message="Grad strides do not match bucket view strides")
    if not dist.is_initialized():
        dist.init_process_group("gloo")
    return World(dist.get_rank(), dist.get_world_size())


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the rendezvous endpoint)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# glibc's malloc returns every freed block above its mmap threshold to the system, so each
# training step of the 512-step GRU at batch 512 faults ~0.5 M fresh pages back in (a fifth of the
# step's CPU time, benchmarks/bench_train.py). Workers keep freed memory instead (RSS stays at the
# step's peak). A single-process ``flapinv train`` does the same in itself (flapinv/train/malloc.py).
WORKER_MALLOC_ENV = {"MALLOC_MMAP_THRESHOLD_": str(1 << 30), "MALLOC_TRIM_THRESHOLD_": str(1 << 31)}


def launch(nproc: int, entry: Callable[..., Any], *args: Any) -> Any:
    """Run ``entry(*args)`` in ``nproc`` local worker processes; rank 0's return value.

    The workers start with :data:`WORKER_MALLOC_ENV` unless the caller's environment sets those
    variables. A worker that fails with a :class:`FlapinvError` returns ``{"error": message}`` (see
    :func:`run_worker`); that message is raised here as one line.
    """
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.launcher.api import LaunchConfig, elastic_launch

    config = LaunchConfig(
        min_nodes=1,
        max_nodes=1,
        nproc_per_node=nproc,
        run_id=uuid.uuid4().hex,
        rdzv_backend="c10d",
        rdzv_endpoint=f"127.0.0.1:{free_port()}",
        max_restarts=0,
        monitor_interval=0.1,
    )
    added = {k: v for k, v in WORKER_MALLOC_ENV.items() if k not in os.environ}
    os.environ.update(added)
    try:
        results = elastic_launch(config, entry)(*args)
    except ChildFailedError as exc:
        first = next(iter(exc.failures.values()))
        raise FlapinvError(
            f"training worker failed (exit code {first.exitcode}): "
            f"{str(first.message).splitlines()[0] if first.message else 'see its output above'}"
        ) from None
    finally:
        for key in added:
            del os.environ[key]
    for rank in sorted(results):
        if isinstance(results[rank], dict) and "error" in results[rank]:
            raise FlapinvError(results[rank]["error"])
    return results[0]


def run_worker(job: Callable[[World], Any], threads: int) -> Any:
    """Join the launched group, run ``job(world)`` with ``threads`` intra-op threads, leave the group."""
    torch.set_num_threads(threads)
    world = from_environment() or SINGLE
    try:
        return job(world)
    except FlapinvError as exc:
        return {"error": str(exc)}
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()
