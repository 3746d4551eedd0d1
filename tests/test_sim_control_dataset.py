"""bench-air-control: manoeuvre schedules, the vehicle inside its distribution, bench-air untouched."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flapinv.controller.allocation import vehicle_problem
from flapinv.controller.characterization import TrainingRanges
from flapinv.controller.sim.characterize import vehicle_characterization
from flapinv.controller.vehicle import VEHICLES, vehicle_by_name
from flapinv.errors import FlapinvError
from flapinv.sim import bench_air as ba
from flapinv.sim.kinematics import stroke_command
from flapinv.sim.registry import DATASET_NAMES, dataset_config

DEG = math.pi / 180.0


def _small() -> ba.BenchAirConfig:
    return dataclasses.replace(
        ba.control_config().without_sensor_errors(), n_events=4, min_length=1500, max_length=2500, wingbeats=(6.0, 8.0)
    )


def test_the_vehicles_fly_inside_the_control_data() -> None:
    cfg = ba.control_config()
    ranges = TrainingRanges.from_provenance(ba.config_dict(cfg))
    assert ranges.has_offsets and not TrainingRanges.from_provenance(ba.config_dict(ba.BenchAirConfig())).has_offsets
    for name in VEHICLES:
        vehicle = vehicle_by_name(name)
        assert cfg.freq_hz[0] < vehicle.flap_hz < cfg.freq_hz[1] and cfg.bw_k[0] < vehicle.bw_k < cfg.bw_k[1]
        characterization = vehicle_characterization(vehicle, ranges)
        assert cfg.stroke_amplitude == (characterization.amplitudes[0], characterization.amplitudes[-1])
        problem = vehicle_problem(vehicle, characterization)
        n = vehicle.n_wings
        assert cfg.stroke_offset[0] <= problem.lower[n:].min() and problem.upper[n:].max() <= cfg.stroke_offset[1]


def test_schedules_hold_long_segments_inside_each_event() -> None:
    cfg = ba.control_config()
    p = ba.draw_parameters(cfg, 5)
    period, duration = 1.0 / p["freq_hz"], p["length"] / cfg.fs
    assert np.all(p["length"] * p["freq_hz"] / cfg.fs >= cfg.wingbeats[0] - 1e-9)
    assert np.all((p["n_segments"] >= cfg.segments[0]) & (p["n_segments"] <= cfg.segments[1]))
    for i in range(cfg.n_events):
        c = int(p["n_segments"][i])
        starts = p["segment_start_s"][i]
        lengths = np.diff(np.r_[starts[:c], duration[i]])
        assert starts[0] == pytest.approx(cfg.ramp_cycles * period[i])
        assert np.all(lengths >= cfg.min_segment_cycles * period[i] - 1e-12)
        assert np.all(p["segment_amplitude"][i, c:] == p["segment_amplitude"][i, c - 1])
    amps, offs = p["segment_amplitude"], p["segment_offset"]
    assert amps.min() >= cfg.stroke_amplitude[0] and amps.max() <= cfg.stroke_amplitude[1]
    assert offs.min() >= cfg.stroke_offset[0] and offs.max() <= cfg.stroke_offset[1] and np.ptp(offs) > 10 * DEG
    np.testing.assert_array_equal(amps[:, 0], p["stroke_amplitude"])


def test_a_constant_schedule_is_the_plain_stroke_command() -> None:
    cfg = _small()
    p = ba.draw_parameters(cfg, 1)
    p["segment_amplitude"][:] = p["stroke_amplitude"][:, None]
    p["segment_offset"][:] = 0.0
    t = np.linspace(0.0, 0.4, 801)[:, None]
    ramp = cfg.ramp_cycles / p["freq_hz"]
    np.testing.assert_allclose(
        ba.scheduled_command(t, p, ramp, cfg.transition_cycles),
        stroke_command(t, p["freq_hz"], p["bw_k"], p["stroke_amplitude"], ramp),
        atol=1e-15,
    )


def test_the_rig_flies_each_segment_amplitude_and_offset() -> None:
    cfg = _small()
    res = ba.simulate(cfg, seed=3)
    p = res.params
    for i in range(cfg.n_events):
        f, c = p["freq_hz"][i], int(p["n_segments"][i])
        ends = np.r_[p["segment_start_s"][i, 1:c], p["length"][i] / cfg.fs]
        for j in range(c):
            t_end = ends[j]
            beat = slice(int((t_end - 1.0 / f) * cfg.fs), int(t_end * cfg.fs))
            if t_end - p["segment_start_s"][i, j] < cfg.transition_cycles / f + 1.0 / f:
                continue
            phi = res.kinematics[beat, i, 0]
            assert np.ptp(phi) == pytest.approx(p["segment_amplitude"][i, j], rel=0.08)
            assert 0.5 * (phi.max() + phi.min()) == pytest.approx(p["segment_offset"][i, j], abs=1.5 * DEG)


def test_bench_air_keeps_no_schedule_and_the_registry_names_both() -> None:
    assert "segment_start_s" not in ba.draw_parameters(ba.BenchAirConfig(), 3407)
    assert "bench-air-control" in DATASET_NAMES
    assert dataset_config("bench-air-control")["config"]["segments"] == [2, 4]
    with pytest.raises(FlapinvError, match="segments"):
        ba.BenchAirConfig(segments=(0, 2))
