"""Bundled Bayiz & Cheng kinematics (hash-checked loading) and the oil-bayiz builder."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from flapinv.digest import sha256_file
from flapinv.errors import DataFormatError
from flapinv.sim import bayiz_kinematics as bk
from flapinv.sim.oil_bayiz import OilBayizConfig, build, draw_rig_parameters, simulate_loads


def test_bundled_file_loads_with_its_hash() -> None:
    kin = bk.load_bayiz_kinematics()
    assert kin.shape == (548, 470, 3) and kin.dtype == np.float32 and kin.flags.c_contiguous
    assert sha256_file(bk.ASSET_PATH) == bk.SHA256
    assert np.abs(kin).max() < 2.0  # radians


def test_hash_mismatch_names_the_file_and_both_hashes(tmp_path: Path) -> None:
    data = bytearray(bk.ASSET_PATH.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "kin.pt"
    bad.write_bytes(bytes(data))
    actual = sha256_file(bad)
    with pytest.raises(DataFormatError) as err:
        bk.load_bayiz_kinematics(bad)
    msg = str(err.value)
    assert str(bad) in msg and bk.SHA256 in msg and actual in msg and "reinstall" in msg
    assert "\n" not in msg


def test_truncated_file_is_a_data_format_error(tmp_path: Path) -> None:
    short = tmp_path / "short.pt"
    short.write_bytes(bk.ASSET_PATH.read_bytes()[:1000])
    with pytest.raises(DataFormatError, match="short.pt"):
        bk.load_bayiz_kinematics(short)  # caught by the hash
    with pytest.raises(DataFormatError, match="short.pt.*truncated"):
        bk.load_bayiz_kinematics(short, expected_sha256=None)  # caught by torch.load


def test_non_tensor_and_wrong_shape_and_missing(tmp_path: Path) -> None:
    obj = tmp_path / "dict.pt"
    torch.save({"ds_pos": torch.zeros(2, 3, 3)}, obj)
    with pytest.raises(DataFormatError, match=r"dict\.pt.*not a tensor"):
        bk.load_bayiz_kinematics(obj, expected_sha256=None)
    flat = tmp_path / "flat.pt"
    torch.save(torch.zeros(5, 4), flat)
    with pytest.raises(DataFormatError, match=r"flat\.pt.*shape \(5, 4\)"):
        bk.load_bayiz_kinematics(flat, expected_sha256=None)
    with pytest.raises(DataFormatError, match="missing.pt.*not found"):
        bk.load_bayiz_kinematics(tmp_path / "missing.pt")


@pytest.fixture(scope="module")
def small():
    return build(OilBayizConfig(n_trajectories=6), seed=5)


def test_small_build_structure_and_provenance(small) -> None:
    ds = small
    assert ds.name == "oil-bayiz" and ds.fs == 25.0 and len(ds) == 6
    assert ds.force_channels == ["F_normal", "F_chord", "M_x", "M_y", "M_z"]
    assert ds.force_units == ["N", "N", "N·mm", "N·mm", "N·mm"]
    kin = bk.load_bayiz_kinematics()
    for i, ev in enumerate(ds.events):
        assert ev.forces.shape == (470, 5) and ev.kinematics.shape == (470, 3)
        assert np.array_equal(ev.kinematics, kin[i])  # (stroke, deviation, rotation) → (φ, θ, ψ)
    prov = ds.provenance
    assert prov["doi"] == "10.1098/rsif.2021.0222" and prov["data_doi"] == "10.17632/cjj6y9ryms.1"
    assert prov["kinematics_sha256"] == bk.SHA256 and "simulated" in prov["forces"]
    assert prov["published_split"] == {"train": list(range(6)), "test": []}
    json.dumps(prov)
    json.dumps([e.params for e in ds.events])
    # Loads at Bayiz & Cheng's scale: forces O(0.1–1) N, moments O(10–100) N·mm (docs/physics.md §4.3).
    f = np.stack([e.forces for e in ds.events])
    assert 0.03 < np.abs(f[..., 0]).mean() < 1.0
    assert 3.0 < np.abs(f[..., 3]).mean() < 100.0


def test_same_seed_same_arrays_other_seed_different(small) -> None:
    again = build(OilBayizConfig(n_trajectories=6), seed=5)
    other = build(OilBayizConfig(n_trajectories=6), seed=6)
    assert all(np.array_equal(a.forces, b.forces) for a, b in zip(small.events, again.events))
    assert not any(np.array_equal(a.forces, b.forces) for a, b in zip(small.events, other.events))


def clean_cfg() -> OilBayizConfig:
    return OilBayizConfig().without_noise()


def test_mirrored_kinematics_mirror_the_wing_frame_loads() -> None:
    # Reflection y → −y maps (φ, θ, ψ) → (−φ, θ, −ψ); in the wing frame (normal, chord→LE, span)
    # the normal force and the moments about the chord and span axes flip, the rest stays.
    kin = bk.load_bayiz_kinematics()[:4].astype(np.float64)
    mirrored = kin * np.array([-1.0, 1.0, -1.0])
    cfg = clean_cfg()
    rig = draw_rig_parameters(cfg, 1)
    assert rig["wake_amplitude"] > 0
    a = simulate_loads(kin, 25.0, cfg, rig)
    b = simulate_loads(mirrored, 25.0, cfg, rig)
    sign = np.array([-1.0, 1.0, 1.0, -1.0, -1.0])
    assert np.allclose(b, sign * a, atol=1e-9 * np.abs(a).max())


def test_fluid_density_scales_the_loads_linearly() -> None:
    kin = bk.load_bayiz_kinematics()[:3]
    cfg = clean_cfg()
    rig = draw_rig_parameters(cfg, 2)
    a = simulate_loads(kin, 25.0, cfg, rig)
    b = simulate_loads(kin, 25.0, dataclasses.replace(cfg, rho=2 * cfg.rho), rig)
    assert np.allclose(b, 2 * a, rtol=1e-9, atol=1e-12)


def test_constant_angles_give_no_load() -> None:
    kin = np.broadcast_to(np.array([0.3, -0.1, 0.5]), (2, 470, 3)).copy()
    loads = simulate_loads(kin, 25.0, clean_cfg(), draw_rig_parameters(clean_cfg(), 0))
    assert np.abs(loads).max() < 1e-12


def test_rig_parameters_are_shared_and_recorded(small) -> None:
    rig = small.provenance["rig_parameters"]
    assert all(ev.params["c_rd"] == rig["c_rd"] for ev in small.events)
    lo, hi = OilBayizConfig().c_rd
    assert lo <= rig["c_rd"] <= hi
