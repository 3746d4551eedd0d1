"""Markdown tables in the paper's style: best value bold, second best underlined."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from flapinv.data.dataset import KINEMATIC_CHANNELS


def rank_marks(values: Sequence[float], lower_is_better: bool = True) -> list[str]:
    """``"best"``, ``"second"`` or ``""`` per value; ties share a rank, NaN gets none."""
    finite = sorted({v for v in values if not math.isnan(v)}, reverse=not lower_is_better)
    best = finite[0] if finite else None
    second = finite[1] if len(finite) > 1 else None
    return ["best" if v == best else "second" if v == second else "" for v in values]


def mark(text: str, rank: str) -> str:
    """Bold for ``best``, underline (``<u>``, rendered by GitHub) for ``second``."""
    if rank == "best":
        return f"**{text}**"
    if rank == "second":
        return f"<u>{text}</u>"
    return text


def fmt(value: float | None, spec: str) -> str:
    """Format a number, ``–`` for missing or NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return format(value, spec)


def percent(share: float | None) -> str:
    """A share as a whole percentage, ``–`` for missing or NaN."""
    text = fmt(None if share is None else 100 * share, ".0f")
    return text if text == "–" else f"{text} %"


def ranked_column(values: Sequence[float], spec: str) -> list[str]:
    """Formatted cells of one lower-is-better column with best/second marks."""
    return [mark(fmt(v, spec), r) for v, r in zip(values, rank_marks(values))]


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def benchmark_table(models: Sequence[dict[str, Any]], reference: str) -> str:
    """The results table: one row per model (dicts as in the benchmark JSON)."""
    mean = ranked_column([m["mae_mean"] for m in models], ".4f")
    median = ranked_column([m["mae_median"] for m in models], ".4f")
    angles = {c: ranked_column([m["mae_per_angle_mean"][c] for m in models], ".4f") for c in KINEMATIC_CHANNELS}
    header = [
        "model",
        "mean MAE [rad]",
        "median MAE [rad]",
        *[f"{c} mean [rad]" for c in KINEMATIC_CHANNELS],
        "parameters",
        "latency p50 [ms]",
        "latency p99 [ms]",
        f"Wilcoxon p ({reference} vs)",
        f"{reference} wins",
    ]
    rows = []
    for i, m in enumerate(models):
        vs = m.get("vs_reference") or {}
        rows.append(
            [
                m["model"],
                mean[i],
                median[i],
                *[angles[c][i] for c in KINEMATIC_CHANNELS],
                f"{m['n_parameters']:,}",
                fmt(m["latency_batch1"]["p50_ms"], ".3f"),
                fmt(m["latency_batch1"]["p99_ms"], ".3f"),
                fmt(vs.get("wilcoxon_p"), ".2g"),
                percent(vs.get("share_won")),
            ]
        )
    return markdown_table(header, rows)
