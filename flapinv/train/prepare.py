"""From a dataset and a config to normalized window sets for training and evaluation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flapinv.data.dataset import Dataset, Event
from flapinv.data.normalize import Normalizer, make_normalizer
from flapinv.data.split import Split, split_events
from flapinv.data.windowing import WindowedEvents
from flapinv.errors import FlapinvError
from flapinv.train.config import TrainConfig


@dataclass
class Prepared:
    """Split, fitted normalizers and normalized events of one dataset for one config."""

    split: Split
    features_normalizer: Normalizer
    targets_normalizer: Normalizer
    events: list[Event]

    def windows(self, cfg: TrainConfig, part: str, stride: int) -> WindowedEvents:
        """Windows of the ``part`` split ('train', 'val', 'test') at ``stride``."""
        idx = getattr(self.split, part)
        if not idx:
            # an empty training split is refused earlier, by split_events
            fix = "raise val_percent" if part == "val" else "lower train_percent + val_percent"
            raise FlapinvError(
                f"the {part} split holds none of the dataset's {len(self.events)} events; {fix} in the config "
                "or give the dataset more events"
            )
        return WindowedEvents(
            [self.events[i] for i in idx],
            feature_win=cfg.feature_win,
            target_win=cfg.target_win,
            intersect=cfg.intersect,
            stride=stride,
            reverse_input=cfg.reverse_input,
        )


def fit_normalizers(cfg: TrainConfig, ds: Dataset, split: Split) -> tuple[Normalizer, Normalizer]:
    """Feature and target normalizers fitted on the training events only."""
    fnorm = make_normalizer(cfg.features_norm_method, cfg.features_global_normalizer)
    tnorm = make_normalizer(cfg.targets_norm_method, cfg.targets_global_normalizer, role="targets")
    fnorm.fit([ds.events[i].forces for i in split.train])
    tnorm.fit([ds.events[i].kinematics for i in split.train])
    return fnorm, tnorm


def normalize_events(ds: Dataset, fnorm: Normalizer, tnorm: Normalizer) -> list[Event]:
    """Every event with forces and kinematics mapped into model space."""
    return [
        Event(
            forces=fnorm.transform(ev.forces).astype(np.float32),
            kinematics=tnorm.transform(ev.kinematics).astype(np.float32),
            params=ev.params,
        )
        for ev in ds.events
    ]


def prepare(cfg: TrainConfig, ds: Dataset) -> Prepared:
    """Split ``ds`` by event, fit normalizers on training events, normalize all events."""
    split = split_events(ds, cfg.train_percent, cfg.val_percent, seed=cfg.seed, scheme=cfg.split_scheme)
    fnorm, tnorm = fit_normalizers(cfg, ds, split)
    return Prepared(split, fnorm, tnorm, normalize_events(ds, fnorm, tnorm))
