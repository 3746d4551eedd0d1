"""Evaluation of a run directory: the paper's per-event MAE, latency and a prediction figure.

Per-event MAE (the paper's metric) = mean absolute error in radians over every window and
target step of one event, averaged over the three angles; also reported per angle. Events
are then summarized by mean and median. Predictions and truth are both mapped back to
radians before comparing (the official code inverse-transformed only the predictions).
The *training-mean baseline* predicts each angle's mean over the training events.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NotRequired, TypedDict

import numpy as np
import torch

from flapinv.data.dataset import KINEMATIC_CHANNELS, Dataset
from flapinv.data.plot import plot_event
from flapinv.data.windowing import WindowedEvents, min_event_length
from flapinv.errors import FlapinvError
from flapinv.models.registry import count_parameters
from flapinv.train import round_trip as rt
from flapinv.train import run_dir as run_files
from flapinv.train.config import TrainConfig
from flapinv.train.open_run import LoadedRun, open_run


@dataclass(frozen=True)
class Instants:
    """Target instants τ kept in an evaluation: ``past`` samples before τ and ``future`` from τ on.

    A run with ``feature_win`` H and ``intersect`` I has a window for τ exactly when
    τ ≥ I − 1 and τ + (H − I + 1) ≤ the event length.
    """

    past: int
    future: int

    @classmethod
    def of(cls, cfg: TrainConfig) -> Instants:
        return cls(max(cfg.intersect - 1, 0), cfg.feature_win - cfg.intersect + 1)


class EventScore(TypedDict):
    """One row of :func:`evaluate_run`'s ``per_event`` (MAEs in rad)."""

    event: int
    windows: int
    mae: float
    mae_per_angle: dict[str, float]
    baseline_mae: float
    round_trip: NotRequired[dict[str, float]]  # only with ``round_trip`` and a whole wingbeat


def common_instants(cfg: TrainConfig, stride: int, others: Sequence[Path]) -> Instants:
    """The instants where this run and every run in ``others`` have a window, on one grid."""
    mine = Instants.of(cfg)
    past, future = mine.past, mine.future
    for other in others:
        ocfg = run_files.read_config(Path(other))
        if (ocfg.intersect - cfg.intersect) % stride:
            raise FlapinvError(
                f"--common-with {other}: its intersect {ocfg.intersect} and this run's "
                f"{cfg.intersect} put the target instants on different grids at stride {stride}; "
                "use a stride that divides their difference"
            )
        theirs = Instants.of(ocfg)
        past, future = max(past, theirs.past), max(future, theirs.future)
    return Instants(past, future)


