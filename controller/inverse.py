"""The learned inverse model in the loop: desired force windows → predicted angles → motor command.

Models: a PyTorch run directory (``flapinv train``: config.json, data.json, normalizers.json,
model.safetensors) or an ``flapinv-export`` folder / ``.onnx`` file (fp32 or int8, run with
onnxruntime, every new window of a call in one batched run, :class:`OnnxInverse`; or an MCU-sized
fp32 export through its exported C kernel, :mod:`flapinv.controller.inverse_c`; input/output
names and metadata keys from :mod:`flapinv.export.onnx_export`). Either way the model maps a
force window F(t … t+H−1) (raw sensor units) to the angles K(t + I − 1) in radians; its force
channels, units and rate must be the vehicle's (F1–F4 in N at 5 kHz), checked before anything runs.

Once per wingbeat (the control period: a stroke command is a per-wingbeat parameter set) the
policy builds, for every wing, the force windows whose predicted instants fall at the J = 8
equally spaced phases k/8 of the coming wingbeat, runs all of them in one batch, and decodes the
predicted stroke waveform over the whole wingbeat by least squares: the first Fourier harmonic
of φ̂ over the J phases (phase-independent, so the servo's lag does not matter) gives the
amplitude Φ̂ = 2|c1| / h1(K), with h1(K) the first-harmonic share of the Berman–Wang shape
(1 for a sine), and the mean gives φ̂0; the vehicle's K is kept. Eight phases instead of the two
stroke extremes average the model's (and the int8 model's quantization) noise down.
By default (``calibration="none"``) the policy flies this, the model's own answer: nothing fitted on
the plant is applied, so the closed loop measures the model. ``calibration="templates"`` is the
sweep-calibrated policy, a separate labelled row: Φ̂ goes through the monotone calibration made on
the chain's steady templates when the chain is built (:mod:`flapinv.controller.calibration`). The
force windows are built from the zero-offset steady templates, so the model is asked for the
amplitude only: the commanded stroke offset is the allocated one (a separate bias channel, see
:func:`flapinv.controller.allocation.vehicle_problem`), and the model's φ̂0 — a bias of up to a
degree, worth ~13 % of the pair's pitch authority per degree — is logged and reported (the
calibration's ``decoded_offset_deg``), never flown. Φ is clipped to the training amplitude range
(counted as clipped).
A non-finite prediction for a wing is replaced by the lookup table's command for its target
(bounded), counted and reported; the simulation continues.
The predicted elevation and pitch at the same phases are kept to log against the plant's.

With a split-cycle sweep (:mod:`flapinv.controller.split_cycle`, the pair's yaw channel) each
wing's window is the wingbeat-resolved force of its allocated (lift, δ), and the stroke command
gains a fourth column: the split-cycle δ̂ decoded from the same eight predictions by the
phase-invariant second-harmonic feature, clipped to ±``max_split``. The own answer maps the feature
to δ by the split-cycle stroke formula (the predicted stroke's own half-stroke timing,
:meth:`~flapinv.controller.split_cycle.SplitDecoder.kinematic`) and divides |c₁| by that stroke's
first-harmonic share h1(K, δ̂); the sweep-calibrated policy fits the map on the model's answers to
the sweep's templates and calibrates the amplitude per sweep column. The table and the
quasi-steady inversion have no such column (symmetric strokes); a fallback row flies δ = 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from flapinv.controller.baselines import LookupTable
from flapinv.controller.calibration import AmplitudeCalibration
from flapinv.controller.characterization import TrainingRanges
from flapinv.controller.commands import BACKENDS, CALIBRATIONS, StrokeCommand
from flapinv.controller.force_windows import ForceWindows
from flapinv.controller.split_cycle import (
    MAX_SPLIT,
    SplitDecoder,
    SplitForceWindows,
    SplitSweep,
    first_harmonic_gain,
    harmonic_feature,
)
from flapinv.controller.window_c import row_keys
from flapinv.data.normalize import Normalizer
from flapinv.errors import FlapinvError
from flapinv.train import run_dir as run_files

if TYPE_CHECKING:
    from onnxruntime import InferenceSession

Array = np.ndarray


@dataclass(frozen=True)
class ModelInfo:
    """What the loop needs to know about a model: ``kind`` ('pytorch' or 'onnx'), ``source``
    path, ``force_channels``/``force_units``/``fs`` of its input, ``feature_win`` H, ``target_lag``
    I − 1 (samples from the window start to the predicted instant), ``dataset`` it was trained
    on and that data's kinematic ``ranges``."""

    kind: str
    source: str
    force_channels: tuple[str, ...]
    force_units: tuple[str, ...]
    fs: float
    feature_win: int
    target_lag: int
    dataset: str
    ranges: TrainingRanges


