"""Training loop: seeded, resumable at epoch granularity, best-checkpoint keeping.

Determinism: the shuffling order of epoch ``e`` comes from a generator seeded with
``(seed, e)``, and the global torch RNG (dropout) is saved with every epoch's state, so a
run killed mid-epoch and resumed replays the interrupted epoch exactly and reaches the
same final weights as an uninterrupted run on the same machine and thread count.

Data parallel (:mod:`flapinv.train.distributed`): every rank draws the same order and takes its
rows of each batch; rank 0 writes the run directory. The learning rate is a pure function of the
step (no scheduler state), and the weight average (``ema_decay``) is saved with the resume state.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from flapinv.atomic import remove_stale_temp_files
from flapinv.data.dataset import Dataset
from flapinv.data.windowing import WindowedEvents
from flapinv.errors import FlapinvError
from flapinv.models.fast_gru import use_fast_recurrence
from flapinv.models.registry import build_model, count_parameters
from flapinv.train import run_dir as run_files
from flapinv.train.augment import SensorAugment
from flapinv.train.config import TrainConfig
from flapinv.train.distributed import SINGLE, World
from flapinv.train.prepare import Prepared, prepare

BatchHook = Callable[[int, int], None]
STATE_META = "trainer.json"
STATE_STEM = "state"
LEGACY_STATE = "state.safetensors"
_STATE_TENSORS = run_files.digest_name_pattern(STATE_STEM)
_STATE_TEMP = re.compile(r"\.(state\.[0-9a-f]{16}\.safetensors|trainer\.json)\.[a-z0-9_]{8}\.tmp")  # killed writes
_META_FIELDS: dict[str, Callable[[Any], bool]] = {
    "epoch": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
    "best_epoch": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
    "counter": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
    "finished": lambda v: isinstance(v, bool),
    "best_val": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    "ref_val": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
    "param_groups": lambda v: isinstance(v, list) and all(isinstance(g, dict) for g in v),
}


class TrainingDiverged(FlapinvError):
    """The training or validation loss became NaN or infinite."""


@dataclass
class TrainResult:
    """Outcome of :func:`train`."""

    run_dir: Path
    epochs_run: int
    best_epoch: int
    best_val_loss: float
    stopped_early: bool
    n_parameters: int


class AngleWeightedLoss(torch.nn.Module):
    """``base`` (an unreduced elementwise criterion) averaged with per-angle weights over the last
    axis, normalized by their mean (equal weights give the plain mean)."""

    def __init__(self, base: torch.nn.Module, weights: tuple[float, ...]) -> None:
        super().__init__()
        self.base = base
        self.weights = torch.tensor(weights, dtype=torch.float32)

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        w = self.weights
        return (self.base(pred, target) * w).mean() / w.mean()


def make_criterion(name: str, weights: tuple[float, ...] = (1.0, 1.0, 1.0)) -> torch.nn.Module:
    """The loss ``name``, per-angle weighted (φ, θ, ψ) unless every weight is 1 (the paper's loss)."""
    cls = {"L1Loss": torch.nn.L1Loss, "MSELoss": torch.nn.MSELoss, "HuberLoss": torch.nn.HuberLoss}[name]
    if all(w == 1.0 for w in weights):
        return cls()
    return AngleWeightedLoss(cls(reduction="none"), weights)


def angle_weights(cfg: TrainConfig) -> tuple[float, float, float]:
    """The loss weights of the stroke, elevation and pitch angles."""
    return (1.0, cfg.elevation_loss_weight, cfg.pitch_loss_weight)


def make_optimizer(cfg: TrainConfig, model: torch.nn.Module) -> torch.optim.Optimizer:
    cls = {"Adam": torch.optim.Adam, "AdamW": torch.optim.AdamW, "SGD": torch.optim.SGD}[cfg.optimizer_name]
    return cls(model.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)


def learning_rate(cfg: TrainConfig, step: int, steps_per_epoch: int) -> float:
    """The learning rate of optimizer step ``step`` (0-based): linear warm-up over
    ``warmup_epochs``, then constant or a cosine decay to zero at the end of ``n_epochs``."""
    warmup = cfg.warmup_epochs * steps_per_epoch
    if step < warmup:
        return cfg.learning_rate * (step + 1) / warmup
    if cfg.lr_schedule == "constant":
        return cfg.learning_rate
    total = cfg.n_epochs * steps_per_epoch
    progress = (step - warmup) / max(total - warmup, 1.0)
    return 0.5 * cfg.learning_rate * (1.0 + math.cos(math.pi * min(progress, 1.0)))


def make_average(cfg: TrainConfig, model: torch.nn.Module) -> torch.optim.swa_utils.AveragedModel | None:
    """The exponential moving average of the weights (``ema_decay`` > 0), else None."""
    if cfg.ema_decay <= 0:
        return None
    from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

    return AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(cfg.ema_decay), use_buffers=True)


