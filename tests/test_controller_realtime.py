"""The real-time hot path: the generated C allocator against the CasADi reference on every solve,
batched force windows and the bound, cached onnxruntime model against plain runs."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from flapinv.controller.allocation import Allocator, c_solver, daqp_solver
from flapinv.controller.force_windows import ForceWindows
from flapinv.controller.inverse import open_model
from flapinv.controller.sim.characterize import swept_chain
from flapinv.controller.vehicle import FORCE_FS

FIXTURE_MODEL = Path(__file__).resolve().parents[1] / "hil_fixtures" / "hover" / "model.onnx"
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


class Compared:
    """A solver factory whose solvers run the generated C solver and the CasADi reference on
    every call and record the largest difference of x and the multipliers."""

    def __init__(self) -> None:
        self.solves = 0
        self.worst = 0.0
        self.status_mismatches = 0

    def __call__(self, n_vars: int, n_rows: int):
        fast, ref = c_solver(n_vars, n_rows), daqp_solver(n_vars, n_rows)

        def solve(**kw):
            a, b = fast(**kw), ref(**kw)
            self.solves += 1
            self.status_mismatches += a["success"] != b["success"]
            for key in ("x", "lam_x", "lam_a"):
                self.worst = max(self.worst, float(np.max(np.abs(a[key] - b[key]), initial=0.0)))
            return a

        return solve


def _commands(weight: float, n: int, seed: int) -> list[np.ndarray]:
    """Hover-like commands with saturating thrust and torque excursions mixed in."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        spread = 0.8 if k % 5 == 0 else 0.1
        out.append(
            np.array(
                [
                    weight * (1.0 + spread * rng.standard_normal()),
                    *(rng.standard_normal(3) * weight * 0.01 * (4.0 if k % 7 == 0 else 0.3)),
                ]
            )
        )
    return out


@needs_gcc
@pytest.mark.parametrize("vehicle", ["pair", "quad"])
def test_generated_c_allocator_equals_the_casadi_reference_on_every_solve(vehicle: str) -> None:
    chain = swept_chain(vehicle, "lookup")
    compared = Compared()
    checked, reference = Allocator(chain.problem, compared), Allocator(chain.problem, daqp_solver)
    levels = set()
    for v in _commands(chain.vehicle.weight, 300, seed=1):
        a, b = checked.solve(v), reference.solve(v)
        levels.add(a.levels)
        assert a.levels == b.levels and a.fallback == b.fallback and a.reason == b.reason
        np.testing.assert_array_equal(a.u, b.u)
    assert compared.solves >= 300 and compared.status_mismatches == 0 and compared.worst <= 1e-12
    assert levels == {1, 3} or levels == {3}
    assert checked.fallbacks == 0


@needs_gcc
@pytest.mark.parametrize("vehicle", ["pair", "quad"])
def test_the_default_allocator_solves_in_c_and_matches_the_python_reference_on_every_solve(vehicle: str) -> None:
    chain = swept_chain(vehicle, "lookup")
    fast, reference = Allocator(chain.problem), Allocator(chain.problem, daqp_solver)
    assert fast.backend.startswith("generated C") and "checks in C" in fast.backend
    assert chain.allocator.backend == fast.backend
    levels = []
    for v in _commands(chain.vehicle.weight, 400, seed=3):
        a, b = fast.solve(v), reference.solve(v)
        levels.append(a.levels)
        assert (a.levels, a.fallback, a.reason) == (b.levels, b.fallback, b.reason)
        # g is summed in another order in C; the level-2 QP (equality band 2.5e-7 wide) turns
        # that last-bit difference into up to ~1e-10 of the answer, far below every check tolerance
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(a.saturated, b.saturated)
    assert 1 in levels or vehicle == "pair"
    assert 3 in levels


@needs_gcc
def test_the_c_checks_catch_an_answer_outside_the_bounds() -> None:
    chain = swept_chain("pair", "lookup")
    alloc = Allocator(chain.problem)
    alloc._step._prob.tol_bound = -1.0  # every answer now "violates" the bounds by more than the tolerance
    res = alloc.solve(np.array([chain.vehicle.weight, 0.0, 0.0, 0.0]))
    assert res.fallback and res.reason == "bound violation" and alloc.fallback_reasons == {"bound violation": 1}


