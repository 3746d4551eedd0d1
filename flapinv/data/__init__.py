"""Datasets: the event data model, file formats, windowing, splits and normalizers."""

from flapinv.data.dataset import KINEMATIC_CHANNELS, Dataset, Event
from flapinv.data.loaders import load_dataset
from flapinv.data.normalize import (
    Normalizer,
    identity,
    make_normalizer,
    minmax,
    normalizer_from_json,
    zscore,
)
from flapinv.data.npz_format import load_npz, save_dataset
from flapinv.data.split import Split, split_events
from flapinv.data.windowing import WindowedEvents

__all__ = [
    "KINEMATIC_CHANNELS",
    "Dataset",
    "Event",
    "Normalizer",
    "Split",
    "WindowedEvents",
    "identity",
    "load_dataset",
    "load_npz",
    "make_normalizer",
    "minmax",
    "normalizer_from_json",
    "save_dataset",
    "split_events",
    "zscore",
]