def batch_slices(n_windows: int, batch_size: int, world: World) -> list[slice]:
    """The batches of an epoch of ``n_windows``; a last batch smaller than the world joins the one before."""
    starts = list(range(0, n_windows, batch_size))
    if len(starts) > 1 and n_windows - starts[-1] < world.size:
        starts.pop()
    ends = starts[1:] + [n_windows]
    return [slice(a, b) for a, b in zip(starts, ends, strict=True)]


def regularization(cfg: TrainConfig, model: torch.nn.Module) -> torch.Tensor:
    """``regularization_factor`` × mean squared weight (``l2``), or zero (``none``)."""
    if cfg.regularizer == "none" or cfg.regularization_factor == 0.0:
        return torch.zeros(())
    params = [p for p in model.parameters() if p.requires_grad]
    total = sum((p.pow(2).sum() for p in params), torch.zeros(()))
    return cfg.regularization_factor * total / sum(p.numel() for p in params)


def build_for_config(cfg: TrainConfig, ds: Dataset) -> torch.nn.Module:
    """The configured model for this dataset's channel count and sampling rate."""
    return build_model(
        cfg.model_name,
        cfg.model_args,
        n_features=ds.n_force_channels,
        feature_win=cfg.feature_win,
        target_win=cfg.target_win,
        fs=ds.fs,
    )


TRAINING_BYTES_PER_PARAMETER = 16
"""float32 weights, gradients and the optimizer's two moments (Adam's; SGD needs fewer)."""


def check_model_fits(cfg: TrainConfig, ds: Dataset) -> None:
    """Refuse, before anything is allocated, a model whose weights, gradients and optimizer state
    alone exceed this machine's memory (the model is built on torch's ``meta`` device to count)."""
    with torch.device("meta"):
        n = count_parameters(build_for_config(cfg, ds), trainable_only=False)
    need = n * TRAINING_BYTES_PER_PARAMETER
    have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > have:
        raise FlapinvError(
            f"config model_args: the {cfg.model_name} model would have {n:,} parameters, "
            f"{need / 2**30:,.1f} GiB for weights, gradients and optimizer state, more than this machine's "
            f"{have / 2**30:.1f} GiB; make the model_args sizes (hidden, embedding) or feature_win (the ASL's "
            "bins) smaller"
        )


def evaluate_loss(
    model: torch.nn.Module, windows: WindowedEvents, criterion: torch.nn.Module, batch_size: int, world: World = SINGLE
) -> float:
    """Mean criterion over all windows (weighted by batch size); each rank scores its share."""
    model.eval()
    total, count = 0.0, 0
    share = world.rows(len(windows))
    with torch.inference_mode():
        for start in range(share.start, share.stop, batch_size):
            idx = np.arange(start, min(start + batch_size, share.stop))
            x, y = windows.gather(idx)
            pred = model(torch.from_numpy(x))
            total += float(criterion(pred, torch.from_numpy(y))) * len(idx)
            count += len(idx)
    total, count_all = world.sum([total, float(count)])
    return total / max(count_all, 1.0)


def _epoch_generator(seed: int, epoch: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed * 100_003 + epoch)