class ResultCache:
    """Model outputs by the exact bytes of their input (bounded, oldest dropped first): the loop
    asks for the same float32 windows again and again (hover: 4 450 distinct windows among the
    48 944 of the 60 s fixture), and a deterministic single-threaded model gives the same answer
    for the same bytes, so a hit returns exactly what a run would. Entries are found by a cheap
    key (``hash(data)`` by default; the caller may pass one computed in C,
    :func:`flapinv.controller.window_c.row_keys`, since hashing 8 KiB in Python costs ~4 µs a
    window) and confirmed by comparing the bytes; a key held by other bytes is a miss."""

    def __init__(self, size: int = 2048) -> None:
        self.size = size
        self._store: dict[int, tuple[bytes, Array]] = {}
        self.hits = 0
        self.misses = 0

    def clear(self) -> None:
        """Forget every entry (a benchmark's repeat then starts cold, as a first run does)."""
        self._store.clear()

    def get(self, data: bytes, key: int | None = None) -> Array | None:
        entry = self._store.get(hash(data) if key is None else key)
        if entry is None or entry[0] != data:
            self.misses += 1
            return None
        self.hits += 1
        return entry[1]

    def put(self, data: bytes, value: Array, key: int | None = None) -> None:
        if self.size <= 0:
            return
        key = hash(data) if key is None else key
        if key not in self._store and len(self._store) >= self.size:
            del self._store[next(iter(self._store))]
        self._store[key] = (data, value)


