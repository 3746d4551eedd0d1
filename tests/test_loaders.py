"""Loaders for the published formats: small files in each format, exact channel remaps, errors."""

from __future__ import annotations

import hashlib
import pickle
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
import torch

from flapinv.data import load_dataset, save_dataset
from flapinv.data.loaders import OIL_FORCE_CHANNELS, OIL_FORCE_UNITS
from flapinv.errors import DataFormatError, FlapinvError

RNG_SEED = 1234
LENGTHS = [12, 17, 9]


def clean_lists() -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """The paper's lists: forces [T_i, 4]; kinematics columns = (θ, φ, ψ) encoded 1, 2, 3 + t/1000."""
    g = torch.Generator().manual_seed(RNG_SEED)
    forces = [torch.randn(n, 4, generator=g, dtype=torch.float64) for n in LENGTHS]
    kin = []
    for n in LENGTHS:
        t = torch.arange(n, dtype=torch.float64)[:, None] / 1000
        kin.append(torch.tensor([[1.0, 2.0, 3.0]], dtype=torch.float64) + t)  # θ=1, φ=2, ψ=3
    return forces, kin


def stacked(n: int = 4, t: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Stacked [N, T, 5] forces, [N, T, 3] kinematics (φ, θ, ψ) = event·100 + channel·10 + t/100."""
    rng = np.random.default_rng(RNG_SEED)
    forces = rng.normal(size=(n, t, 5)).astype(np.float32)
    e, s, c = np.meshgrid(np.arange(n), np.arange(t), np.arange(3), indexing="ij")
    kin = (e * 100 + c * 10 + s / 100).astype(np.float32)
    return forces, kin


def one_line(exc_info: pytest.ExceptionInfo, *parts: str) -> None:
    msg = str(exc_info.value)
    assert "\n" not in msg, msg
    for p in parts:
        assert p in msg, msg


# ------------------------------------------------------------------ (a) the paper's lists


def test_clean_lists_remap_theta_phi_psi(tmp_path: Path) -> None:
    forces, kin = clean_lists()
    torch.save(forces, tmp_path / "forces_clean.pt")
    torch.save(kin, tmp_path / "kinematics_clean.pt")
    for path in (tmp_path, tmp_path / "forces_clean.pt", tmp_path / "kinematics_clean.pt"):
        ds = load_dataset(path)
        assert ds.fs == 5000.0 and ds.name == "clean"
        assert ds.force_channels == ["F1", "F2", "F3", "F4"] and ds.force_units == ["N"] * 4
        assert [e.n_samples for e in ds.events] == LENGTHS
        for ev, f, k in zip(ds.events, forces, kin):
            np.testing.assert_array_equal(ev.forces, f.numpy().astype(np.float32))
            t = np.arange(ev.n_samples, dtype=np.float32) / 1000
            np.testing.assert_allclose(ev.kinematics[:, 0], 2 + t, rtol=0, atol=1e-6)  # φ
            np.testing.assert_allclose(ev.kinematics[:, 1], 1 + t, rtol=0, atol=1e-6)  # θ
            np.testing.assert_allclose(ev.kinematics[:, 2], 3 + t, rtol=0, atol=1e-6)  # ψ
            np.testing.assert_array_equal(ev.kinematics, k.numpy()[:, [1, 0, 2]].astype(np.float32))
    prov = ds.provenance
    assert prov["format"] == "paper-lists"
    digest = hashlib.sha256((tmp_path / "forces_clean.pt").read_bytes()).hexdigest()
    assert prov["source_files"][0] == {
        "file": "forces_clean.pt",
        "bytes": (tmp_path / "forces_clean.pt").stat().st_size,
        "sha256": digest,
    }
    assert prov["source_files"][1]["file"] == "kinematics_clean.pt"


def test_fs_and_name_override(tmp_path: Path) -> None:
    forces, kin = clean_lists()
    torch.save(forces, tmp_path / "forces_clean.pt")
    torch.save(kin, tmp_path / "kinematics_clean.pt")
    ds = load_dataset(tmp_path, fs=1000, name="mine")
    assert ds.fs == 1000.0 and ds.name == "mine"
    with pytest.raises(FlapinvError, match="positive sampling rate"):
        load_dataset(tmp_path, fs=-5)


def test_loaded_dataset_round_trips_through_npz(tmp_path: Path) -> None:
    forces, kin = clean_lists()
    torch.save(forces, tmp_path / "forces_clean.pt")
    torch.save(kin, tmp_path / "kinematics_clean.pt")
    ds = load_dataset(tmp_path / "forces_clean.pt")
    out = save_dataset(ds, tmp_path / "npz" / "clean.npz")
    back = load_dataset(out)
    assert back.provenance == ds.provenance
    for a, b in zip(ds.events, back.events):
        np.testing.assert_array_equal(a.kinematics, b.kinematics)
    assert load_dataset(tmp_path / "npz").name == "clean"
    assert load_dataset(out, fs=10.0).fs == 10.0


@pytest.mark.parametrize(
    ("mutate", "parts"),
    [
        (lambda f, k: (f, k[:2]), ["3 force events but kinematics_clean.pt has 2"]),
        (lambda f, k: (f, [k[0][:-1]] + k[1:]), ["event 0 has 12 force samples but", "11"]),
        (
            lambda f, k: ([f[0][:, :3]] + f[1:], k),
            ["forces_clean.pt", "event 0 forces have shape (12, 3)", "expected [T_i, 4]"],
        ),
        (lambda f, k: (f, [k[0][:, :2]] + k[1:]), ["kinematics_clean.pt", "expected [T_i, 3]"]),
        (lambda f, k: ([f[0].clone().fill_(float("nan"))] + f[1:], k), ["event 0", "NaN or Inf"]),
        (lambda f, k: (f, [k[0], k[1].clone().fill_(float("inf")), k[2]]), ["event 1", "NaN or Inf"]),
        (lambda f, k: (f, [k[0].to(torch.complex64)] + k[1:]), ["complex"]),
        (lambda f, k: (f, [k[0][None]] + k[1:]), ["item 0 has shape (1, 12, 3)"]),
        (lambda f, k: (f, torch.stack([x[:9] for x in k])), ["same layout"]),
    ],
)
def test_clean_lists_bad_input(tmp_path: Path, mutate, parts: list[str]) -> None:
    forces, kin = mutate(*clean_lists())
    torch.save(forces, tmp_path / "forces_clean.pt")
    torch.save(kin, tmp_path / "kinematics_clean.pt")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path)
    one_line(info, *parts)


def test_tensor_file_errors(tmp_path: Path) -> None:
    forces, kin = clean_lists()
    torch.save(forces, tmp_path / "forces_clean.pt")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path / "forces_clean.pt")
    one_line(info, "partner file kinematics_clean.pt not found")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path)
    one_line(info, "partner file kinematics_clean.pt not found")

    good = (tmp_path / "forces_clean.pt").read_bytes()
    torch.save(kin, tmp_path / "kinematics_clean.pt")
    (tmp_path / "forces_clean.pt").write_bytes(good[: len(good) // 2])
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path)
    one_line(info, "forces_clean.pt", "truncated")

    torch.save({"forces": forces}, tmp_path / "forces_clean.pt")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path)
    one_line(info, "holds a dict")

    torch.save([1, 2, 3], tmp_path / "forces_clean.pt")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path)
    one_line(info, "item 0 is a int")


class Sneaky:
    """Unpickling this would run code: the loader must refuse instead."""

    def __reduce__(self):
        return (Path("/").joinpath, ("should-not-run",))


def test_pickled_objects_are_never_loaded(tmp_path: Path) -> None:
    _, kin = clean_lists()
    torch.save([Sneaky()], tmp_path / "forces_clean.pt", pickle_module=pickle)
    torch.save(kin, tmp_path / "kinematics_clean.pt")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path)
    one_line(info, "holds something other than tensors")


# ------------------------------------------------------------------ (b) stacked tensors


def test_stacked_prssm_keeps_order(tmp_path: Path) -> None:
    forces, kin = stacked()
    torch.save(torch.from_numpy(forces), tmp_path / "forces_prssm.pt")
    # Fortran-ordered tensor like the published kinematics_prssm.pt
    kin_f = torch.from_numpy(np.asfortranarray(kin))
    assert not kin_f.is_contiguous()
    torch.save(kin_f, tmp_path / "kinematics_prssm.pt")
    ds = load_dataset(tmp_path / "kinematics_prssm.pt")
    assert ds.fs == 25.0 and ds.name == "prssm" and len(ds) == 4
    assert ds.force_channels == OIL_FORCE_CHANNELS and ds.force_units == OIL_FORCE_UNITS
    assert ds.force_units == ["N", "N", "N·mm", "N·mm", "N·mm"]
    for i, ev in enumerate(ds.events):
        np.testing.assert_array_equal(ev.forces, forces[i])
        np.testing.assert_array_equal(ev.kinematics, kin[i])
        assert ev.kinematics[3, 1] == np.float32(i * 100 + 10 + 0.03)
    assert ds.provenance["format"] == "stacked"
    assert "published_split" not in ds.provenance


def test_stacked_with_548_events_records_bayiz_split(tmp_path: Path) -> None:
    forces, kin = stacked(n=548, t=3)
    torch.save(torch.from_numpy(forces), tmp_path / "forces_prssm.pt")
    torch.save(torch.from_numpy(kin), tmp_path / "kinematics_prssm.pt")
    split = load_dataset(tmp_path).provenance["published_split"]
    assert split["train"] == list(range(512)) and split["test"] == list(range(512, 548))


@pytest.mark.parametrize(
    ("forces_shape", "kin_shape", "parts"),
    [
        ((4, 10, 4), (4, 10, 3), ["expected [N, T, 5]"]),
        ((4, 10, 5), (4, 10, 2), ["expected [N, T, 3]"]),
        ((4, 10, 5), (3, 10, 3), ["4 force events but 3 kinematic events"]),
        ((4, 10, 5), (4, 9, 3), ["10 force samples but 9 kinematic samples"]),
    ],
)
def test_stacked_bad_shapes(tmp_path: Path, forces_shape, kin_shape, parts) -> None:
    torch.save(torch.zeros(forces_shape), tmp_path / "forces_prssm.pt")
    torch.save(torch.zeros(kin_shape), tmp_path / "kinematics_prssm.pt")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path)
    one_line(info, "_prssm.pt", *parts)


def test_stacked_nan_names_event(tmp_path: Path) -> None:
    forces, kin = stacked()
    kin[2, 5, 0] = np.nan
    torch.save(torch.from_numpy(forces), tmp_path / "forces_prssm.pt")
    torch.save(torch.from_numpy(kin), tmp_path / "kinematics_prssm.pt")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path)
    one_line(info, "kinematics_prssm.pt", "event 2", "NaN or Inf")


# ------------------------------------------------------------------ (c) Bayiz & Cheng .mat


def test_mat_v5(tmp_path: Path) -> None:
    forces, kin = stacked()
    path = tmp_path / "flapping_wing_aerodynamics.mat"
    variables = {"ds_pos": kin.astype(np.float64), "ds_y_raw": forces.astype(np.float64)}
    scipy.io.savemat(path, {**variables, "ds_u": np.zeros((4, 10, 7))})
    ds = load_dataset(tmp_path)
    assert ds.fs == 25.0 and ds.name == "flapping_wing_aerodynamics"
    assert ds.provenance["format"] == "bayiz-mat-v5"
    assert ds.force_channels == OIL_FORCE_CHANNELS
    for i, ev in enumerate(ds.events):
        np.testing.assert_array_equal(ev.forces, forces[i])
        np.testing.assert_array_equal(ev.kinematics, kin[i])


def write_mat73(path: Path, variables: dict[str, np.ndarray], header: bool = True) -> None:
    """An HDF5 file laid out as MATLAB v7.3 writes it: column-major, so axes reversed."""
    with h5py.File(path, "w", userblock_size=512 if header else 0) as hf:
        for key, value in variables.items():
            dset = hf.create_dataset(key, data=np.ascontiguousarray(value.T))
            dset.attrs["MATLAB_class"] = np.bytes_(b"double")
    if header:
        text = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Thu Jan  1 00:00:00 1970 HDF5 schema 1.00 ."
        block = text.ljust(116, b" ") + b"\x00" * 8 + b"\x00\x02IM"
        with open(path, "r+b") as fh:
            fh.write(block.ljust(512, b"\x00"))


@pytest.mark.parametrize("header", [True, False])
def test_mat_v73_reverses_axes(tmp_path: Path, header: bool) -> None:
    forces, kin = stacked(n=3, t=7)
    path = tmp_path / "flapping_wing_aerodynamics.mat"
    write_mat73(path, {"ds_pos": kin.astype(np.float64), "ds_y_raw": forces.astype(np.float64)}, header)
    with h5py.File(path, "r") as hf:
        assert hf["ds_pos"].shape == (3, 7, 3) and hf["ds_y_raw"].shape == (5, 7, 3)
    if header:
        assert path.read_bytes()[:10] == b"MATLAB 7.3"
    ds = load_dataset(path)
    assert ds.provenance["format"] == "bayiz-mat-v7.3"
    assert len(ds) == 3 and ds.events[0].n_samples == 7
    for i, ev in enumerate(ds.events):
        np.testing.assert_array_equal(ev.forces, forces[i])
        np.testing.assert_array_equal(ev.kinematics, kin[i])


def test_plain_hdf5_mat_is_read_as_is(tmp_path: Path) -> None:
    forces, kin = stacked(n=2, t=6)
    path = tmp_path / "python_written.mat"
    with h5py.File(path, "w") as hf:
        hf["ds_pos"] = kin
        hf["ds_y_raw"] = forces
    ds = load_dataset(path)
    np.testing.assert_array_equal(ds.events[1].kinematics, kin[1])


def test_mat_errors(tmp_path: Path) -> None:
    forces, kin = stacked()
    missing = tmp_path / "m1.mat"
    scipy.io.savemat(missing, {"ds_pos": kin.astype(np.float64), "other": np.ones(2)})
    with pytest.raises(DataFormatError) as info:
        load_dataset(missing)
    one_line(info, "m1.mat", "missing variable(s) ds_y_raw", "found: ds_pos, other")

    missing73 = tmp_path / "m2.mat"
    write_mat73(missing73, {"ds_y_raw": forces.astype(np.float64)})
    with pytest.raises(DataFormatError) as info:
        load_dataset(missing73)
    one_line(info, "m2.mat", "missing variable(s) ds_pos")

    wrong = tmp_path / "m3.mat"
    scipy.io.savemat(wrong, {"ds_pos": kin[:, :, :2].astype(float), "ds_y_raw": forces.astype(float)})
    with pytest.raises(DataFormatError) as info:
        load_dataset(wrong)
    one_line(info, "m3.mat (ds_pos)", "expected [N, T, 3]")

    trunc = tmp_path / "m4.mat"
    scipy.io.savemat(trunc, {"ds_pos": kin.astype(np.float64), "ds_y_raw": forces.astype(np.float64)})
    data = trunc.read_bytes()
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataFormatError) as info:
        load_dataset(trunc)
    one_line(info, "m4.mat", "truncated")

    text = tmp_path / "m5.mat"
    text.write_text("not a mat file at all, just some text " * 10)
    with pytest.raises(DataFormatError) as info:
        load_dataset(text)
    one_line(info, "m5.mat")

    nan = tmp_path / "m6.mat"
    f = forces.astype(np.float64)
    f[1, 0, 4] = np.inf
    scipy.io.savemat(nan, {"ds_pos": kin.astype(np.float64), "ds_y_raw": f})
    with pytest.raises(DataFormatError) as info:
        load_dataset(nan)
    one_line(info, "m6.mat (ds_y_raw)", "event 1", "NaN or Inf")


# ------------------------------------------------------------------ dispatch


def test_dispatch_errors(tmp_path: Path) -> None:
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path / "missing.npz")
    one_line(info, "no such file")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path)
    one_line(info, "no dataset found")
    (tmp_path / "data.csv").write_text("1,2")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path / "data.csv")
    one_line(info, "unknown dataset file type '.csv'")
    forces, kin = clean_lists()
    torch.save(forces, tmp_path / "weird.pt")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path / "weird.pt")
    one_line(info, "cannot tell which file pairs")
    for tag in ("clean", "other"):
        torch.save(forces, tmp_path / f"forces_{tag}.pt")
        torch.save(kin, tmp_path / f"kinematics_{tag}.pt")
    with pytest.raises(DataFormatError) as info:
        load_dataset(tmp_path)
    one_line(info, "several datasets", "forces_clean.pt", "forces_other.pt")
    assert load_dataset(tmp_path / "forces_other.pt").name == "other"


def test_real_published_kinematics_file(tmp_path: Path) -> None:
    """The redistributed kinematics_prssm.pt (Bayiz & Cheng ds_pos) loads with stand-in forces."""
    asset = Path(__file__).resolve().parents[1] / "flapinv" / "assets" / "bayiz2021_kinematics.pt"
    if not asset.is_file():
        pytest.skip("bayiz2021_kinematics.pt asset not present")
    (tmp_path / "kinematics_prssm.pt").write_bytes(asset.read_bytes())
    torch.save(torch.zeros(548, 470, 5), tmp_path / "forces_prssm.pt")
    ds = load_dataset(tmp_path)
    assert len(ds) == 548 and ds.events[0].kinematics.shape == (470, 3)
    ref = torch.load(asset, weights_only=True)
    np.testing.assert_array_equal(ds.events[100].kinematics, ref[100].numpy())
    stroke_range = max(float(np.abs(e.kinematics[:, 0]).max()) for e in ds.events)
    assert 1.5 < stroke_range < 1.6  # stroke ±1.555 rad stays in column 0
    assert ds.provenance["source_files"][1]["sha256"] == (
        "ab298181cc3bef176a9967f34642a05b1e31b28647a63ffff3bcb28d5bdbae27"
    )
    assert len(ds.provenance["published_split"]["test"]) == 36