def predict_event(
    loaded: LoadedRun, ds: Dataset, index: int, stride: int, batch_size: int = 1024, instants: Instants | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predicted and true angles (rad) for every window of event ``index``.

    Returns ``(times, predicted, true)``: ``times`` [N] sample index of the first target
    step of each window, ``predicted``/``true`` [N, target_win, 3] in radians. With
    ``instants`` only the target instants it admits are kept (see :class:`Instants`).
    """
    cfg = loaded.cfg
    ev = ds.events[index]
    fnorm, tnorm = loaded.features_normalizer, loaded.targets_normalizer
    from flapinv.data.dataset import Event

    empty = np.zeros((0, cfg.target_win, 3), np.float32)
    if len(ev.forces) < min_event_length(cfg.feature_win, cfg.target_win, cfg.intersect):
        return np.zeros(0, np.int64), empty, empty
    norm_ev = Event(fnorm.transform(ev.forces).astype(np.float32), ev.kinematics)
    windows = WindowedEvents(
        [norm_ev],
        feature_win=cfg.feature_win,
        target_win=cfg.target_win,
        intersect=cfg.intersect,
        stride=stride,
        reverse_input=cfg.reverse_input,
    )
    keep = np.arange(len(windows))
    if instants is not None:
        tau = windows.target_starts()
        keep = keep[(tau >= instants.past) & (tau + instants.future <= len(ev.forces))]
    preds, trues = [], []
    with torch.inference_mode():
        for start in range(0, len(keep), batch_size):
            idx = keep[start : start + batch_size]
            x, y = windows.gather(idx)
            out = loaded.model(torch.from_numpy(x)).numpy()
            preds.append(tnorm.inverse_transform(out.reshape(-1, 3)).reshape(out.shape))
            trues.append(y)
    times = windows.target_starts(keep)
    if not preds:
        return times, empty, empty
    return times, np.concatenate(preds), np.concatenate(trues)


def measure_latency(
    model: torch.nn.Module, n_features: int, feature_win: int, warmup: int = 10, repeats: int = 100
) -> dict[str, float]:
    """Batch-1 inference latency in ms (p50/p99 after warm-up), in this process."""
    x = torch.randn(1, feature_win, n_features, generator=torch.Generator().manual_seed(0))
    times = []
    with torch.inference_mode():
        for i in range(warmup + repeats):
            t0 = time.perf_counter_ns()
            model(x)
            if i >= warmup:
                times.append((time.perf_counter_ns() - t0) / 1e6)
    arr = np.array(times)
    return {
        "p50_ms": float(np.percentile(arr, 50)),
        "p99_ms": float(np.percentile(arr, 99)),
        "repeats": repeats,
        "threads": torch.get_num_threads(),
    }


def evaluate_run(
    run: Path,
    ds: Dataset,
    split: str = "test",
    stride: int | None = None,
    latency_repeats: int = 100,
    common_with: Sequence[Path] = (),
    round_trip: bool = False,
) -> dict[str, Any]:
    """Per-event MAE of ``split`` with mean/median summaries, baseline, latency, params.

    ``round_trip``: also play the predicted kinematics back through the simulator's physics and
    score the wingbeat-mean loads (:mod:`flapinv.train.round_trip`; simulated bench-air data only).

    ``common_with``: other run directories; only the target instants at which every one of
    them (and this run) has a window are scored, so runs with different ``feature_win`` or
    ``intersect`` are compared at the same instants of the same events.
    """
    loaded = open_run(run)
    if loaded.data["fingerprint"] != run_files.dataset_fingerprint(ds):
        raise FlapinvError(
            f"{Path(run) / run_files.DATA}: the run was trained on other data (fingerprint mismatch); "
            "evaluate with the dataset it was trained on (--data)"
        )
    if split not in ("train", "val", "test"):
        raise FlapinvError(f"--split {split!r}: choose train, val or test")
    stride = stride or loaded.cfg.eval_stride
    instants = common_instants(loaded.cfg, stride, common_with)
    indices = loaded.data["split"][split]
    train_mean = np.concatenate([ds.events[i].kinematics for i in loaded.data["split"]["train"]]).mean(axis=0)
    rig = rt.dataset_rig(ds) if round_trip else None
    per_event: list[EventScore] = []
    trips: list[dict[str, float]] = []
    for i in indices:
        times, pred, true = predict_event(loaded, ds, i, stride, instants=instants)
        if len(times) == 0:
            continue
        mae = np.abs(pred - true).mean(axis=(0, 1))
        base = np.abs(train_mean[None, None, :] - true).mean(axis=(0, 1))
        per_event.append(
            {
                "event": int(i),
                "windows": int(len(times)),
                "mae": float(mae.mean()),
                "mae_per_angle": dict(zip(KINEMATIC_CHANNELS, map(float, mae))),
                "baseline_mae": float(base.mean()),
            }
        )
        if rig is not None:
            trip = rt.event_round_trip(times, pred, true, ds.fs, ds.events[i].params or {}, rig)
            if trip is not None:
                per_event[-1]["round_trip"] = trip
                trips.append(trip)
    if not per_event:
        raise FlapinvError(f"split '{split}' has no event long enough for feature_win={loaded.cfg.feature_win}")
    maes = np.array([e["mae"] for e in per_event])
    base = np.array([e["baseline_mae"] for e in per_event])
    per_angle = np.array([[e["mae_per_angle"][c] for c in KINEMATIC_CHANNELS] for e in per_event])
    res = {
        "run_dir": str(run),
        "dataset": ds.name,
        "split": split,
        "stride": stride,
        "events": len(per_event),
        "instants": {"past": instants.past, "future": instants.future, "common_with": [str(p) for p in common_with]},
        "mae_mean": float(maes.mean()),
        "mae_median": float(np.median(maes)),
        "mae_mean_deg": float(np.degrees(maes.mean())),
        "mae_median_deg": float(np.degrees(np.median(maes))),
        "mae_per_angle_mean": dict(zip(KINEMATIC_CHANNELS, map(float, per_angle.mean(axis=0)))),
        "mae_per_angle_median": dict(zip(KINEMATIC_CHANNELS, map(float, np.median(per_angle, axis=0)))),
        "baseline_train_mean": {"mae_mean": float(base.mean()), "mae_median": float(np.median(base))},
        "improvement_over_baseline": float(base.mean() / maes.mean()),
        "n_parameters": count_parameters(loaded.model),
        "latency_batch1": measure_latency(
            loaded.model, ds.n_force_channels, loaded.cfg.feature_win, repeats=latency_repeats
        ),
        "per_event": per_event,
    }
    if rig is not None:
        res["round_trip"] = rt.summarize(trips)
    return res


def markdown_report(res: dict[str, Any]) -> str:
    """The evaluation as a Markdown table (units: rad and deg)."""
    lat = res["latency_batch1"]
    lines = [
        f"# Evaluation of `{res['run_dir']}` on {res['dataset']} ({res['split']}, {res['events']} events)",
        "",
        "| model | mean MAE [rad] | median MAE [rad] | mean MAE [deg] | "
        + " | ".join(f"{c} mean [rad]" for c in KINEMATIC_CHANNELS)
        + " |",
        "|---|---|---|---|" + "---|" * len(KINEMATIC_CHANNELS),
        f"| trained model | {res['mae_mean']:.4f} | {res['mae_median']:.4f} | {res['mae_mean_deg']:.2f} | "
        + " | ".join(f"{res['mae_per_angle_mean'][c]:.4f}" for c in KINEMATIC_CHANNELS)
        + " |",
        f"| training-mean baseline | {res['baseline_train_mean']['mae_mean']:.4f} | "
        f"{res['baseline_train_mean']['mae_median']:.4f} | "
        f"{np.degrees(res['baseline_train_mean']['mae_mean']):.2f} | "
        + " | ".join("–" for _ in KINEMATIC_CHANNELS)
        + " |",
        "",
        f"- baseline / model mean MAE: {res['improvement_over_baseline']:.2f}×",
        f"- parameters: {res['n_parameters']:,}",
        f"- batch-1 latency: p50 {lat['p50_ms']:.3f} ms, p99 {lat['p99_ms']:.3f} ms "
        f"({lat['repeats']} runs after warm-up, {lat['threads']} threads)",
        *_round_trip_lines(res),
        f"- window stride {res['stride']}; target instants τ with {res['instants']['past']} samples before "
        f"and {res['instants']['future']} from τ on"
        + (f" (common with {', '.join(res['instants']['common_with'])})" if res["instants"]["common_with"] else ""),
        "",
        "| event | windows | MAE [rad] | " + " | ".join(KINEMATIC_CHANNELS) + " |",
        "|---|---|---|" + "---|" * len(KINEMATIC_CHANNELS),
    ]
    for e in res["per_event"]:
        lines.append(
            f"| {e['event']} | {e['windows']} | {e['mae']:.4f} | "
            + " | ".join(f"{e['mae_per_angle'][c]:.4f}" for c in KINEMATIC_CHANNELS)
            + " |"
        )
    return "\n".join(lines) + "\n"


def _round_trip_lines(res: dict[str, Any]) -> list[str]:
    trip = res.get("round_trip")
    if not trip:
        return []
    return [
        f"- round trip (predicted kinematics through the physics, {trip['wingbeats']} wingbeats of "
        f"{trip['events']} events): wingbeat-mean lift error {trip['lift_error_mN']['mean']:.3f} mN mean / "
        f"{trip['lift_error_mN']['median']:.3f} median, force error {100 * trip['force_error_rel']['mean']:.1f} %, "
        f"moment error {100 * trip['moment_error_rel']['mean']:.1f} % (mean over events)"
    ]


def prediction_figure(run: Path, ds: Dataset, res: dict[str, Any], out: Path) -> Path:
    """Forces above, true and predicted angles below, for the median-MAE event."""
    loaded = open_run(run)
    ordered = sorted(res["per_event"], key=lambda e: e["mae"])
    event = ordered[len(ordered) // 2]["event"]
    times, pred, _ = predict_event(loaded, ds, event, stride=1)
    title = (
        f"{ds.name} event {event}: true (solid) vs predicted (dashed); "
        f"MAE {np.degrees(ordered[len(ordered) // 2]['mae']):.2f}°"
    )
    return plot_event(ds, event, out, predicted=(times, pred[:, 0, :]), title=title)
