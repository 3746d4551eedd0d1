"""Force consistency of a model's answer: its predicted kinematics played back through the physics.

For each test event of a simulated bench-air dataset, the predicted angles at the evaluated
target instants (every ``stride`` samples, first target step) and the measured angles at the same
instants are interpolated to the sample rate (cubic spline), replayed through the event's own
physics (:func:`flapinv.sim.replay.replay`) and averaged over each whole wingbeat of the event's
flapping frequency. The errors of the wingbeat means are what a controller feels: the mean lift
error (mN), and the force and moment (about the hinge) error norms relative to the measured
kinematics' loads. A model whose answer is the measured kinematics scores exactly zero.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from flapinv.data.dataset import Dataset
from flapinv.errors import FlapinvError
from flapinv.sim.replay import replay, rig_config, wingbeat_means

Array = np.ndarray


def _dense(times: Array, values: Array) -> Array:
    """``values`` [N, 3] at sample indices ``times`` (equally spaced) → every sample in between."""
    grid = np.arange(times[0], times[-1] + 1)
    if len(times) == len(grid):
        return values
    return CubicSpline(times, values, axis=0)(grid)


def event_round_trip(
    times: Array, predicted: Array, true: Array, fs: float, params: dict[str, Any], cfg: Any
) -> dict[str, float] | None:
    """Round-trip errors of one event (``predicted``/``true`` [N, target_win, 3] at target starts
    ``times``), or None if the evaluated span holds no whole wingbeat."""
    if "freq_hz" not in params:
        raise FlapinvError(
            "round trip: event parameters lack freq_hz; the force replay needs a simulated bench-air dataset"
        )
    flap_hz = float(params["freq_hz"])
    if len(times) < 4 or (times[-1] - times[0] + 1) < fs / flap_hz:
        return None
    pred = replay(_dense(times, predicted[:, 0, :]), fs, params, cfg)
    meas = replay(_dense(times, true[:, 0, :]), fs, params, cfg)
    fp, mp = wingbeat_means(pred, fs, flap_hz)
    fm, mm = wingbeat_means(meas, fs, flap_hz)
    df, dm = np.linalg.norm(fp - fm, axis=1), np.linalg.norm(mp - mm, axis=1)
    return {
        "wingbeats": int(len(fm)),
        "lift_error_mN": float(1e3 * np.mean(np.abs(fp[:, 2] - fm[:, 2]))),
        "lift_mN": float(1e3 * np.mean(fm[:, 2])),
        "force_error_rel": float(df.sum() / max(np.linalg.norm(fm, axis=1).sum(), 1e-30)),
        "moment_error_rel": float(dm.sum() / max(np.linalg.norm(mm, axis=1).sum(), 1e-30)),
    }


def summarize(per_event: list[dict[str, float]]) -> dict[str, Any]:
    """Mean and median over events of each round-trip error."""
    if not per_event:
        raise FlapinvError("round trip: no evaluated event spans a whole wingbeat")
    out: dict[str, Any] = {"events": len(per_event), "wingbeats": int(sum(e["wingbeats"] for e in per_event))}
    for key in ("lift_error_mN", "force_error_rel", "moment_error_rel"):
        v = np.array([e[key] for e in per_event])
        out[key] = {"mean": float(v.mean()), "median": float(np.median(v))}
    return out


def simulated(ds: Dataset) -> bool:
    """Whether ``ds`` carries the bench-air simulator config the replay needs."""
    config = (ds.provenance or {}).get("config")
    return isinstance(config, dict) and "membrane_areal_density" in config


def dataset_rig(ds: Dataset) -> Any:
    """The rig config the dataset was simulated with (raises for recordings)."""
    return rig_config((ds.provenance or {}).get("config"))
