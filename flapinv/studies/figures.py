"""The paper's comparison figures: per-event MAE box plot and the scaling figure."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from flapinv.atomic import atomic_path  # noqa: E402


def _save(fig: plt.Figure, out: Path) -> Path:
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
    return Path(out)


def box_plot(models: Sequence[dict[str, Any]], out: Path, title: str) -> Path:
    """Box plot of per-event test MAE (rad) per model."""
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * len(models) + 2), 4.2))
    data = [[e["mae"] for e in m["per_event"]] for m in models]
    ax.boxplot(data, showmeans=True)
    ax.set_xticks(range(1, len(models) + 1), [m["model"] for m in models], rotation=30, ha="right")
    ax.set_ylabel("per-event test MAE [rad]")
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, out)


def scaling_figure(points: Sequence[dict[str, Any]], out: Path, title: str) -> Path:
    """Batch-1 latency and validation MAE against parameter count, one line per model family.

    ``points``: dicts with ``family``, ``n_parameters``, ``latency_p50_ms``, ``val_mae``.
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    families = sorted({p["family"] for p in points})
    for family in families:
        pts = sorted((p for p in points if p["family"] == family), key=lambda p: p["n_parameters"])
        n = [p["n_parameters"] for p in pts]
        axes[0].plot(n, [p["latency_p50_ms"] for p in pts], "o-", label=family)
        axes[1].plot(n, [p["val_mae"] for p in pts], "o-", label=family)
    for ax, label in zip(axes, ("batch-1 latency p50 [ms]", "validation MAE [rad]")):
        ax.set_xscale("log")
        ax.set_xlabel("parameters")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, out)


def pareto_figure(
    points: Sequence[dict[str, Any]], front: Sequence[dict[str, Any]], target: str, latency_ms: float, out: Path
) -> Path:
    """Test median MAE vs predicted int8 latency of every sweep trial, the front joined."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.scatter([p["ms"] for p in points], [p["mae"] for p in points], c="0.6", s=18, label="trials")
    ax.plot([p["ms"] for p in front], [p["mae"] for p in front], "o-", c="C3", label="Pareto front")
    for p in front:
        ax.annotate(str(p["trial"]), (p["ms"], p["mae"]), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.axvline(latency_ms, ls="--", c="0.3", lw=1, label=f"limit {latency_ms:g} ms")
    ax.set_xlabel(f"{target} int8 inference [ms] (cost model)")
    ax.set_ylabel("test median MAE [rad]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, out)


def seeds_figure(rows: Sequence[dict[str, Any]], seeds: Sequence[int], out: Path, title: str) -> Path:
    """Each model's test median MAE per seed (dots) with its mean ± sd."""
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * len(rows) + 2), 4.2))
    for i, r in enumerate(rows):
        ys = [r["per_seed"][str(s)]["mae_median"] for s in seeds]
        ax.plot([i] * len(ys), ys, "o", color="tab:blue", alpha=0.6)
        ax.errorbar(i + 0.15, r["mae_median"]["mean"], yerr=r["mae_median"]["std"], fmt="s", color="k", capsize=4)
    ax.set_xticks(range(len(rows)), [r["model"] for r in rows], rotation=30, ha="right")
    ax.set_ylabel("test median MAE [rad]")
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, out)