def _save_state(
    run: Path,
    model: torch.nn.Module,
    opt: torch.optim.Optimizer,
    meta: dict[str, Any],
    average: torch.nn.Module | None = None,
) -> None:
    """Resume state after a finished epoch: weights, optimizer tensors, RNG, counters.

    The tensors go to a new file named by their sha256; then ``trainer.json`` (written
    atomically) names that file and its digest. That rename is the single commit point: a
    crash anywhere before it leaves the previous pair intact. Files it no longer names go last.
    """
    state_dir = run / run_files.STATE
    opt_state = opt.state_dict()
    tensors = {f"model.{k}": v for k, v in model.state_dict().items()}
    for pid, pstate in opt_state["state"].items():
        for name, value in pstate.items():
            tensors[f"optim.{pid}.{name}"] = torch.as_tensor(value)
    tensors["rng.torch"] = torch.get_rng_state()
    if average is not None:
        tensors.update({f"average.{k}": v for k, v in average.state_dict().items()})
    state_dir.mkdir(parents=True, exist_ok=True)
    name, digest = run_files.save_tensors_by_digest(state_dir, STATE_STEM, tensors)
    meta = dict(meta, param_groups=opt_state["param_groups"], tensors=name, tensors_sha256=digest)
    run_files.write_json(state_dir / STATE_META, meta)
    for path in state_dir.iterdir():
        if path.name != name and (
            _STATE_TENSORS.fullmatch(path.name) or _STATE_TEMP.fullmatch(path.name) or path.name == LEGACY_STATE
        ):
            path.unlink(missing_ok=True)


