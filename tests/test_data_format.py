"""flapinv's own .npz: round trip, byte-identical output, pickle-free, one-line errors."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from flapinv.data import Dataset, Event, load_npz, save_dataset
from flapinv.data.npz_format import _npy_bytes, _zip_info
from flapinv.errors import DataFormatError


def make_dataset(seed: int = 0, n_events: int = 3) -> Dataset:
    rng = np.random.default_rng(seed)
    events = [
        Event(
            rng.normal(size=(20 + 7 * i, 4)),
            rng.normal(size=(20 + 7 * i, 3)),
            params={"f_hz": 10.0 + i, "amp": [0.5, 0.25], "name": f"ev{i}", "np_int": np.int64(i)},
        )
        for i in range(n_events)
    ]
    return Dataset(
        name="unit-φθψ",
        fs=5000.0,
        force_channels=["F1", "F2", "F3", "F4"],
        force_units=["N"] * 4,
        events=events,
        provenance={"source": "test", "sha256": "0" * 64},
    )


def rewrite(path: Path, out: Path, change: dict[str, np.ndarray | None]) -> None:
    """Copy a dataset file, replacing (array) or dropping (None) members."""
    with zipfile.ZipFile(path) as zf:
        members = {n[:-4]: np.load(io.BytesIO(zf.read(n)), allow_pickle=False) for n in zf.namelist()}
    for key, value in change.items():
        if value is None:
            members.pop(key)
        else:
            members[key] = value
    with zipfile.ZipFile(out, "w") as zf:
        for key, value in members.items():
            zf.writestr(_zip_info(f"{key}.npy"), _npy_bytes(value))


def test_round_trip_preserves_everything(tmp_path: Path) -> None:
    ds = make_dataset()
    path = save_dataset(ds, tmp_path / "d.npz")
    back = load_npz(path)
    assert back.name == ds.name and back.fs == ds.fs
    assert back.force_channels == ds.force_channels and back.force_units == ds.force_units
    assert back.kinematic_channels == ["stroke", "elevation", "pitch"]
    assert back.provenance == ds.provenance
    assert len(back) == len(ds)
    for a, b in zip(ds.events, back.events):
        np.testing.assert_array_equal(a.forces, b.forces)
        np.testing.assert_array_equal(a.kinematics, b.kinematics)
        assert b.forces.dtype == np.float32
    assert back.events[2].params == {"f_hz": 12.0, "amp": [0.5, 0.25], "name": "ev2", "np_int": 2}


def test_identical_content_gives_identical_bytes(tmp_path: Path) -> None:
    a = save_dataset(make_dataset(), tmp_path / "a.npz")
    b = save_dataset(make_dataset(), tmp_path / "sub" / "b.npz")
    assert a.read_bytes() == b.read_bytes()
    c = save_dataset(make_dataset(seed=1), tmp_path / "c.npz")
    assert c.read_bytes() != a.read_bytes()


def test_file_is_a_plain_pickle_free_npz(tmp_path: Path) -> None:
    path = save_dataset(make_dataset(), tmp_path / "d.npz")
    with np.load(path, allow_pickle=False) as z:
        assert set(z.files) == {"forces", "kinematics", "offsets", "metadata"}
        assert z["metadata"].dtype.kind == "U"
        assert z["offsets"].dtype == np.int64
        assert z["offsets"].tolist() == [0, 20, 47, 81]
        meta = json.loads(str(z["metadata"]))
    assert meta["format_version"] == 1 and len(meta["event_params"]) == 3
    with zipfile.ZipFile(path) as zf:
        assert all(info.date_time == (1980, 1, 1, 0, 0, 0) for info in zf.infolist())


def test_save_is_atomic_and_leaves_no_temp_files(tmp_path: Path) -> None:
    target = tmp_path / "d.npz"
    target.write_bytes(b"old")
    bad = make_dataset()
    bad.events[0].params = {"x": object()}
    with pytest.raises(DataFormatError, match="JSON"):
        save_dataset(bad, target)
    assert target.read_bytes() == b"old"
    save_dataset(make_dataset(), target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz"]


def one_line_error(path: Path, *match: str) -> str:
    with pytest.raises(DataFormatError) as info:
        load_npz(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg
    for m in match:
        assert m in msg, msg
    return msg


def test_missing_and_not_a_zip(tmp_path: Path) -> None:
    one_line_error(tmp_path / "nope.npz", "not found")
    junk = tmp_path / "junk.npz"
    junk.write_text("hello")
    one_line_error(junk, "not a zip")
    plain = tmp_path / "plain.npz"
    np.savez(plain, forces=np.zeros((3, 4), np.float32))
    one_line_error(plain, "missing arrays", "kinematics", "save_dataset")


def test_truncated_and_corrupt_zip(tmp_path: Path) -> None:
    good = save_dataset(make_dataset(), tmp_path / "good.npz").read_bytes()
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(good[: len(good) // 2])
    one_line_error(trunc)
    corrupt = tmp_path / "corrupt.npz"
    data = bytearray(good)
    for i in range(60, 200):
        data[i] ^= 0xFF
    corrupt.write_bytes(bytes(data))
    one_line_error(corrupt, "corrupt")


def test_object_array_is_refused_without_unpickling(tmp_path: Path) -> None:
    src = save_dataset(make_dataset(), tmp_path / "d.npz")
    out = tmp_path / "obj.npz"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w") as zout:
        for name in zin.namelist():
            if name == "metadata.npy":
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
                zout.writestr(name, buf.getvalue())
            else:
                zout.writestr(name, zin.read(name))
    one_line_error(out, "corrupt")


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"forces": np.zeros((81, 4), np.float64)}, "'forces' is float64"),
        ({"forces": np.zeros((81, 5), np.float32)}, "forces have shape (81, 5), expected [ΣT, 4]"),
        ({"kinematics": np.zeros((81, 2), np.float32)}, "kinematics have shape (81, 2), expected [ΣT, 3]"),
        ({"kinematics": np.zeros((80, 3), np.float32)}, "81 force samples but 80"),
        ({"offsets": np.array([0, 20, 47, 81], np.int32)}, "'offsets' is int32"),
        ({"offsets": np.array([0, 47, 20, 81], np.int64)}, "increase strictly"),
        ({"offsets": np.array([1, 20, 47, 81], np.int64)}, "start at 0"),
        ({"offsets": np.array([0, 20, 47, 80], np.int64)}, "end at 80"),
        ({"offsets": np.array([0, 20, 81], np.int64)}, "2 events"),
        ({"metadata": np.array("{not json")}, "not valid JSON"),
        ({"metadata": np.array('{"name": "x"}')}, "metadata lacks"),
        ({"metadata": None}, "missing arrays metadata"),
    ],
)
def test_malformed_members(tmp_path: Path, change: dict, match: str) -> None:
    src = save_dataset(make_dataset(), tmp_path / "d.npz")
    bad = tmp_path / "bad.npz"
    rewrite(src, bad, change)
    one_line_error(bad, match)


@pytest.mark.parametrize("key", ["forces", "kinematics"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_nan_inf_names_the_event(tmp_path: Path, key: str, value: float) -> None:
    src = save_dataset(make_dataset(), tmp_path / "d.npz")
    with np.load(src) as z:
        array = z[key].copy()
    array[30, 1] = value  # row 30 lies in event 1 (rows 20..46)
    bad = tmp_path / "bad.npz"
    rewrite(src, bad, {key: array})
    one_line_error(bad, f"'{key}' of event 1", "NaN or Inf")


def test_newer_format_version_asks_to_upgrade(tmp_path: Path) -> None:
    src = save_dataset(make_dataset(), tmp_path / "d.npz")
    with np.load(src) as z:
        meta = json.loads(str(z["metadata"]))
    meta["format_version"] = 99
    bad = tmp_path / "bad.npz"
    rewrite(src, bad, {"metadata": np.array(json.dumps(meta))})
    one_line_error(bad, "upgrade flapinv")


def test_atomic_writes_get_normal_file_permissions(tmp_path) -> None:
    import os
    import stat

    from flapinv.atomic import write_text_atomic

    path = tmp_path / "x.json"
    write_text_atomic(path, "{}")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
