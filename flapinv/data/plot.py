"""Figure of one event: forces above, wing angles below (the paper's example-figure layout)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flapinv.atomic import atomic_path
from flapinv.data.dataset import KINEMATIC_SYMBOLS, Dataset
from flapinv.errors import FlapinvError


def plot_event(
    ds: Dataset,
    index: int,
    out: str | Path,
    predicted: tuple[np.ndarray, np.ndarray] | None = None,
    title: str | None = None,
) -> Path:
    """Write a PNG of event ``index``.

    ``predicted`` = (sample indices [N], angles [N, 3] in rad) overlays model output on the
    true angles, as in the paper's prediction-example figure.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not 0 <= index < len(ds):
        raise FlapinvError(f"--event {index} is out of range; '{ds.name}' has events 0..{len(ds) - 1}")
    ev = ds.events[index]
    t = np.arange(ev.n_samples) / ds.fs
    fig, (ax_f, ax_k) = plt.subplots(2, 1, sharex=True, figsize=(10, 6), constrained_layout=True)
    units = list(dict.fromkeys(ds.force_units))
    axes = [ax_f] + [ax_f.twinx() for _ in units[1:2]]
    handles = []
    for j, (name, unit) in enumerate(zip(ds.force_channels, ds.force_units)):
        ax = axes[min(units.index(unit), len(axes) - 1)]
        handles += ax.plot(t, ev.forces[:, j], lw=0.8, color=f"C{j}", label=f"{name} [{unit}]")
    for ax, unit in zip(axes, units):
        ax.set_ylabel(f"[{unit}]" if len(axes) > 1 else f"force [{unit}]")
    ax_f.legend(handles=handles, loc="upper right", ncol=min(5, ds.n_force_channels), fontsize=8)
    ax_f.grid(alpha=0.3)
    colors = ("C0", "C1", "C2")
    for j, (name, sym) in enumerate(zip(ds.kinematic_channels, KINEMATIC_SYMBOLS)):
        ax_k.plot(t, np.degrees(ev.kinematics[:, j]), color=colors[j], lw=1.0, label=f"{sym} {name}")
        if predicted is not None:
            ax_k.plot(
                predicted[0] / ds.fs,
                np.degrees(predicted[1][:, j]),
                color=colors[j],
                ls="--",
                lw=1.0,
                label=f"{sym} predicted",
            )
    ax_k.set_ylabel("angle [deg]")
    ax_k.set_xlabel("time [s]")
    ax_k.legend(loc="upper right", ncol=3, fontsize=8)
    ax_k.grid(alpha=0.3)
    fig.suptitle(title or f"{ds.name} — event {index} ({ev.n_samples} samples at {ds.fs:g} Hz)")
    out = Path(out)
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return out