class TorchInverse:
    """A run directory's model on raw forward-time windows (normalizers and input reversal as
    in training; a per-event feature normalizer normalizes each window by its own statistics);
    ``predict`` [B, H, F] → [B, 3] rad.

    ``backend`` "onnxruntime" (default) exports the trained network in memory with the TorchScript
    ONNX exporter (dynamic batch, ~0.2 s; the plain-op deployment form of ``flapinv.export`` when
    the model has one) and runs it with onnxruntime, ~3× faster than eager PyTorch for this
    512-step GRU at batch 4; the export is accepted only if it matches PyTorch within
    ``PARITY_RAD`` on a probe batch, otherwise (or if export fails) PyTorch runs it. "torch"
    always runs PyTorch. ``backend_used`` says which one runs.
    """

    PARITY_RAD = 1e-5

    def __init__(self, run: Path, backend: str = "onnxruntime") -> None:
        if backend not in ("onnxruntime", "torch"):
            raise FlapinvError(f"backend {backend!r}: choose onnxruntime or torch")
        run = Path(run)
        cfg = run_files.read_config(run)
        data = run_files.read_json(run / run_files.DATA, "data record")  # fields checked against run_dir.SPECS
        self.info = ModelInfo(
            kind="pytorch",
            source=str(run),
            force_channels=tuple(data["force_channels"]),
            force_units=tuple(data["force_units"]),
            fs=float(data["fs"]),
            feature_win=int(cfg.feature_win),
            target_lag=int(cfg.intersect) - 1,
            dataset=str(data.get("name", cfg.dataset)),
            ranges=TrainingRanges.from_provenance((data.get("provenance") or {}).get("config")),
        )
        self._cfg, self._run, self.backend = cfg, run, backend
        self.backend_used = ""
        self._session: InferenceSession | None = None
        self._raw_session = False
        self.cache = ResultCache(256)

    def load(self) -> None:
        """Build the model and load its weights (call after the channel check)."""
        from flapinv.train.open_run import open_run

        self.loaded = open_run(self._run)
        self._fnorm: Normalizer = self.loaded.features_normalizer
        self._tnorm: Normalizer = self.loaded.targets_normalizer
        self.backend_used = "torch"
        if self.backend == "onnxruntime":
            session = self._export_session(self.loaded.n_features)
            if session is not None:
                self._session, self.backend_used = session, "onnxruntime"

    def _export_session(self, n_features: int) -> InferenceSession | None:
        """An onnxruntime session of the network, or None if export or parity fails.

        A deployable model (flapinv.export's plain-op form: DFT as matmuls, normalizers folded)
        is exported on raw forces; otherwise the network itself on normalized input."""
        import contextlib
        import io
        import warnings

        import torch

        from flapinv.export.onnx_export import make_session

        net, self._raw_session = self.loaded.model, False
        try:
            from flapinv.export.deploy_model import deploy

            net, self._raw_session = deploy(self.loaded.model, self._fnorm, self._tnorm), True
        except (ImportError, FlapinvError):
            pass
        h = self.info.feature_win
        rng = np.random.default_rng(0)
        probe_raw = (rng.standard_normal((4, h, n_features)) * 1e-3).astype(np.float32)
        probe = torch.from_numpy(self._session_input(probe_raw))
        buf = io.BytesIO()
        sink = io.StringIO()
        try:
            with (
                warnings.catch_warnings(),
                torch.inference_mode(),
                contextlib.redirect_stdout(sink),
                contextlib.redirect_stderr(sink),
            ):
                warnings.simplefilter("ignore")
                # torch's stub names only paths; the TorchScript exporter writes any binary file object
                torch.onnx.export(
                    net,
                    (probe,),
                    buf,  # type: ignore[arg-type]
                    dynamo=False,
                    opset_version=17,
                    input_names=["x"],
                    output_names=["y"],
                    dynamic_axes={"x": {0: "batch"}, "y": {0: "batch"}},
                )
            session = make_session(buf.getvalue(), optimized=True)
            got = session.run(["y"], {"x": probe.numpy()})[0]
        except Exception:  # any exporter/runtime failure: PyTorch runs the model instead
            return None
        self._session = session
        ref = self._torch_predict(probe_raw)
        got = self._session_output(got)
        self._session = None
        return session if float(np.max(np.abs(got - ref))) <= self.PARITY_RAD else None

    def _normalize(self, windows: Array) -> Array:
        """Raw forward-time windows → the network's input (normalized, reversed as trained)."""
        b, h, f = windows.shape
        if self._fnorm.per_event:
            x = np.stack(self._fnorm.transform([w.astype(np.float64) for w in windows]))
        else:
            x = self._fnorm.transform(windows.reshape(-1, f).astype(np.float64)).reshape(b, h, f)
        if self._cfg.reverse_input:
            x = x[:, ::-1, :]
        return np.ascontiguousarray(x, dtype=np.float32)

    def _torch_predict(self, windows: Array) -> Array:
        import torch

        with torch.inference_mode():
            out = self.loaded.model(torch.from_numpy(self._normalize(windows))).numpy()
        return self._tnorm.inverse_transform(out[:, 0, :].astype(np.float64)).astype(np.float64)

    def _session_output(self, out: Array) -> Array:
        first = out[:, 0, :].astype(np.float64)
        return first if self._raw_session else self._tnorm.inverse_transform(first).astype(np.float64)

    def _session_input(self, windows: Array) -> Array:
        if not self._raw_session:
            return self._normalize(windows)
        x = windows[:, ::-1, :] if self._cfg.reverse_input else windows
        return np.ascontiguousarray(x, dtype=np.float32)

    def predict(self, windows: Array, keys: list[int] | None = None) -> Array:
        """[B, H, F] raw windows → [B, 3] rad; a batch already seen comes from :attr:`cache`
        (keyed by the whole batch: a different batch size may round differently, so the
        per-window ``keys`` of :meth:`OnnxInverse.predict` are not used)."""
        x = np.ascontiguousarray(windows)
        key = x.tobytes() + bytes(f"{x.dtype}{x.shape}", "ascii")
        hit = self.cache.get(key)
        if hit is None:
            hit = (
                self._torch_predict(x)
                if self._session is None
                else self._session_output(self._session.run(["y"], {"x": self._session_input(x)})[0])
            )
            self.cache.put(key, hit)
        return hit.copy()


