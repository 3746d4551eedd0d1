"""What the studies offer, as plain data: the benchmark's datasets and models and the ASL ablation
variants. Kept apart from the study code so that building the command line (every ``flapinv`` verb)
does not import torch, the trainer or matplotlib."""

from __future__ import annotations

from typing import Any

DATASETS = ("bench-air", "oil-bayiz")
MODELS = ("seq2seq-asl", "seq2seq", "linear", "nlinear", "transformer", "autoformer", "fedformer", "informer")
CUTOFFS_HZ = (20.0, 100.0, 210.0)


def variants() -> list[tuple[str, str, dict[str, Any]]]:
    """``(name, description, overrides)``; ``overrides`` merge into ``model_args`` (``asl`` nested).

    A ``freq_threshold_hz5000`` entry is a cutoff in Hz at 5000 Hz, scaled per dataset.
    """
    out: list[tuple[str, str, dict[str, Any]]] = [("config", "Seq2Seq+ASL as configured", {})]
    out.append(("phase-angle", "raw-angle phase (not sin/cos)", {"asl": {"phase_encoding": "angle"}}))
    out.append(("phase-sincos", "sin/cos phase", {"asl": {"phase_encoding": "sincos"}}))
    for hz in CUTOFFS_HZ:
        out.append((f"cutoff-{hz:g}", f"cutoff {hz:g} Hz (at fs 5000)", {"asl": {"freq_threshold_hz5000": hz}}))
    out += [
        ("gate-off", "no gate", {"asl": {"gate": False}}),
        ("gate-on", "gate", {"asl": {"gate": True}}),
        ("per-freq-on", "per-frequency layer", {"asl": {"per_freq_layer": True}}),
        ("per-freq-off", "shared layer over frequencies", {"asl": {"per_freq_layer": False}}),
        ("complexify-on", "complexify", {"asl": {"complexify": True}}),
        ("complexify-off", "no complexify", {"asl": {"complexify": False}}),
        ("asl-off", "ASL off (plain Seq2Seq, same sizes)", {"use_asl": False}),
    ]
    return out
