"""Figures of one closed-loop run: attitude, commanded vs achieved wrench, wing angles."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from flapinv.controller.vehicle import WRENCH_AXES, WRENCH_UNITS

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from flapinv.controller.sim.simulate import SimResult

Array = np.ndarray


def _figure(rows: int, cols: int = 1, height: float = 2.0) -> tuple[ModuleType, Figure, Array]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, figsize=(8.0, height * rows), sharex=True, squeeze=False)
    return plt, fig, axes[:, 0] if cols == 1 else axes


def _title(result: SimResult) -> str:
    m = result.metrics
    return f"{m['scenario']} · {m['controller']} · {m['vehicle']} · seed {m['seed']}"


def _finish(
    plt: ModuleType, fig: Figure, ax: Array, title: str, path: Path, legend_size: int = 8, legend_cols: int = 1
) -> Path:
    """Legend, axis label and title, then write ``path`` atomically and close the figure."""
    from flapinv.atomic import atomic_path

    ax[0].legend(loc="upper right", fontsize=legend_size, ncol=legend_cols)
    ax[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def write_plots(result: SimResult, out: Path) -> list[Path]:
    """Write ``attitude.png``, ``wrench.png`` and ``wing_angles.png`` into ``out``."""
    out = Path(out)
    s, b = result.series, result.beats
    paths = []

    plt, fig, ax = _figure(3)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax[i].plot(s["t"], np.degrees(s["euler"][:, i]), lw=0.8, label="attitude")
        ax[i].step(b["t"], np.degrees(b["euler_ref"][:, i]), where="post", lw=1.0, ls="--", label="setpoint")
        ax[i].set_ylabel(f"{name} [deg]")
    paths.append(_finish(plt, fig, ax, _title(result) + ": attitude", out / "attitude.png"))

    plt, fig, ax = _figure(4)
    scale = np.array([1e3, 1e6, 1e6, 1e6])
    units = ["mN" if u == "N" else "µN·m" for u in WRENCH_UNITS]
    for i, name in enumerate(WRENCH_AXES):
        ax[i].step(b["t"], b["command"][:, i] * scale[i], where="post", lw=1.2, label="commanded")
        ax[i].step(b["t"], b["model_wrench"][:, i] * scale[i], where="post", lw=0.8, ls=":", label="allocated (model)")
        ax[i].step(b["t"], b["achieved"][:, i] * scale[i], where="post", lw=0.8, label="achieved (plant mean)")
        ax[i].set_ylabel(f"{name} [{units[i]}]")
    paths.append(_finish(plt, fig, ax, _title(result) + ": wingbeat-mean wrench", out / "wrench.png"))

    plt, fig, ax = _figure(3)
    n = s["wing_angles"].shape[1]
    for j, name in enumerate(("stroke φ", "elevation θ", "pitch ψ")):
        for w in range(n):
            (line,) = ax[j].plot(s["t"], np.degrees(s["wing_angles"][:, w, j]), lw=0.7, label=f"wing {w} plant")
            if "predicted" in b:
                phases = np.asarray(result.metrics["policy"]["phases"])
                tp = b["t"][:, None] + phases[None, :] / result.metrics["flap_hz"]
                ax[j].plot(
                    tp.ravel(),
                    np.degrees(b["predicted"][:, w, :, j]).ravel(),
                    ".",
                    ms=3,
                    color=line.get_color(),
                    label=f"wing {w} predicted",
                )
        ax[j].set_ylabel(f"{name} [deg]")
    paths.append(
        _finish(plt, fig, ax, _title(result) + ": wing angles", out / "wing_angles.png", legend_size=7, legend_cols=2)
    )
    return paths