def _load_state(
    run: Path, model: torch.nn.Module, opt: torch.optim.Optimizer, average: torch.nn.Module | None = None
) -> dict[str, Any]:
    """Restore what :func:`_save_state` wrote; a damaged or mismatched pair is a one-line error."""
    state_dir = run / run_files.STATE
    meta_path = state_dir / STATE_META
    fix = f"delete {state_dir} to restart this run from epoch 1, or train into a new --out"
    meta = run_files.read_json(meta_path, "resume state")
    if not isinstance(meta, dict):
        raise FlapinvError(f"{meta_path}: resume state must be a JSON object; {fix}")
    for key, ok in _META_FIELDS.items():
        if key not in meta or not ok(meta[key]):
            raise FlapinvError(f"{meta_path}: resume state field '{key}' is missing or invalid; {fix}")
    if "tensors" in meta:
        name, digest = meta.pop("tensors"), meta.pop("tensors_sha256", None)
        if not (
            isinstance(name, str)
            and _STATE_TENSORS.fullmatch(name)
            and isinstance(digest, str)
            and re.fullmatch(r"[0-9a-f]{64}", digest)
        ):
            raise FlapinvError(f"{meta_path}: resume state names no valid tensors file; {fix}")
        tensors = run_files.load_tensors_checked(state_dir / name, digest, "resume state", fix)
    else:
        tensors = run_files.load_tensors(state_dir / LEGACY_STATE, "resume state")
    opt_state: dict[str, Any] = {"state": {}, "param_groups": meta["param_groups"]}
    try:
        model.load_state_dict({k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")})
        for key, value in tensors.items():
            if key.startswith("optim."):
                _, pid, pname = key.split(".", 2)
                opt_state["state"].setdefault(int(pid), {})[pname] = value
        opt.load_state_dict(opt_state)
        if average is not None:
            average.load_state_dict({k[len("average.") :]: v for k, v in tensors.items() if k.startswith("average.")})
        torch.set_rng_state(tensors["rng.torch"])
    except (KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise FlapinvError(
            f"{state_dir}: resume state does not fit the configured model "
            f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); {fix}"
        ) from None
    return meta


def _diverged(run: Path, epoch: int, where: str, value: float, cfg: TrainConfig, meta: dict[str, Any]) -> str:
    kept = f"{run / run_files.STATE} keeps epoch {meta['epoch']}" if meta["epoch"] else "no epoch finished"
    return (
        f"{run}: training diverged in epoch {epoch}: {where} loss is {value}; lower learning_rate "
        f"(now {cfg.learning_rate:g}) or regularization_factor and train into a new --out ({kept})"
    )


def same_config(saved: Any, cfg: TrainConfig) -> bool:
    """Whether a run's saved ``config.json`` is ``cfg`` (keys added since it was written take their
    defaults, which reproduce what the run did)."""
    if not isinstance(saved, dict):
        return False
    filled = {**TrainConfig().to_dict(), **saved}
    return bool(filled == json.loads(json.dumps(cfg.to_dict())))


def _rank_seed(seed: int, rank: int, epoch: int) -> int:
    """Dropout seed of a rank other than 0 for one epoch (rank 0 keeps the saved global RNG)."""
    return (seed * 1_000_003 + rank * 10_007 + epoch) % 2**63


def train(
    cfg: TrainConfig,
    ds: Dataset,
    run: Path,
    resume: bool = False,
    progress: bool = True,
    on_batch: BatchHook | None = None,
    world: World = SINGLE,
) -> TrainResult:
    """Train ``cfg`` on ``ds`` into run directory ``run``; ``resume`` continues a killed run.

    ``on_batch(epoch, batch)`` is called before every optimizer step (tests use it to
    simulate a crash mid-epoch). ``world`` is this process's place in a data-parallel group.
    """
    run = Path(run)
    cfg.validate()
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % 2**32)
    prep: Prepared = prepare(cfg, ds)
    train_w = prep.windows(cfg, "train", 1)
    per_epoch = math.ceil(len(train_w) / cfg.stride)
    val_w = prep.windows(cfg, "val", cfg.stride)
    if len(train_w) == 0 or len(val_w) == 0:
        raise FlapinvError(
            f"config: no {'training' if len(train_w) == 0 else 'validation'} windows with feature_win="
            f"{cfg.feature_win}, target_win={cfg.target_win}; lower the windows or raise val_percent"
        )
    check_model_fits(cfg, ds)
    augment = SensorAugment(
        cfg.augment_offset,
        cfg.augment_ramp,
        prep.features_normalizer,
        cfg.feature_win,
        cfg.reverse_input,
        cfg.seed,
        noise=cfg.augment_noise,
        gain=cfg.augment_gain,
    )
    model = build_for_config(cfg, ds)
    use_fast_recurrence(model, cfg.recurrence == "fast")
    opt = make_optimizer(cfg, model)
    average = make_average(cfg, model)
    criterion = make_criterion(cfg.criterion_name, angle_weights(cfg))
    n_params = count_parameters(model)
    net: torch.nn.Module = model
    if world.size > 1:
        net = torch.nn.parallel.DistributedDataParallel(model)

    fingerprint = run_files.dataset_fingerprint(ds)
    data_info = {
        "name": ds.name,
        "fingerprint": fingerprint,
        "fs": ds.fs,
        "force_channels": ds.force_channels,
        "force_units": ds.force_units,
        "kinematic_channels": ds.kinematic_channels,
        "provenance": ds.provenance,
        "split": {"train": prep.split.train, "val": prep.split.val, "test": prep.split.test},
        "n_windows": {"train": len(train_w), "train_per_epoch": per_epoch, "val": len(val_w)},
    }
    meta: dict[str, Any] = {
        "epoch": 0,
        "best_val": math.inf,
        "best_epoch": 0,
        "ref_val": math.inf,
        "counter": 0,
        "finished": False,
    }
    history: list[dict[str, Any]] = []
    if world.leader:
        for folder in (run, run / run_files.STATE, run / "eval"):  # what writes killed mid-way left behind
            remove_stale_temp_files(folder)
    if resume and (run / run_files.STATE / STATE_META).exists():
        if not same_config(run_files.read_json(run / run_files.CONFIG, "config"), cfg):
            raise FlapinvError(
                f"{run / run_files.CONFIG}: --resume with a different config; use the same config or a new --out"
            )
        saved_data = run_files.read_json(run / run_files.DATA, "data record")
        if saved_data["fingerprint"] != fingerprint:
            raise FlapinvError(
                f"{run / run_files.DATA}: --resume on different data (fingerprint mismatch); use the original dataset"
            )
        meta = _load_state(run, model, opt, average)
        history = run_files.read_metrics(run)[: meta["epoch"]]
    else:
        if (run / run_files.WEIGHTS).exists() and not resume:
            raise FlapinvError(f"{run}: already holds a trained model; pass --resume or choose a new --out")
        world.barrier()  # every rank has looked before rank 0 writes
        if world.leader:
            run_files.write_json(run / run_files.CONFIG, cfg.to_dict())
            run_files.write_json(run / run_files.DATA, data_info)
            run_files.write_json(
                run / run_files.NORMALIZERS,
                {
                    "features": prep.features_normalizer.to_json(),
                    "targets": prep.targets_normalizer.to_json(),
                },
            )

    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(run / "tb")) if world.leader else None
    show = progress and world.leader
    stopped_early = False
    batches = batch_slices(per_epoch, cfg.batch_size, world)
    n_batches = len(batches)
    scored = model if average is None else average.module
    try:
        for epoch in range(meta["epoch"] + 1, cfg.n_epochs + 1):
            if meta["finished"]:
                break
            if world.rank > 0:
                torch.manual_seed(_rank_seed(cfg.seed, world.rank, epoch))
            model.train()
            order = torch.randperm(len(train_w), generator=_epoch_generator(cfg.seed, epoch)).numpy()[:per_epoch]
            t0 = time.perf_counter()
            running = 0.0
            bar = tqdm(
                range(n_batches), desc=f"epoch {epoch}/{cfg.n_epochs}", disable=not show, leave=False, unit="batch"
            )
            for b in bar:
                idx = np.sort(order[batches[b]])
                rows = world.rows(len(idx))
                x, y = train_w.gather(idx[rows])
                if augment.active:
                    x = augment(x, epoch, b, rows=rows, batch_len=len(idx))
                for group in opt.param_groups:
                    group["lr"] = learning_rate(cfg, (epoch - 1) * n_batches + b, n_batches)
                pred = net(torch.from_numpy(x))
                fit = criterion(pred, torch.from_numpy(y))
                share = (rows.stop - rows.start) / len(idx)
                penalty = regularization(cfg, model)
                loss = fit * (share * world.size) + penalty
                batch_loss = world.sum([float(fit.detach()) * share])[0] + float(penalty.detach())
                if not math.isfinite(batch_loss):
                    bar.close()
                    raise TrainingDiverged(
                        _diverged(run, epoch, f"batch {b + 1}/{n_batches} training", batch_loss, cfg, meta)
                    )
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if on_batch is not None:
                    on_batch(epoch, b)
                if cfg.grad_clip_norm > 0:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip_norm)
                opt.step()
                if average is not None:
                    average.update_parameters(model)
                running += batch_loss * len(idx)
                bar.set_postfix(loss=f"{batch_loss:.4f}")
            bar.close()
            train_seconds = time.perf_counter() - t0
            train_loss = running / per_epoch
            val_loss = evaluate_loss(scored, val_w, criterion, cfg.batch_size, world)
            if not math.isfinite(val_loss):
                raise TrainingDiverged(_diverged(run, epoch, "validation", val_loss, cfg, meta))
            seconds = time.perf_counter() - t0
            improved = val_loss < meta["best_val"]
            if improved:
                meta["best_val"], meta["best_epoch"] = val_loss, epoch
                if world.leader:
                    run_files.save_tensors(run / run_files.WEIGHTS, scored.state_dict(), metadata={"epoch": str(epoch)})
            if val_loss < meta["ref_val"] - cfg.patience_tolerance:
                meta["ref_val"], meta["counter"] = val_loss, 0
            else:
                meta["counter"] += 1
            meta["epoch"] = epoch
            if meta["counter"] >= cfg.patience:
                meta["finished"] = stopped_early = True
            history.append(
                {
                    "epoch": epoch,
                    "train_loss": train_loss,
                    "val_loss": val_loss,
                    "best": improved,
                    "seconds": seconds,
                    "windows_per_s": per_epoch / seconds,
                    "train_windows_per_s": per_epoch / train_seconds,
                }
            )
            if writer is not None:
                run_files.write_metrics(run, history)
                writer.add_scalar("Loss/Train", train_loss, epoch)
                writer.add_scalar("Loss/Val", val_loss, epoch)
                _save_state(run, model, opt, meta, average)
            world.barrier()
            if show:
                tqdm.write(
                    f"epoch {epoch:3d}  train {train_loss:.5f}  val {val_loss:.5f}"
                    f"{'  *best*' if improved else ''}  ({seconds:.1f} s)"
                )
        meta["finished"] = True
        if writer is not None:
            _save_state(run, model, opt, meta, average)
            hparams = {k: v for k, v in cfg.to_dict().items() if isinstance(v, (int, float, str, bool))}
            hparams.update(
                {f"model.{k}": v for k, v in cfg.model_args.items() if isinstance(v, (int, float, str, bool))}
            )
            hparams["params"] = n_params
            writer.add_hparams(hparams, {"hparam/best_val_loss": meta["best_val"]}, run_name="hparams")
        world.barrier()
    finally:
        if writer is not None:
            writer.close()
    return TrainResult(run, meta["epoch"], meta["best_epoch"], meta["best_val"], stopped_early, n_params)