CONTRACT_SPEC = {
    "force_channels": [str],
    "force_units": [str],
    "fs_hz": float,
    "feature_win": int,
    "target_lag": int,
    "reverse_input": bool,
    "training_ranges?": dict,
}
"""The fields of the export's ``flapinv.contract`` this loader uses."""


class OnnxInverse:
    """An exported ONNX model (raw forces in model order → radians).

    A model with a ``batch`` input dimension (what ``flapinv-export`` writes) runs every window a
    call has not seen before in one onnxruntime run of at least two rows: onnxruntime gives a
    row the same bits in any batch of two or more, whatever its batch-mates and position (its
    matrix products take the one-row GEMV path only at batch 1, ~1e-7 rad apart; both tested), so
    the result cache stays exact and a replay does not depend on which windows happened to be new
    together. A lone new window is run next to a copy of itself. An export with a fixed batch of
    1 (older exports) runs one window per call. Batches above ``max_batch`` are split."""

    backend_used = "onnxruntime"
    max_batch = 32

    def __init__(self, path: Path) -> None:
        import onnx

        from flapinv import schema
        from flapinv.export.onnx_export import BATCH_DIM, CONTRACT_KEY, INPUT_NAME, OUTPUT_NAME

        path = Path(path)
        fix = "give a model.onnx written by flapinv-export (or export the run again)"
        try:
            model = onnx.load(str(path), load_external_data=False)
        except Exception as exc:  # protobuf DecodeError, OSError, …: the bytes are not an ONNX model
            raise FlapinvError(f"{path}: not a readable ONNX model ({type(exc).__name__}); {fix}") from None
        meta = {p.key: p.value for p in model.metadata_props}
        if CONTRACT_KEY not in meta:
            raise FlapinvError(
                f"{path}: no {CONTRACT_KEY} metadata (not a flapinv-export ONNX model, or one "
                "exported before the contract existed); export the run again with flapinv-export"
            )
        c = schema.parse_json(meta[CONTRACT_KEY], str(path), f"metadata {CONTRACT_KEY}", fix, CONTRACT_SPEC)
        names, units = tuple(c["force_channels"]), tuple(c["force_units"])
        fs, lag = float(c["fs_hz"]), int(c["target_lag"])
        if not (fs > 0 and lag >= 0 and c["feature_win"] >= 1 and len(units) == len(names)):
            raise FlapinvError(
                f"{path}: metadata {CONTRACT_KEY} needs fs_hz > 0, target_lag >= 0, feature_win >= 1 "
                f"and one unit per channel; {fix}"
            )
        inputs = [i for i in model.graph.input if i.name == INPUT_NAME]
        dims = [d.dim_param or d.dim_value for d in inputs[0].type.tensor_type.shape.dim] if inputs else []
        if len(dims) != 3 or dims[0] not in (1, BATCH_DIM) or dims[1:] != [c["feature_win"], len(names)]:
            raise FlapinvError(
                f"{path}: input '{INPUT_NAME}' must be [{BATCH_DIM} or 1, {c['feature_win']}, {len(names)}] as "
                f"its metadata says, not {dims}; {fix}"
            )
        self.batched = dims[0] == BATCH_DIM
        self.info = ModelInfo(
            kind="onnx",
            source=str(path),
            force_channels=names,
            force_units=units,
            fs=fs,
            feature_win=int(c["feature_win"]),
            target_lag=lag,
            dataset=meta.get("flapinv.dataset", ""),
            ranges=TrainingRanges.from_provenance(c.get("training_ranges")),
        )
        self._reverse = bool(c["reverse_input"])
        self._source_run = meta.get("flapinv.source_run_sha256", "")
        self._path, self._in, self._out = path, INPUT_NAME, OUTPUT_NAME
        self._session: InferenceSession | None = None
        self.cache = ResultCache()

    def load(self) -> None:
        """An onnxruntime session (:func:`flapinv.export.onnx_export.make_session` with graph
        optimizations on: one thread, no spinning), bound once per batch size to slices of fixed
        input and output buffers (I/O binding: a run then skips the name lookup and the output
        allocation), and run once at every batch size so that no first-run planning falls into the
        loop."""
        from flapinv.export.onnx_export import make_session

        try:
            session = make_session(self._path, optimized=True)
            steps = int(session.get_outputs()[0].shape[1])
        except Exception as exc:  # onnxruntime's own errors: an invalid graph or a symbolic output shape
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
            raise FlapinvError(
                f"{self._path}: onnxruntime cannot run this model ({first}); give a model.onnx "
                "written by flapinv-export"
            ) from None
        rows = self.max_batch if self.batched else 1
        shape_in = (self.info.feature_win, len(self.info.force_channels))
        self._x = np.zeros((rows, *shape_in), dtype=np.float32)
        self._y = np.zeros((rows, steps, 3), dtype=np.float32)
        self._session = session
        self._bindings: dict[int, Any] = {}
        for n in range(2 if self.batched else 1, rows + 1):
            binding = session.io_binding()
            binding.bind_input(self._in, "cpu", 0, np.float32, [n, *shape_in], self._x.ctypes.data)
            binding.bind_output(self._out, "cpu", 0, np.float32, [n, steps, 3], self._y.ctypes.data)
            session.run_with_iobinding(binding)
            self._bindings[n] = binding

    def _ready(self) -> bool:
        return self._session is not None

    def _fill(self, windows: list[Array]) -> int:
        """Copy forward-time windows into the input buffer in model order; how many."""
        for i, w in enumerate(windows):
            self._x[i] = w[::-1] if self._reverse else w
        return len(windows)

    def _run(self, windows: list[Array]) -> Array:
        """Model-order rows for the given forward-time windows → float64 [n, 3] (at most
        ``max_batch``; a batched model runs one window as a pair)."""
        n = self._fill(windows)
        if self.batched and n == 1:
            self._x[1] = self._x[0]
        session = self._session
        assert session is not None
        session.run_with_iobinding(self._bindings[max(n, 2) if self.batched else 1])
        return self._y[:n, 0].astype(np.float64)

    def predict(self, windows: Array, keys: list[int] | None = None) -> Array:
        """[B, H, F] raw windows → [B, 3] rad; the windows not in :attr:`cache` (each distinct
        one once) are run together. ``keys``: the windows' :func:`row_keys` when the caller made
        them with the windows (:meth:`ForceWindows.keyed_windows`)."""
        if not self._ready():
            raise FlapinvError(f"{self._path}: predict() before load(); load the model first")
        x = np.ascontiguousarray(windows, dtype=np.float32)
        if keys is None:
            keys = row_keys(x) or [None] * len(x)
        get = self.cache.get
        found: list[Array | None] = []
        new: dict[bytes, list[int]] = {}
        for i, key in enumerate(keys):
            data = x[i].tobytes()  # forward-time bytes: one copy, no reversal unless the model runs
            hit = get(data, key)
            found.append(hit)
            if hit is None:
                rows = new.get(data)
                if rows is None:
                    new[data] = [i]
                else:  # a repeat of a window new in this call: answered by its run, a hit
                    rows.append(i)
                    self.cache.misses -= 1
                    self.cache.hits += 1
        if not new:
            return np.array(found, dtype=np.float64).reshape(len(x), 3)
        out = np.empty((len(x), 3), dtype=np.float64)
        for i, hit in enumerate(found):
            if hit is not None:
                out[i] = hit
        pending = list(new.items())
        step = self.max_batch if self.batched else 1
        for k in range(0, len(pending), step):
            chunk = pending[k : k + step]
            results = self._run([x[rows[0]] for _, rows in chunk])
            for (data, rows), value in zip(chunk, results):
                out[rows] = value
                self.cache.put(data, value, keys[rows[0]])
        return out