def test_batched_force_windows_equal_the_single_windows_bit_for_bit() -> None:
    chain = swept_chain("pair", "lookup")
    rng = np.random.default_rng(2)
    lo, hi = chain.characterization.lift_range
    for h in (28, 512):
        fw = ForceWindows(chain.characterization, chain.windows.fs, h)
        for k in range(40):
            lifts = (
                chain.characterization.lifts[rng.integers(0, len(chain.characterization.lifts), 2)]
                if k % 5 == 0
                else rng.uniform(lo * 0.9, hi * 1.1, 2)
            )
            starts, t_beat = rng.uniform(0.0, 30.0, 2), float(rng.uniform(0.0, 30.0))
            single = np.stack([fw.window(float(lift), float(s), t_beat) for lift in lifts for s in starts])
            batch = fw.windows(lifts, starts, t_beat)
            assert batch.dtype == np.float32 and batch.shape == single.shape
            np.testing.assert_array_equal(batch, single)


def test_bound_batched_and_cached_onnx_runs_equal_plain_session_runs() -> None:
    """The loop's onnxruntime model: its new windows in one bound run of two or more rows (one
    lone window next to a copy of itself), bit-identical to a plain session run of the same
    windows, within 1e-6 rad of batch-1 runs, and the same again from the cache."""
    import onnxruntime as ort

    model = open_model(FIXTURE_MODEL, "onnxruntime")
    model.load()
    assert type(model).__name__ == "OnnxInverse" and model.batched
    plain = ort.InferenceSession(str(FIXTURE_MODEL), providers=["CPUExecutionProvider"])
    name = plain.get_inputs()[0].name
    rng = np.random.default_rng(4)
    windows = (rng.standard_normal((5, model.info.feature_win, 4)) * 0.01 + 0.02).astype(np.float32)
    x = np.ascontiguousarray(windows[:, ::-1, :])
    want = plain.run(None, {name: x})[0][:, 0, :].astype(np.float64)
    single = np.concatenate([plain.run(None, {name: x[i : i + 1]})[0] for i in range(5)])[:, 0, :]
    lone = model.predict(windows[4:])  # one new window: run as a pair
    first = model.predict(windows)  # four new ones, one cached
    again = model.predict(windows)
    np.testing.assert_array_equal(first, want)
    np.testing.assert_array_equal(lone, want[4:])
    np.testing.assert_array_equal(again, first)
    assert np.abs(first - single).max() <= 1e-6
    assert (model.cache.hits, model.cache.misses) == (6, 5)
    again[0, 0] = 99.0  # callers own what they get back
    np.testing.assert_array_equal(model.predict(windows), first)


