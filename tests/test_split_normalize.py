"""Event-level splits and normalizers fitted on training events only."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flapinv.data import (
    Dataset,
    Event,
    Normalizer,
    identity,
    make_normalizer,
    minmax,
    split_events,
    zscore,
)
from flapinv.data.normalize import EPS, normalizer_from_json
from flapinv.errors import FlapinvError


def dataset(n: int, published: dict | None = None) -> Dataset:
    events = [Event(np.full((4, 5), i, np.float32), np.zeros((4, 3), np.float32)) for i in range(n)]
    prov = {} if published is None else {"published_split": published}
    return Dataset("s", 25.0, [f"c{i}" for i in range(5)], ["N"] * 5, events, provenance=prov)


def check_invariants(split, n: int) -> None:
    parts = [split.train, split.val, split.test]
    assert all(p == sorted(p) for p in parts)
    joined = split.train + split.val + split.test
    assert sorted(joined) == list(range(n)) and len(joined) == n


# ------------------------------------------------------------------ split


@pytest.mark.parametrize(("n", "sizes"), [(153, (114, 15, 24)), (548, (411, 54, 83)), (10, (7, 1, 2))])
def test_ordered_split_matches_official_sizes(n: int, sizes: tuple[int, int, int]) -> None:
    s = split_events(n, 0.75, 0.1, scheme="ordered")
    assert (len(s.train), len(s.val), len(s.test)) == sizes
    assert s.train == list(range(sizes[0]))
    assert s.val == list(range(sizes[0], sizes[0] + sizes[1]))
    check_invariants(s, n)


def test_random_split_is_seeded_and_shuffled() -> None:
    a = split_events(dataset(153), 0.75, 0.1)
    b = split_events(153, 0.75, 0.1, seed=3407)
    c = split_events(153, 0.75, 0.1, seed=1)
    assert a == b and a != c
    assert (len(a.train), len(a.val), len(a.test)) == (114, 15, 24)
    assert a.train != list(range(114))
    perm = np.random.default_rng(3407).permutation(153)
    assert a.train == sorted(perm[:114].tolist()) and a.test == sorted(perm[129:].tolist())
    for s in (a, c):
        check_invariants(s, 153)
    assert json.loads(json.dumps(a.as_dict()))["val"] == a.val


def test_published_split_takes_val_from_end_of_train() -> None:
    ds = dataset(20, {"train": list(range(16)), "test": list(range(16, 20))})
    s = split_events(ds, train_percent=0.5, val_percent=0.1, scheme="published")
    assert s.train == list(range(14)) and s.val == [14, 15] and s.test == [16, 17, 18, 19]
    check_invariants(s, 20)
    s0 = split_events(ds, val_percent=0.0, scheme="published")
    assert s0.train == list(range(16)) and s0.val == []


def test_bayiz_published_split_sizes() -> None:
    ds = dataset(548, {"train": list(range(512)), "test": list(range(512, 548))})
    s = split_events(ds, 0.75, 0.1, scheme="published")
    assert (len(s.train), len(s.val), len(s.test)) == (458, 54, 36)
    assert s.test == list(range(512, 548))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"train_percent": -0.1}, "between 0 and 1"),
        ({"val_percent": 1.5}, "between 0 and 1"),
        ({"train_percent": 0.8, "val_percent": 0.3}, "exceeds 1"),
        ({"train_percent": 0.0}, "no training events"),
        ({"train_percent": 0.05}, "no training events"),
        ({"train_percent": float("nan")}, "between 0 and 1"),
        ({"scheme": "stratified"}, "unknown"),
        ({"scheme": "published"}, "no published split"),
    ],
)
def test_bad_split_arguments(kwargs: dict, match: str) -> None:
    with pytest.raises(FlapinvError, match=match):
        split_events(dataset(10), **kwargs)


@pytest.mark.parametrize(
    ("published", "match"),
    [
        ({"train": [0, 1]}, "must hold 'train' and 'test'"),
        ({"train": [0, 1, 2], "test": [2, 3, 4, 5, 6, 7, 8, 9]}, "share"),
        ({"train": [0, 1, 2], "test": [3, 4]}, "covers 5 of 10"),
        ({"train": [0, 11], "test": []}, r"indices in \[0, 10\)"),
        ({"train": [0], "test": list(range(1, 10))}, "leaves no training"),
    ],
)
def test_bad_published_split(published: dict, match: str) -> None:
    with pytest.raises(FlapinvError, match=match):
        split_events(dataset(10, published), val_percent=0.1, scheme="published")


# ------------------------------------------------------------------ normalizers


def events(seed: int, n: int = 4, c: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    scale, shift = np.array([1.0, 10.0, 0.01])[:c], np.array([0.0, 5.0, -2.0])[:c]
    return [(rng.normal(size=(30 + 5 * i, c)) * scale + shift).astype(np.float32) for i in range(n)]


def test_zscore_global_fits_concatenated_training_samples() -> None:
    train = events(0)
    norm = zscore().fit(train)
    allx = np.concatenate(train).astype(np.float64)
    np.testing.assert_allclose(norm.shift, allx.mean(axis=0))
    np.testing.assert_allclose(norm.scale, allx.std(axis=0, ddof=1))
    z = np.concatenate(norm.transform(train)).astype(np.float64)
    np.testing.assert_allclose(z.mean(axis=0), 0, atol=1e-5)
    np.testing.assert_allclose(z.std(axis=0, ddof=1), 1, atol=1e-5)


def test_minmax_maps_training_range_to_unit_interval() -> None:
    train = events(1)
    out = np.concatenate(minmax().fit(train).transform(train))
    np.testing.assert_allclose(out.min(axis=0), 0, atol=1e-6)
    np.testing.assert_allclose(out.max(axis=0), 1, atol=1e-6)


@pytest.mark.parametrize("make", [zscore, minmax, identity])
def test_round_trip_and_only_training_events_matter(make) -> None:
    train, test = events(2), events(3, n=2)
    norm = make().fit(train)
    fitted = norm.to_json()
    for t in test:
        np.testing.assert_allclose(norm.inverse_transform(norm.transform(t)), t, rtol=1e-5, atol=1e-5)
    transformed = norm.transform(test)
    assert isinstance(transformed, list) and transformed[0].dtype == np.float32
    assert norm.to_json() == fitted  # transforming test events never touches the statistics
    refit = make().fit(train + [t * 100 for t in test])
    if make is not identity:
        assert refit.to_json()["shift"] != norm.to_json()["shift"]
    batch = np.stack([train[0][:8], train[1][:8]])  # [B, H, C] windows
    np.testing.assert_array_equal(norm.transform(batch)[1], norm.transform(train[1][:8]))


def test_constant_channel_is_guarded() -> None:
    train = [np.column_stack([np.arange(10.0), np.full(10, 3.0)]).astype(np.float32)]
    for make in (zscore, minmax):
        norm = make().fit(train)
        assert norm.scale[1] == 1.0 and EPS > 0
        out = norm.transform(train[0])
        assert np.isfinite(out).all() and (out[:, 1] == 0.0).all()
        moved = norm.transform(np.array([[0.0, 4.5]], dtype=np.float32))
        assert moved[0, 1] == 1.5  # only shifted, never divided by ~0


def test_per_event_normalization_of_features() -> None:
    train, test = events(4), events(5, n=2)
    norm = zscore(global_normalizer=False).fit(train)
    for t, z in zip(test, norm.transform(test)):
        np.testing.assert_allclose(z, (t - t.mean(0)) / t.std(0, ddof=1), rtol=1e-4, atol=1e-5)
    with pytest.raises(FlapinvError, match="cannot be inverted"):
        norm.inverse_transform(test)
    restored = normalizer_from_json(json.dumps(norm.to_json()))
    np.testing.assert_array_equal(restored.transform(test[0]), norm.transform(test[0]))


def test_per_event_targets_are_refused() -> None:
    with pytest.raises(FlapinvError, match="unknown test targets"):
        make_normalizer("zscore", global_normalizer=False, role="targets")
    assert make_normalizer("identity", global_normalizer=False, role="targets").kind == "identity"
    assert make_normalizer("minmax", role="targets").global_normalizer
    assert make_normalizer("zscore", global_normalizer=False).per_event  # fine for features
    with pytest.raises(FlapinvError, match="role"):
        make_normalizer("zscore", role="labels")


def test_json_save_load_round_trip(tmp_path: Path) -> None:
    norm = zscore().fit(events(6))
    path = norm.save(tmp_path / "norm" / "features.json")
    back = Normalizer.load(path)
    assert back.to_json() == norm.to_json()
    x = events(7, n=1)[0]
    np.testing.assert_array_equal(back.transform(x), norm.transform(x))
    assert sorted(p.name for p in path.parent.iterdir()) == ["features.json"]


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d.pop("scale"), "missing scale"),
        (lambda d: d.update(kind="robust"), "unknown kind"),
        (lambda d: d.update(scale=[1.0, 2.0]), "list of 3 finite numbers"),
        (lambda d: d.update(shift=[0.0, "a", 1.0]), "list of 3 finite numbers"),
        (lambda d: d.update(scale=[1.0, 0.0, 1.0]), "positive"),
        (lambda d: d.update(n_channels=0), "positive integer"),
        (lambda d: d.update(format_version=2), "format_version"),
    ],
)
def test_load_rejects_bad_json(tmp_path: Path, edit, match: str) -> None:
    data = zscore().fit(events(8)).to_json()
    edit(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FlapinvError, match=match) as info:
        Normalizer.load(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_load_errors_and_misuse(tmp_path: Path) -> None:
    (tmp_path / "broken.json").write_text("{oops")
    with pytest.raises(FlapinvError, match="not valid JSON"):
        Normalizer.load(tmp_path / "broken.json")
    with pytest.raises(FlapinvError, match="cannot read"):
        Normalizer.load(tmp_path / "absent.json")
    with pytest.raises(FlapinvError, match="not fitted"):
        zscore().transform(events(9)[0])
    with pytest.raises(FlapinvError, match="fitted on 3 channels"):
        zscore().fit(events(9)).transform(np.zeros((5, 4)))
    with pytest.raises(FlapinvError, match="unknown"):
        Normalizer("robust")