def first_harmonic_share(k: float, n: int = 4096) -> float:
    """h1(K): first Fourier harmonic amplitude of the Berman–Wang stroke of unit half-amplitude
    (1 for a sine, 8/π² for a triangle)."""
    from flapinv.sim.kinematics import berman_wang_angle

    phase = (np.arange(n) + 0.5) / n
    return float(2.0 * np.mean(berman_wang_angle(phase, 1.0, k, 2.0) * np.sin(2.0 * np.pi * phase)))


def open_model(path: Path, backend: str = "onnxruntime") -> TorchInverse | OnnxInverse:
    """A run directory (run with ``backend`` onnxruntime or torch; ``auto`` is onnxruntime), an
    export folder (its ``model_fp32.onnx``) or an ``.onnx`` file (run by onnxruntime, also for
    ``torch``, which only chooses for a run directory; by the exported C beside it with
    ``c``/``auto``)."""
    if backend not in BACKENDS:
        raise FlapinvError(f"backend {backend!r}: choose one of {', '.join(BACKENDS)}")
    path = Path(path)
    if path.is_dir() and (path / run_files.CONFIG).exists():
        if not (path / run_files.WEIGHTS).exists():
            raise FlapinvError(f"{path}: run directory has no {run_files.WEIGHTS} (training not finished?)")
        if backend == "c":
            raise FlapinvError(f"{path}: the C kernel runs an export; export the run with flapinv-export first")
        return TorchInverse(path, "torch" if backend == "torch" else "onnxruntime")
    if path.is_dir() and (path / "model_fp32.onnx").exists():
        path = path / "model_fp32.onnx"
    if path.is_file() and path.suffix == ".onnx":
        from flapinv.controller.inverse_c import CInverse, choose_backend

        return CInverse(path) if choose_backend(path, backend) == "c" else OnnxInverse(path)
    raise FlapinvError(
        f"{path}: neither a run directory (config.json + {run_files.WEIGHTS}) nor an export folder "
        "(model_fp32.onnx) nor an .onnx file; give the --out of flapinv train or flapinv-export"
    )


