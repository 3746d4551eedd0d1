"""Event-level train/val/test split (windows of one event never straddle two splits).

Sizes follow the official code: n_train = int(train_percent·N), n_val = int(val_percent·N),
the rest is test. Schemes:

- ``"random"`` (default): a seeded permutation (``numpy.random.default_rng(seed)``), the
  first n_train events train, the next n_val validate;
- ``"ordered"``: the official code's split, in stored order without shuffling;
- ``"published"``: the dataset's own split in ``provenance["published_split"]``
  (``{"train": [...], "test": [...]}``, e.g. Bayiz & Cheng's 512/36); validation is the
  last int(val_percent·N) events of the published training list; ``train_percent`` is
  not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flapinv.data.dataset import Dataset
from flapinv.errors import FlapinvError

SCHEMES: tuple[str, ...] = ("random", "ordered", "published")
DEFAULT_SEED = 3407


@dataclass(frozen=True)
class Split:
    """Sorted event indices of each part; disjoint and together covering every event."""

    train: list[int]
    val: list[int]
    test: list[int]

    def as_dict(self) -> dict[str, list[int]]:
        return {"train": list(self.train), "val": list(self.val), "test": list(self.test)}


def _check_percent(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise FlapinvError(f"{name}={value!r} must be a number between 0 and 1")
    if not 0.0 <= value <= 1.0:
        raise FlapinvError(f"{name}={value} must be between 0 and 1")
    return float(value)


def _published(dataset: Dataset, n: int, n_val: int) -> Split:
    spec = dataset.provenance.get("published_split")
    if spec is None:
        raise FlapinvError(
            f"dataset '{dataset.name}' has no published split (provenance['published_split']); "
            "use split scheme 'random' or 'ordered'"
        )
    if not isinstance(spec, dict) or "train" not in spec or "test" not in spec:
        raise FlapinvError(
            f"dataset '{dataset.name}': provenance['published_split'] must hold 'train' and 'test' index lists"
        )
    parts = {}
    for key in ("train", "test"):
        values = spec[key]
        if not isinstance(values, list) or not all(
            isinstance(i, int) and not isinstance(i, bool) and 0 <= i < n for i in values
        ):
            raise FlapinvError(
                f"dataset '{dataset.name}': published_split['{key}'] must be a list of event indices in [0, {n})"
            )
        parts[key] = list(values)
    train, test = parts["train"], parts["test"]
    if len(set(train)) != len(train) or len(set(test)) != len(test) or set(train) & set(test):
        raise FlapinvError(
            f"dataset '{dataset.name}': published_split lists repeat an event or share one between train and test"
        )
    if len(train) + len(test) != n:
        raise FlapinvError(
            f"dataset '{dataset.name}': published_split covers {len(train) + len(test)} of {n} "
            "events; it must assign every event"
        )
    if n_val >= len(train):
        raise FlapinvError(
            f"val_percent leaves no training events ({n_val} of the {len(train)} published "
            "training events would validate); lower val_percent"
        )
    cut = len(train) - n_val
    return Split(sorted(train[:cut]), sorted(train[cut:]), sorted(test))


def split_events(
    dataset: Dataset | int,
    train_percent: float = 0.75,
    val_percent: float = 0.1,
    seed: int = DEFAULT_SEED,
    scheme: str = "random",
) -> Split:
    """Split the events of ``dataset`` (or ``range(dataset)`` for an int) into train/val/test."""
    if scheme not in SCHEMES:
        raise FlapinvError(f"split scheme {scheme!r} is unknown; use one of {', '.join(SCHEMES)}")
    n = dataset if isinstance(dataset, int) else len(dataset)
    if isinstance(n, bool) or n < 1:
        raise FlapinvError(f"cannot split {n!r} events; a dataset needs at least one event")
    tp = _check_percent("train_percent", train_percent)
    vp = _check_percent("val_percent", val_percent)
    n_val = int(vp * n)
    if scheme == "published":
        if isinstance(dataset, int):
            raise FlapinvError("split scheme 'published' needs the dataset, not an event count")
        return _published(dataset, n, n_val)
    if tp + vp > 1.0 + 1e-12:
        raise FlapinvError(f"train_percent + val_percent = {tp + vp:g} exceeds 1; lower one of them")
    n_train = int(tp * n)
    if n_train == 0:
        raise FlapinvError(f"train_percent={tp} of {n} events gives no training events; raise train_percent")
    if scheme == "ordered":
        order = np.arange(n)
    else:
        order = np.random.default_rng(seed).permutation(n)
    train = sorted(int(i) for i in order[:n_train])
    val = sorted(int(i) for i in order[n_train : n_train + n_val])
    test = sorted(int(i) for i in order[n_train + n_val :])
    return Split(train, val, test)
