"""Real-time replay with the bridge in its own process: same answers as the golden ones, numeric
libraries pinned to one thread, no lost setpoints; a bridge process that cannot start is one line."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from flapinv.errors import FlapinvError
from flapinv.mavlink_bridge.hil import replay as replay_mod
from flapinv.mavlink_bridge.hil.replay import ReplayOptions, replay

FIXTURES = Path(__file__).resolve().parents[1] / "hil_fixtures"


@pytest.mark.slow
def test_realtime_replay_runs_the_bridge_in_its_own_pinned_process() -> None:
    s = replay(FIXTURES / "step-roll", ReplayOptions(lockstep=False, rate=1.0, duration_s=3.0, profile=True))
    assert s["ok"] and s["golden"]["differences"] == [] and s["missing_commands"] == 0
    assert s["lost_setpoints"] == 0 and s["setpoints_sent"] == s["bridge"]["setpoints"] > 100
    assert len(s["latencies_ms"]) == s["latency_ms"]["n"] == s["bridge"]["setpoints"]
    child = s["bridge_process"]
    assert set(child["threads_env"].values()) == {"1"}
    assert child["allocator"].startswith("generated C") or child["allocator"] == "CasADi DAQP"
    assert child["inference"] == ("c" if shutil.which("gcc") else "onnxruntime")  # the fixture's MCU model: auto
    assert "mav-loop" in {k.split("#")[0] for k in child["thread_cpu_s"]}
    assert child["stages_us"]["control"]["n"] == s["bridge"]["commands"]
    assert set(child["gc"]) == {"collections", "max_ms", "total_ms"} and child["process_cpu_s"] > 0
    own = child["setpoint_us"]  # the bridge's own time per answered setpoint, in its process
    assert own["processing"]["n"] == own["queued"]["n"] == own["read_to_sent"]["n"] == s["bridge"]["commands"]
    assert own["read_to_sent"]["max"] >= own["processing"]["max"] > 0 and own["processing_cpu"]["n"] > 100
    cache = child["inference_cache"]
    assert cache["hits"] + cache["misses"] >= 16 * s["bridge"]["commands"]  # 2 wings × 8 phases per setpoint


@pytest.mark.slow
def test_a_bridge_process_that_cannot_start_is_a_one_line_error(monkeypatch) -> None:
    def start(spec, timeout_s=300.0):
        spec = dict(spec, vehicle="no-such-vehicle")
        return original(spec, timeout_s)

    original = replay_mod._start_bridge
    monkeypatch.setattr(replay_mod, "_start_bridge", start)
    with pytest.raises(FlapinvError, match="the bridge process did not start") as err:
        replay(FIXTURES / "gust", ReplayOptions(lockstep=False, rate=1.0, duration_s=1.0))
    assert "\n" not in str(err.value)


def test_a_bad_model_is_refused_before_a_process_starts(tmp_path: Path) -> None:
    bad = tmp_path / "nothing"
    bad.mkdir()
    with pytest.raises(FlapinvError, match="neither a run directory"):
        replay(FIXTURES / "gust", ReplayOptions(lockstep=False, rate=1.0, duration_s=1.0, model=bad))