def check_channels(info: ModelInfo, channels: tuple[str, ...], units: tuple[str, ...], fs: float) -> None:
    """Raise if the model's force input is not the vehicle's wing-unit channels."""
    if tuple(info.force_channels) != tuple(channels) or tuple(info.force_units) != tuple(units) or info.fs != fs:
        raise FlapinvError(
            f"{info.source}: model force channels {list(info.force_channels)} {list(info.force_units)} at "
            f"{info.fs:g} Hz do not match the vehicle's wing units {list(channels)} {list(units)} at {fs:g} Hz; "
            "use a model trained on bench-air"
        )


class LearnedInverse:
    """The learned policy (see the module docstring). ``predictor`` defaults to the model's
    ``predict``; tests pass one that returns NaN."""

    PHASES = tuple(k / 8 for k in range(8))
    """Wingbeat phases of the decoded predictions: the whole wingbeat, equally spaced."""

    def __init__(
        self,
        model: TorchInverse | OnnxInverse,
        windows: ForceWindows,
        fallback: LookupTable,
        predictor: Callable[[Array], Array] | None = None,
        calibration: str = "none",
        split: SplitSweep | None = None,
        max_split: float = MAX_SPLIT,
    ) -> None:
        if calibration not in CALIBRATIONS:
            raise FlapinvError(f"calibration {calibration!r}: choose one of {', '.join(CALIBRATIONS)}")
        self.name = "learned-calibrated" if calibration == "templates" else "learned"
        self.model = model
        self.windows = windows
        self.fallback = fallback
        self.phases = np.asarray(self.PHASES, dtype=np.float64)
        self._harmonic = np.exp(-2j * np.pi * self.phases) * 2.0 / len(self.phases)
        self._shape_gain = first_harmonic_share(windows.characterization.bw_k)
        self.bounds = fallback.bounds
        self.calibration = self._calibrate() if calibration == "templates" else None
        self.split = split
        self.max_split = float(max_split)
        self.split_windows = SplitForceWindows(split, windows.fs, windows.feature_win) if split is not None else None
        self.split_decoder: SplitDecoder | None = None
        self.split_calibrations: tuple[AmplitudeCalibration, ...] = ()
        if split is not None and calibration == "templates":
            self.split_decoder, self.split_calibrations = self._fit_split()
        elif split is not None:
            bw_k = windows.characterization.bw_k
            self.split_decoder = SplitDecoder.kinematic(bw_k, self.phases)
            grid = np.linspace(-self.max_split, self.max_split, 61)
            self._split_gain = (grid, self._shape_gain / first_harmonic_gain(bw_k, grid))
        self.predictor: Callable[..., Array] = predictor or model.predict
        self.keyed = predictor is None and isinstance(model, (OnnxInverse, TorchInverse))
        """Whether :attr:`predictor` takes the windows' cache keys too (the model's own predict
        does; a stand-in with the model interface need not)."""
        self.calls = 0
        self.nan_fallbacks = 0
        self.clipped = 0

    def phase_starts(self, t_beat: float) -> Array:
        """Start times [J] of the windows whose predictions land on :attr:`phases`."""
        lag = self.model.info.target_lag / self.windows.fs
        return t_beat + self.phases / self.windows.characterization.flap_hz - lag

    def phase_windows(self, lifts: Array, t_beat: float, splits: Array | None = None) -> Array:
        """The batch of force windows [n·J, H, 4] whose predictions land on :attr:`phases` (with
        ``splits`` the split-cycle windows of each wing's (lift, δ))."""
        return self.keyed_phase_windows(lifts, t_beat, splits)[0]

    def keyed_phase_windows(
        self, lifts: Array, t_beat: float, splits: Array | None = None
    ) -> tuple[Array, list[int] | None]:
        """:meth:`phase_windows` and their cache keys when they were made in C (else None)."""
        starts = self.phase_starts(t_beat)
        if splits is not None and self.split_windows is not None:
            return self.split_windows.windows(lifts, splits, starts, t_beat), None
        return self.windows.keyed_windows(lifts, starts, t_beat)

    def decode(self, pred: Array) -> tuple[Array, Array]:
        """Stroke amplitude 2|c1|/h1(K) and offset (mean) of predictions [n, J, 3] at :attr:`phases`."""
        phi = pred[:, :, 0]
        return self._amplitude(phi), phi.mean(axis=1)

    def _amplitude(self, phi: Array) -> Array:
        """:meth:`decode`'s amplitude of the strokes ``phi`` [n, J]."""
        return 2.0 * np.abs(phi @ self._harmonic) / self._shape_gain

    def _calibrate(self) -> AmplitudeCalibration:
        """Run the model on the steady template of every grid amplitude and fit the calibration."""
        characterization = self.windows.characterization
        lifts = characterization.lifts
        pred = np.asarray(self.model.predict(self.phase_windows(lifts, 0.0)), dtype=np.float64)
        amp, offset = self.decode(pred.reshape(len(lifts), len(self.phases), 3))
        return AmplitudeCalibration.fit(characterization.amplitudes, amp, offset)

    def _fit_split(self) -> tuple[SplitDecoder, tuple[AmplitudeCalibration, ...]]:
        """Run the model on every sweep column's template at every grid amplitude: fit δ̂ on all
        of them and one amplitude calibration per column (the raw amplitude answer moves with δ)."""
        assert self.split is not None
        features, truth, calibrations = [], [], []
        for split, column in zip(self.split.splits, self.split.columns, strict=True):
            deltas = np.full(len(column.lifts), float(split))
            pred = np.asarray(self.model.predict(self.phase_windows(column.lifts, 0.0, deltas)), dtype=np.float64)
            pred = pred.reshape(len(column.lifts), len(self.phases), 3)
            features.append(harmonic_feature(pred[:, :, 0], self.phases))
            truth.append(deltas)
            calibrations.append(AmplitudeCalibration.fit(column.amplitudes, *self.decode(pred)))
        return SplitDecoder.fit(np.concatenate(features), np.concatenate(truth)), tuple(calibrations)

    def _split_amplitude(self, raw: Array, split: Array) -> Array:
        """The raw amplitude answer through the calibrations of the two sweep columns that
        bracket each wing's decoded δ, blended linearly in δ."""
        assert self.split is not None
        out = np.empty_like(raw)
        for i, (a, d) in enumerate(zip(raw, split, strict=True)):
            s, mu = self.split.bracket(float(d))
            lo, hi = self.split_calibrations[s], self.split_calibrations[s + 1]
            out[i] = (1.0 - mu) * lo.amplitude(a) + mu * hi.amplitude(a)
        return out

    def command(self, lifts: Array, offsets: Array, t_beat: float, splits: Array | None = None) -> StrokeCommand:
        lifts = np.asarray(lifts, dtype=np.float64)
        n, j = len(lifts), len(self.phases)
        splits = None if self.split_decoder is None or splits is None else np.asarray(splits, np.float64)
        windows, keys = self.keyed_phase_windows(lifts, t_beat, splits)
        pred = self.predictor(windows, keys) if self.keyed else self.predictor(windows)
        pred = np.asarray(pred, dtype=np.float64).reshape(n, j, 3)
        self.calls += 1
        finite = bool(np.isfinite(pred).all())
        bad = np.zeros(n, dtype=bool) if finite else ~np.all(np.isfinite(pred), axis=(1, 2))
        amp = self._amplitude((pred if finite else np.where(bad[:, None, None], 0.0, pred))[:, :, 0])
        split_hat = None
        if splits is not None and self.split_decoder is not None:
            feature = harmonic_feature(np.where(bad[:, None], 0.0, pred[:, :, 0]), self.phases)
            split_hat = np.where(bad, 0.0, np.clip(self.split_decoder.split(feature), -self.max_split, self.max_split))
        if self.calibration is not None:
            amp = self.calibration.amplitude(amp) if split_hat is None else self._split_amplitude(amp, split_hat)
        elif split_hat is not None:  # the own answer: the first-harmonic share of the decoded split's stroke
            amp = amp * np.interp(split_hat, *self._split_gain)
        lo, hi = self.bounds
        amp_c = np.minimum(np.maximum(amp, lo), hi)  # np.clip's values (NaN kept), without its overhead
        clipped = ~bad & (amp_c != amp)
        strokes = np.empty((n, 3 if split_hat is None else 4))
        strokes[:, 0] = amp_c
        strokes[:, 1] = self.windows.characterization.bw_k
        strokes[:, 2] = offsets
        if split_hat is not None:
            strokes[:, 3] = split_hat
        if not finite:
            table = self.fallback.command(lifts, offsets, t_beat).strokes
            strokes[bad, :3] = table[bad]
            self.nan_fallbacks += int(bad.sum())
        self.clipped += int(np.count_nonzero(clipped))
        return StrokeCommand(
            strokes=strokes, t_beat=t_beat, phases=self.phases, predicted=pred, fallback=bad, clipped=clipped
        )
