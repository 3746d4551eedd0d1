"""Windowing: index semantics on time-encoded events, and equivalence to the official algorithm."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from flapinv.data import Dataset, Event, WindowedEvents
from flapinv.data.windowing import min_event_length, window_starts
from flapinv.errors import FlapinvError


def time_event(length: int, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """F(t) = offset + t in every channel (channel c adds 0.1·c), K(t) = 1000 + offset + t."""
    t = np.arange(length, dtype=np.float32)[:, None] + offset
    forces = t + np.array([0.0, 0.1, 0.2, 0.3], dtype=np.float32)
    kin = 1000.0 + t + np.zeros(3, dtype=np.float32)
    return forces, kin


@pytest.mark.parametrize(
    ("intersect", "target_win", "stride", "reverse"),
    list(itertools.product([0, 1, 2], [1, 3], [1, 4], [True, False])),
)
def test_window_contents_encode_the_definition(intersect, target_win, stride, reverse) -> None:
    L, H = 30, 8
    f, k = time_event(L)
    w = WindowedEvents.from_arrays(
        [f],
        [k],
        feature_win=H,
        target_win=target_win,
        intersect=intersect,
        stride=stride,
        reverse_input=reverse,
    )
    t_first = max(0, 1 - intersect)
    t_last = min(L - H, L - target_win - intersect + 1)
    expected_t = list(range(t_first, t_last + 1, stride))
    assert w.index[:, 1].tolist() == expected_t and (w.index[:, 0] == 0).all()
    x, y = w.gather(np.arange(len(w)))
    assert x.shape == (len(w), H, 4) and y.shape == (len(w), target_win, 3)
    assert x.dtype == np.float32 and y.dtype == np.float32
    for n, t in enumerate(expected_t):
        steps = [t + H - 1 - i for i in range(H)] if reverse else [t + i for i in range(H)]
        assert x[n, :, 0].tolist() == steps
        np.testing.assert_allclose(x[n, :, 3], np.array(steps) + 0.3, rtol=0, atol=1e-5)
        assert y[n, :, 1].tolist() == [1000 + t + intersect - 1 + j for j in range(target_win)]
        # all indices stay inside the event
        assert min(steps) >= 0 and max(steps) <= L - 1
        assert t + intersect - 1 >= 0 and t + intersect - 1 + target_win <= L
        xi, yi = w[n]
        np.testing.assert_array_equal(xi, x[n])
        np.testing.assert_array_equal(yi, y[n])
    if reverse:
        assert (x[:, -1, 0] == w.index[:, 1]).all()  # the last input step is F(t)
    np.testing.assert_array_equal(w.target_starts(), w.index[:, 1] + intersect - 1)
    assert w.target_starts([1]).tolist() == [expected_t[1] + intersect - 1]


def test_window_count_matches_official_for_t1() -> None:
    for L, H in [(470, 256), (550, 512), (40, 40), (3787, 512)]:
        assert len(window_starts(L, H, 1, 1)) == L - H + 1  # I = 1
        assert len(window_starts(L, H, 1, 0)) == L - H  # I = 0
        for intersect in (-2, 0, 1):
            assert len(window_starts(L, H, 1, intersect)) == max(0, L - H + intersect)
    assert len(window_starts(470, 256, 1, 1)) == 215  # 215 windows per PRSSM event
    assert len(window_starts(470, 256, 1, 1, stride=4)) == 54


def official_windows(forces, kinematics, H, T, intersect):
    """A literal re-implementation of the official flip_history + VariableLen windowing."""
    xs, ys = [], []
    for f, k in zip(forces, kinematics):
        f, k = f[::-1], k[::-1]  # flip_history: each whole event reversed in time
        n_windows = len(f) - H + intersect - T + 1
        for w in range(n_windows):
            xs.append(f[w : w + H])
            ys.append(k[w + H - intersect : w + H - intersect + T])
    return np.array(xs), np.array(ys)


@pytest.mark.parametrize("intersect", [0, 1])
def test_equivalent_to_official_flip_then_window_for_t1(intersect: int) -> None:
    rng = np.random.default_rng(7)
    lengths = [37, 50, 29]
    forces = [rng.normal(size=(n, 4)).astype(np.float32) for n in lengths]
    kin = [rng.normal(size=(n, 3)).astype(np.float32) for n in lengths]
    H = 16
    ox, oy = official_windows(forces, kin, H, 1, intersect)
    w = WindowedEvents.from_arrays(forces, kin, feature_win=H, target_win=1, intersect=intersect)
    assert len(w) == len(ox)
    # our window at t of an event of length L is the official window w = L - H - t
    start = 0
    for L, s in zip(lengths, w.event_window_slices()):
        x, y = w.gather(np.arange(s.start, s.stop))
        official_order = [start + (L - H - int(t)) for t in w.index[s, 1]]
        np.testing.assert_array_equal(x, ox[official_order])
        np.testing.assert_array_equal(y, oy[official_order])
        start += L - H + intersect
    assert start == len(ox)


def test_t_gt_1_official_targets_run_backward() -> None:
    L, H, T, intersect = 30, 8, 3, 1
    f, k = time_event(L)
    ox, oy = official_windows([f], [k], H, T, intersect)
    w = WindowedEvents([Event(f, k)], feature_win=H, target_win=T, intersect=intersect)
    x, y = w.gather(np.arange(len(w)))
    steps = np.arange(T)
    matched = 0
    for n, t in enumerate(w.index[:, 1].tolist()):
        assert y[n, :, 0].tolist() == (1000 + t + intersect - 1 + steps).tolist()  # forward
        wo = L - H - t
        if t >= T - intersect:  # the official code has this window too
            matched += 1
            np.testing.assert_array_equal(x[n], ox[wo])
            assert oy[wo, :, 0].tolist() == (1000 + t + intersect - 1 - steps).tolist()  # backward
    assert matched == len(ox) == L - H + intersect - T + 1
    assert len(w) == L - H + 1


def test_events_shorter_than_a_window_are_skipped() -> None:
    events = [time_event(n, offset=100 * i) for i, n in enumerate([5, 20, 9, 12])]
    w = WindowedEvents([Event(*e) for e in events], feature_win=10)
    assert w.skipped_events == [0, 2] and w.n_skipped == 2
    slices = w.event_window_slices()
    assert [s.stop - s.start for s in slices] == [0, 11, 0, 3]
    x, y = w.event_windows(3)
    assert x.shape == (3, 10, 4)
    assert y[:, 0, 0].tolist() == [1300.0, 1301.0, 1302.0]
    assert set(w.index[:, 0].tolist()) == {1, 3}
    empty_x, empty_y = w.event_windows(0)
    assert empty_x.shape == (0, 10, 4) and empty_y.shape == (0, 1, 3)


def test_window_longer_than_every_event() -> None:
    f, k = time_event(40)
    with pytest.raises(FlapinvError, match=r"feature_win=64 is longer than every event \(max length 40"):
        WindowedEvents.from_arrays([f], [k], feature_win=64)
    assert min_event_length(64) == 64 and min_event_length(64, 1, 0) == 65
    WindowedEvents.from_arrays([f], [k], feature_win=40)
    with pytest.raises(FlapinvError, match="lower feature_win"):
        WindowedEvents.from_arrays([f], [k], feature_win=40, intersect=0)


def test_from_dataset_and_indices() -> None:
    events = [Event(*time_event(n, offset=100 * i)) for i, n in enumerate([15, 20, 25])]
    ds = Dataset("t", 100.0, ["a", "b", "c", "d"], ["N"] * 4, events)
    w = WindowedEvents.from_dataset(ds, indices=[2, 0], feature_win=10)
    assert w.n_events == 2 and len(w) == 16 + 6
    x, _ = w.event_windows(0)
    assert x[0, -1, 0] == 200.0  # event 2 comes first, F(0) = 200
    assert w.n_force_channels == 4


def test_bad_arguments() -> None:
    f, k = time_event(20)
    for kwargs in (
        {"feature_win": 0},
        {"feature_win": 4, "target_win": 0},
        {"feature_win": 4, "stride": 0},
        {"feature_win": 4.5},
        {"feature_win": True},
    ):
        with pytest.raises(FlapinvError):
            WindowedEvents.from_arrays([f], [k], **kwargs)
    with pytest.raises(FlapinvError, match="1 force events but 2 kinematic"):
        WindowedEvents.from_arrays([f], [k, k], feature_win=4)
    with pytest.raises(FlapinvError, match="no events"):
        WindowedEvents([], feature_win=4)
    w = WindowedEvents.from_arrays([f], [k], feature_win=4)
    with pytest.raises(IndexError):
        w[len(w)]
    with pytest.raises(IndexError):
        w.gather([0, len(w)])
    np.testing.assert_array_equal(w[-1][0], w[len(w) - 1][0])


def test_does_not_materialise_windows() -> None:
    rng = np.random.default_rng(0)
    forces = [rng.normal(size=(3000, 4)).astype(np.float32) for _ in range(20)]
    kin = [rng.normal(size=(3000, 3)).astype(np.float32) for _ in range(20)]
    w = WindowedEvents.from_arrays(forces, kin, feature_win=512)
    assert len(w) == 20 * (3000 - 512 + 1)
    stored = w._forces.nbytes + w._kinematics.nbytes + w.index.nbytes
    assert stored < 2 * (20 * 3000 * 7 * 4) + len(w) * 16  # far below len(w)·512·4·4 bytes
    x, y = w.gather(rng.integers(0, len(w), size=256))
    assert x.shape == (256, 512, 4) and y.shape == (256, 1, 3)
