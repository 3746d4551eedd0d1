"""The wing characterization file: an exact round trip, the committed HIL fixtures' copies equal a
fresh sweep, and a file swept for another vehicle or model is refused."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from flapinv.controller.characterization import (
    ARRAYS,
    TrainingRanges,
    check_matches,
    read_characterization,
    write_characterization,
)
from flapinv.controller.sim.characterize import vehicle_characterization
from flapinv.controller.vehicle import pair_vehicle
from flapinv.errors import FlapinvError

FIXTURES = Path(__file__).resolve().parents[1] / "hil_fixtures"


@pytest.fixture(scope="module")
def swept():
    return vehicle_characterization(pair_vehicle(), TrainingRanges.from_provenance(None))


def test_written_file_reads_back_bit_for_bit(swept, tmp_path: Path) -> None:
    path = tmp_path / "characterization.json"
    write_characterization(path, swept)
    back = read_characterization(path, "fix")
    assert (back.flap_hz, back.bw_k, back.wing) == (swept.flap_hz, swept.bw_k, swept.wing)
    for name in ARRAYS:
        assert np.array_equal(getattr(back, name), getattr(swept, name)), name


@pytest.mark.parametrize("fixture", ["hover", "step-roll", "gust"])
def test_committed_fixture_characterization_is_the_current_sweep(swept, fixture: str) -> None:
    """The fixtures' file is what the sweep gives today (else: bash hil_fixtures/regenerate.sh)."""
    committed = read_characterization(FIXTURES / fixture / "characterization.json", "fix")
    for name in ARRAYS:
        assert np.array_equal(getattr(committed, name), getattr(swept, name)), name


def test_a_file_for_another_frequency_or_amplitude_range_is_refused(swept) -> None:
    ranges = TrainingRanges.from_provenance(None)
    check_matches(swept, pair_vehicle(), ranges, "f.json", "fix")
    with pytest.raises(FlapinvError, match=r"f\.json: field 'flap_hz'/'bw_k' is 12\.0 Hz.*at 14\.0 Hz, K=0\.5; fix"):
        check_matches(swept, pair_vehicle(flap_hz=14.0), ranges, "f.json", "fix")
    narrow = dataclasses.replace(ranges, stroke_amplitude=(ranges.stroke_amplitude[0], 0.9))
    with pytest.raises(FlapinvError, match=r"field 'amplitudes' spans 30–60°, but the model was trained on 30–51"):
        check_matches(swept, pair_vehicle(), narrow, "f.json", "fix")
    outside = dataclasses.replace(ranges, freq_hz=(13.0, 20.0))
    with pytest.raises(FlapinvError, match="outside the training data"):
        check_matches(swept, pair_vehicle(), outside, "f.json", "fix")