def bridge_windows(n: int, seed: int) -> np.ndarray:
    """``n`` force windows as the fixture's bridge builds them (random lifts and wingbeats)."""
    from flapinv.mavlink_bridge.assemble import build_bridge
    from flapinv.mavlink_bridge.core import BridgeConfig

    bridge = build_bridge(FIXTURE_MODEL, "pair", BridgeConfig(lockstep=True, inference="onnxruntime"))
    policy = bridge.chain.policy
    lo, hi = policy.windows.characterization.lift_range
    rng = np.random.default_rng(seed)
    out = [policy.phase_windows(rng.uniform(lo, hi, 2), float(rng.uniform(0.0, 60.0))) for _ in range(n // 16 + 1)]
    return np.concatenate(out)[:n]


@needs_gcc
def test_c_kernel_backend_matches_onnxruntime_and_ignores_batching(tmp_path: Path) -> None:
    """The exported C fp32 kernel as the loop's model (the fixture's auto choice): within 2e-6 rad
    of onnxruntime on the bridge's windows, the same bits however the windows are grouped, the
    same bits as the kernel built with its own -O2 flags (the -O3 -march=native build does not
    change a float step), and NaN for a window the kernel refuses."""
    from flapinv.controller.inverse_c import CInverse, kernel_dims
    from flapinv.export import c_harness

    c_model, ort_model = open_model(FIXTURE_MODEL, "auto"), open_model(FIXTURE_MODEL, "onnxruntime")
    assert isinstance(c_model, CInverse) and c_model.backend_used == "c"
    c_model.load()
    ort_model.load()
    windows = bridge_windows(64, 7)
    got = c_model.predict(windows)
    assert np.isfinite(got).all() and np.abs(got - ort_model.predict(windows)).max() <= 2e-6
    c_model.cache.clear()
    singles = np.concatenate([c_model.predict(windows[i : i + 1]) for i in range(0, 64, 3)])
    np.testing.assert_array_equal(singles, got[0:64:3])
    c_model.cache.clear()
    np.testing.assert_array_equal(c_model.predict(windows[::-1]), got[::-1])
    c_dir = FIXTURE_MODEL.with_name("c")
    dims = kernel_dims(c_dir)
    lib = c_harness.build_shared(c_dir, tmp_path / "o2-kernel.so")
    reference = c_harness.CKernel(lib, (dims["H"], dims["F"]), (dims["T"], 3))
    np.testing.assert_array_equal(reference.infer_raw("f32", windows[:, ::-1, :])[:, 0, :].astype(np.float64), got)
    bad = windows[:2].copy()
    bad[1] *= 1e6  # far outside the calibrated input range: refused by the kernel
    out = c_model.predict(bad)
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all()


@needs_gcc
def test_eight_lane_kernel_gives_every_window_the_reference_bits() -> None:
    """The kernel's eight-lane form against its reference loop, window by window, for every call
    size from 1 to 19 (full groups, padded groups, the reference's remainder), refused windows
    (NaN, far out of range) among accepted ones in the same group."""
    from flapinv.controller.inverse_c import CInverse

    lanes, reference = CInverse(FIXTURE_MODEL), CInverse(FIXTURE_MODEL, fast=False)
    lanes.load()
    reference.load()
    assert lanes._fn is not lanes._reference and reference._fn is reference._reference
    windows = bridge_windows(19, 11)
    windows[5, 100, 2] = np.nan
    windows[13] *= 1e6
    for n in range(1, 20):
        rows = list(windows[:n])
        got, want = lanes._run(rows), reference._run(rows)
        np.testing.assert_array_equal(got, want)  # NaN rows compare equal
        refused = [i for i in (5, 13) if i < n]
        assert np.isnan(got[refused]).all() and np.isfinite(np.delete(got, refused, axis=0)).all()


@needs_gcc
def test_c_result_cache_answers_exactly_what_a_run_gives() -> None:
    """The C backend's cache (four-way sets, oldest replaced) against the reference kernel behind
    the Python cache: the same bits for new, repeated, in-call duplicate and refused windows, when
    entries are evicted (a cache of 8 entries fed 40 distinct windows), after ``clear``; hits and
    misses counted as the Python cache counts them."""
    from flapinv.controller.inverse_c import CInverse, KernelCache

    fast, reference = CInverse(FIXTURE_MODEL), CInverse(FIXTURE_MODEL, fast=False)
    fast.load()
    reference.load()
    assert isinstance(fast.cache, KernelCache)
    windows = bridge_windows(40, 12)
    windows[6] = windows[2]  # an in-call duplicate
    windows[9, 3, 0] = np.inf  # refused
    calls = [windows[:12], windows[:12], windows[4:20], windows[::-1]]
    for rows in calls:
        np.testing.assert_array_equal(fast.predict(rows), reference.predict(rows))
    assert (fast.cache.hits, fast.cache.misses) == (reference.cache.hits, reference.cache.misses)
    small = CInverse(FIXTURE_MODEL)
    small.cache.size = 8
    small.load()
    assert small.cache.size == 8
    for rows in [*calls, windows, windows[::3]]:
        np.testing.assert_array_equal(small.predict(rows), reference.predict(rows))
    small.cache.clear()
    misses = small.cache.misses
    np.testing.assert_array_equal(small.predict(windows[:5]), reference.predict(windows[:5]))
    assert small.cache.misses == misses + 5


@needs_gcc
def test_auto_backend_takes_onnxruntime_for_big_models_and_refuses_foreign_c(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from flapinv.controller import inverse_c
    from flapinv.errors import FlapinvError

    monkeypatch.setattr(inverse_c, "C_MAX_PARAMETERS", 10)
    assert type(open_model(FIXTURE_MODEL, "auto")).__name__ == "OnnxInverse"
    monkeypatch.undo()
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(FIXTURE_MODEL, lone / "model.onnx")
    assert type(open_model(lone / "model.onnx", "auto")).__name__ == "OnnxInverse"  # no c/ beside it
    with pytest.raises(FlapinvError, match="needs the fp32 model of an flapinv-export folder"):
        open_model(lone / "model.onnx", "c")
    shutil.copytree(FIXTURE_MODEL.with_name("c"), lone / "c")
    header = lone / "c" / "flapinv_model.h"
    text = header.read_text()
    header.write_text(re.sub(r"source run sha256: [0-9a-f]{64}", "source run sha256: " + "0" * 64, text))
    with pytest.raises(FlapinvError, match="exported from another run"):
        open_model(lone / "model.onnx", "c")


@needs_gcc
@pytest.mark.parametrize("source", ["file", "sweep"])
def test_c_force_windows_equal_the_numpy_ones_bit_for_bit(source: str) -> None:
    """The C resampling and blend against the numpy reference, on the layout a bridge reads from
    its file (C-contiguous templates: the C blend runs) and the offline sweep's (strided: numpy
    blends); wingbeat times before zero included (spin-up), lifts beyond the grid clipped."""
    from flapinv.controller.characterization import read_characterization
    from flapinv.controller.window_c import load_kernel

    assert load_kernel() is not None
    wing = (
        read_characterization(FIXTURE_MODEL.with_name("characterization.json"), "regenerate the fixture")
        if source == "file"
        else swept_chain("pair", "lookup").characterization
    )
    rng = np.random.default_rng(5)
    lo, hi = wing.lift_range
    period = 1.0 / wing.flap_hz
    for h in (28, 512, 700):
        fw = ForceWindows(wing, FORCE_FS, h)
        for k in range(60):
            lifts = (
                wing.lifts[rng.integers(0, len(wing.lifts), 2)] if k % 6 == 0 else rng.uniform(lo * 0.9, hi * 1.1, 2)
            )
            t_beat = float(rng.integers(-14, 700)) * period if k % 2 else float(rng.uniform(-2.0, 60.0))
            starts = t_beat + np.arange(8) / 8 * period - 48 / FORCE_FS
            if k % 4 == 0:
                starts = starts + rng.uniform(-1.0, 1.0, 8)
            rows, weights = fw._brackets(lifts)
            np.testing.assert_array_equal(fw._waveforms(lifts), fw._waveforms_numpy(rows, weights))
            fast = fw.windows(lifts, starts, t_beat)
            assert fast.dtype == np.float32
            np.testing.assert_array_equal(fast, fw.windows_numpy(lifts, starts, t_beat))


def test_result_cache_confirms_the_bytes_behind_a_key() -> None:
    from flapinv.controller.inverse import ResultCache

    cache = ResultCache(2)
    cache.put(b"a", np.array([1.0]), key=7)
    assert cache.get(b"b", key=7) is None  # same key, other bytes: a miss, never the wrong answer
    np.testing.assert_array_equal(cache.get(b"a", key=7), [1.0])
    cache.put(b"c", np.array([2.0]))
    cache.put(b"d", np.array([3.0]))  # the oldest entry goes
    assert cache.get(b"a", key=7) is None and cache.get(b"d") is not None
    assert (cache.hits, cache.misses) == (2, 2)


@needs_gcc
def test_row_keys_differ_for_windows_one_word_apart() -> None:
    from flapinv.controller.window_c import row_keys

    rng = np.random.default_rng(6)
    x = rng.standard_normal((4, 512, 4)).astype(np.float32)
    x[1] = x[0]
    x[2] = x[0]
    x[2, 300, 1] = np.nextafter(x[2, 300, 1], np.float32(9.0))
    keys = row_keys(x)
    assert keys is not None and keys[0] == keys[1] and keys[0] != keys[2]
    assert row_keys(x[:, ::-1]) is None  # not contiguous: the caller hashes the bytes itself
