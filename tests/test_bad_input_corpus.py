"""A generated bad-input corpus over every CLI verb: exit 2, one line naming the file/field and the fix.

Every case runs one verb of ``flapinv`` or ``flapinv-export`` in process (``main(argv)``, the
console scripts' own entry points) on inputs generated in a temporary world (nothing checked
in but the code), with the process's file descriptors 1 and 2 redirected so that output of
native code (onnxruntime, compilers) is counted too. Each case must:

- exit with code 2 (argparse and :class:`~flapinv.errors.FlapinvError` alike);
- print exactly one line on stderr, ``PROG: error: …``, containing the case's needles (the
  file, field or option) and a fix (``;`` before it, or argparse's ``(see … --help)``);
- raise no other exception (no traceback);
- leave every file of the world as it was: no new, changed or removed file or folder
  (temporary folders and lock files included).

Classes (the corpus size by class is printed by :func:`test_corpus_size_by_class` and asserted
against :data:`MIN_BY_CLASS`): ``output-collision`` (an output that is a file where a folder is
wanted, a folder where a file is, a broken symbolic link, or lies below a file), ``output-readonly`` (below a read-only
folder: ``chattr +i`` as root, mode 0555 otherwise), ``json`` (wrong-typed, incomplete,
non-UTF-8 or malformed JSON in run directories, export reports, HIL fixtures and wing
characterizations), ``onnx``
(corrupt, empty, truncated or foreign ``.onnx`` passed to ``--model``), ``number`` (NaN, ±Inf, 0,
negative or non-numeric values of every numeric option; a model too large for the machine's
memory; a dataset of single samples or too short for the asked window), ``encoding`` (non-UTF-8 TOML configs
and C headers), ``missing`` (inputs that do not exist or are the wrong kind of path), ``choice``
(names outside an option's choices: scenarios, modes, vehicles, targets, models, presets, …).
``output-collision`` also holds work that fails after it started (a storage that is no
database, C that does not compile), which must leave no lock file or empty folder behind.

Corpus size (as generated when this was written; the test prints the current one):

=================  =====
class              cases
=================  =====
choice             24
encoding           5
json               77
missing            16
number             110
onnx               24
output-collision   60
output-readonly    20
total              336
=================  =====
"""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import subprocess
import sys
import tempfile
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from conftest import make_toy_dataset

HOVER = Path(__file__).resolve().parents[1] / "hil_fixtures" / "hover"
CONFIGS = Path(__file__).resolve().parents[1] / "configs"
TOY_CONFIG = """
dataset = "toy"
feature_win = 32
stride = 4
eval_stride = 8
batch_size = 32
n_epochs = 1
learning_rate = 0.01
[model_args]
enc_embedding_size = 4
enc_hidden_size = 8
dec_embedding_size = 4
dec_hidden_size = 8
[model_args.asl]
freq_threshold = 100.0
"""
MIN_BY_CLASS = {
    "output-collision": 20,
    "output-readonly": 15,
    "json": 25,
    "onnx": 12,
    "number": 60,
    "encoding": 5,
    "missing": 8,
    "choice": 15,
}


@dataclass
class Case:
    """One bad invocation: its class, the entry point, argv and what the error line must name."""

    cls: str
    prog: str  # "flapinv" or "flapinv-export"
    argv: list[str]
    needles: tuple[str, ...] = ()
    setup: Callable[[], None] | None = field(default=None, repr=False)

    @property
    def name(self) -> str:
        return f"{self.cls}: {self.prog} {' '.join(self.argv)}"


@dataclass
class Result:
    rc: int | None
    stderr: str
    stdout: str
    exception: str | None


@contextlib.contextmanager
def _captured() -> Iterator[tuple[io.TextIOBase, io.TextIOBase]]:
    """fd 1 and 2 (and sys.stdout/sys.stderr) into temporary files for the duration."""
    with (
        tempfile.TemporaryFile("w+", encoding="utf-8", errors="replace") as out,
        tempfile.TemporaryFile("w+", encoding="utf-8", errors="replace") as err,
    ):
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
        old = sys.stdout, sys.stderr
        os.dup2(out.fileno(), 1)
        os.dup2(err.fileno(), 2)
        sys.stdout, sys.stderr = out, err
        try:
            yield out, err
        finally:
            out.flush()
            err.flush()
            sys.stdout, sys.stderr = old
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def run_case(case: Case, cwd: Path) -> Result:
    """``main(argv)`` of the case's program in ``cwd``, capturing exit code, output and any exception."""
    from flapinv.cli.main import main as flapinv_main
    from flapinv.export.cli import main as export_main

    entry = flapinv_main if case.prog == "flapinv" else export_main
    here = os.getcwd()
    rc: int | None = None
    exc_text = None
    with _captured() as (out, err):
        os.chdir(cwd)
        try:
            rc = entry(case.argv)
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except BaseException:  # noqa: BLE001 - a traceback is the failure this corpus looks for
            exc_text = traceback.format_exc()
        finally:
            os.chdir(here)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    return Result(rc, stderr, stdout, exc_text)


def snapshot(root: Path) -> dict[str, tuple]:
    """Every path below ``root`` with its kind, size and modification time."""
    snap = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st = p.lstat()
            snap[str(p.relative_to(root))] = (st.st_mode, st.st_size, st.st_mtime_ns)
    return snap


def _make_readonly(path: Path) -> str | None:
    """Make ``path`` a folder nobody can write (chattr +i as root); the undo command, or None."""
    path.mkdir()
    if os.geteuid() == 0:
        if shutil.which("chattr") and subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode == 0:
            return "chattr"
        return None
    path.chmod(0o555)
    return "chmod"


def _undo_readonly(path: Path, how: str | None) -> None:
    if how == "chattr":
        subprocess.run(["chattr", "-i", str(path)], check=False)
    elif how == "chmod":
        path.chmod(0o755)


def _tiny_onnx(path: Path) -> None:
    """A valid ONNX model without flapinv's metadata (Identity on [1, 32, 4])."""
    import onnx
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 32, 4])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 32, 4])
    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "foreign", [x], [y])
    onnx.save(helper.make_model(graph), str(path))


def _metadata_of(path: Path) -> dict[str, str]:
    import onnx

    return {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}


def _onnx_with_metadata(path: Path, src: Path, **changes: str) -> None:
    """``src`` (a flapinv ONNX export) with some metadata values replaced."""
    import onnx

    model = onnx.load(str(src))
    for p in model.metadata_props:
        if p.key in changes:
            p.value = changes[p.key]
    onnx.save(model, str(path))


class World:
    """The generated inputs: data, configs, a trained run, an export's C, a fixture and bad files."""

    def __init__(self, root: Path) -> None:
        import json

        from flapinv.data.npz_format import save_dataset
        from flapinv.export.cost_model import build_untrained_export
        from flapinv.train.config import load_config
        from flapinv.train.trainer import train

        self.root = root
        self.cwd = root / "cwd"
        self.cwd.mkdir()
        w = root
        (w / "afile").write_text("not a folder\n")
        (w / "adir").mkdir()
        (w / "dangling").symlink_to(w / "nowhere")
        self.npz = w / "toy.npz"
        toy = make_toy_dataset()
        save_dataset(toy, self.npz)
        self.cfg = w / "toy.toml"
        self.cfg.write_text(TOY_CONFIG.replace('"toy"', json.dumps(str(self.npz))))
        self.single_samples = w / "single-samples.npz"
        save_dataset(make_toy_dataset(n_events=4, lengths=(1, 2)), self.single_samples)
        self.short_events = w / "short-events.npz"
        save_dataset(make_toy_dataset(n_events=4, lengths=(20, 40)), self.short_events)
        self.huge_cfg = w / "huge.toml"
        self.huge_cfg.write_text(self.cfg.read_text().replace("enc_hidden_size = 8", "enc_hidden_size = 10000000"))
        self.latin1 = w / "latin1.toml"
        self.latin1.write_bytes(TOY_CONFIG.replace("dataset", "# caf\xe9 config\ndataset").encode("latin-1"))
        self.configs_latin1 = w / "configs-latin1"
        self.configs_latin1.mkdir()
        for model in ("seq2seq-asl", "lstm"):
            (self.configs_latin1 / f"toy-{model}.toml").write_bytes(self.latin1.read_bytes())
        self.run = w / "run"
        train(load_config(self.cfg), toy, self.run, progress=False)
        self.export = w / "export"
        build_untrained_export(
            self.export,
            {
                "enc_embedding_size": 4,
                "enc_hidden_size": 8,
                "dec_embedding_size": 4,
                "dec_hidden_size": 8,
                "asl": {"freq_threshold": 100.0},
            },
            32,
            n_windows=2,
        )
        (self.export / "report.json").write_text(json.dumps({"source_run": {"path": str(self.run)}, "dataset": {}}))
        self.onnx = {}
        good_onnx = HOVER / "model.onnx"
        for name, data in (
            ("random", os.urandom(4096)),
            ("empty", b""),
            ("truncated", good_onnx.read_bytes()[:5000]),
            ("text", b"ir_version: 8\n"),
        ):
            self.onnx[name] = w / "onnx" / f"{name}.onnx"
            self.onnx[name].parent.mkdir(exist_ok=True)
            self.onnx[name].write_bytes(data)
        self.onnx["foreign"] = w / "onnx" / "foreign.onnx"
        _tiny_onnx(self.onnx["foreign"])
        contract = json.loads(_metadata_of(good_onnx)["flapinv.contract"])
        for name, value in (
            ("bad-fs", json.dumps({**contract, "fs_hz": "fast"})),
            ("no-channels", json.dumps({k: v for k, v in contract.items() if k != "force_channels"})),
            ("nan-fs", json.dumps(contract).replace(json.dumps(contract["fs_hz"]), "NaN", 1)),
            ("not-json", "{fs_hz: 5000"),
        ):
            self.onnx[name] = w / "onnx" / f"{name}.onnx"
            _onnx_with_metadata(self.onnx[name], good_onnx, **{"flapinv.contract": value})
        self.ro = w / "readonly"
        self.ro_how = _make_readonly(self.ro)
        self.run_eval_file = self._variant(self.run, "run-eval-is-a-file", lambda r: (r / "eval").write_text("x"))
        self.run_ro = w / "run-readonly"
        shutil.copytree(self.run, self.run_ro)
        self.run_ro_how = "chattr" if self.ro_how == "chattr" else None
        if self.run_ro_how:
            subprocess.run(["chattr", "+i", str(self.run_ro)], check=True)
        self.bad_runs = self._bad_runs()
        self.bad_resumes = self._resume_runs()
        self.bad_reports = self._bad_exports()
        self.bad_fixtures = self._bad_fixtures()
        self.bad_wings = self._bad_characterizations()
        self.lonely_model = w / "lonely" / "model.onnx"  # an ONNX model with no characterization.json beside it
        self.lonely_model.parent.mkdir()
        shutil.copy(good_onnx, self.lonely_model)
        self.latin1_header = self._latin1_header()
        self.not_a_db = w / "notes.db"
        self.not_a_db.write_text("these are notes, not an SQLite database\n")
        self.broken_c = self._variant(
            self.export,
            "export-broken-c",
            lambda e: (e / "c" / "flapinv_ring.c").write_text(
                (e / "c" / "flapinv_ring.c").read_text() + "\nint broken(void) { return }\n"
            ),
        )

    def _variant(self, base: Path, name: str, edit: Callable[[Path], None]) -> Path:
        out = self.root / "variants" / name
        shutil.copytree(base, out)
        edit(out)
        return out

    def _bad_runs(self) -> dict[str, Path]:
        import json

        def set_json(file: str, fn: Callable[[dict], object]) -> Callable[[Path], None]:
            def edit(run: Path) -> None:
                obj = json.loads((run / file).read_text())
                fn(obj)
                (run / file).write_text(json.dumps(obj))

            return edit

        def raw(file: str, data: bytes) -> Callable[[Path], None]:
            return lambda run: (run / file).write_bytes(data)

        variants = {
            "config-list": (raw("config.json", b"[1, 2]"), "config.json"),
            "config-lr-string": (set_json("config.json", lambda o: o.update(learning_rate="fast")), "learning_rate"),
            "config-truncated": (raw("config.json", b'{"feature_win": 3'), "config.json"),
            "config-feature-win-string": (
                set_json("config.json", lambda o: o.update(feature_win="512")),
                "feature_win",
            ),
            "config-latin1": (raw("config.json", '{"dataset": "caf\xe9"}'.encode("latin-1")), "UTF-8"),
            "data-fs-string": (set_json("data.json", lambda o: o.update(fs="fast")), "'fs'"),
            "data-no-split": (set_json("data.json", lambda o: o.pop("split")), "'split'"),
            "data-split-test-dict": (set_json("data.json", lambda o: o["split"].update(test={"a": 1})), "split.test"),
            "data-channels-number": (set_json("data.json", lambda o: o.update(force_channels=4)), "force_channels"),
            "data-fs-nan": (raw("data.json", b'{"fs": NaN}'), "data.json"),
            "norms-list": (set_json("normalizers.json", lambda o: o.update(features=[1])), "features"),
            "norms-missing": (set_json("normalizers.json", lambda o: o.pop("targets")), "targets"),
            "norms-empty": (raw("normalizers.json", b""), "normalizers.json"),
        }
        out = {}
        for name, (edit, needle) in variants.items():
            out[name] = (self._variant(self.run, f"run-{name}", edit), needle)
        return out

    def _resume_runs(self) -> dict[str, tuple[Path, str]]:
        """Run directories whose resume state or metrics are damaged (for ``train --resume``)."""
        import json

        def meta(fn: Callable[[dict], None]) -> Callable[[Path], None]:
            def edit(run: Path) -> None:
                obj = json.loads((run / "state" / "trainer.json").read_text())
                obj["finished"] = False
                fn(obj)
                (run / "state" / "trainer.json").write_text(json.dumps(obj))

            return edit

        def metrics(data: bytes) -> Callable[[Path], None]:
            def edit(run: Path) -> None:
                meta(lambda o: None)(run)
                (run / "metrics.jsonl").write_bytes(data)

            return edit

        variants = {
            "state-list": (lambda r: (r / "state" / "trainer.json").write_text("[1]"), "trainer.json"),
            "state-epoch-string": (meta(lambda o: o.update(epoch="one")), "epoch"),
            "state-no-tensors": (meta(lambda o: o.update(tensors="../../etc/passwd")), "tensors"),
            "state-truncated": (lambda r: (r / "state" / "trainer.json").write_bytes(b'{"epoch": 1, '), "trainer.json"),
            "metrics-garbage": (metrics(b'{"epoch": 1}\n{not json\n'), "line 2"),
            "metrics-epoch-string": (metrics(b'{"epoch": "one"}\n'), "epoch"),
            "metrics-latin1": (metrics('{"epoch": 1, "note": "caf\xe9"}\n'.encode("latin-1")), "UTF-8"),
        }
        return {
            name: (self._variant(self.run, f"resume-{name}", edit), needle) for name, (edit, needle) in variants.items()
        }

    def _bad_exports(self) -> dict[str, tuple[Path, str]]:
        import json

        def rep(obj: object) -> Callable[[Path], None]:
            return lambda e: (e / "report.json").write_text(json.dumps(obj))

        variants = {
            "report-list": (rep([1]), "report.json"),
            "report-no-source": (rep({"dataset": {}}), "source_run"),
            "report-path-number": (rep({"source_run": {"path": 7}, "dataset": {}}), "source_run.path"),
            "report-calibration-string": (
                rep({"source_run": {"path": "x"}, "dataset": {}, "options": {"calibration": "many"}}),
                "options.calibration",
            ),
            "report-garbage": (lambda e: (e / "report.json").write_bytes(b"\xff\xfe{"), "report.json"),
            "report-missing": (lambda e: (e / "report.json").unlink(), "report.json"),
        }
        return {
            name: (self._variant(self.export, f"export-{name}", edit), needle)
            for name, (edit, needle) in variants.items()
        }

    def _bad_fixtures(self) -> dict[str, tuple[Path, str]]:
        import json

        meta = json.loads((HOVER / "fixture.json").read_text())
        out = {}
        variants = {
            "meta-list": ([meta], "fixture.json"),
            "meta-no-end": ({k: v for k, v in meta.items() if k != "end_us"}, "end_us"),
            "meta-end-string": (dict(meta, end_us="soon"), "end_us"),
            "meta-tolerance-string": (dict(meta, tolerance="tight"), "tolerance"),
            "meta-autopilot-system": (dict(meta, autopilot=dict(meta["autopilot"], system=None)), "autopilot.system"),
            "meta-latin1": (None, "UTF-8"),
            "meta-bridge-unknown": (dict(meta, bridge=dict(meta["bridge"], bogus=1)), "bogus"),
            "session-empty": (meta, "session.tlog"),
        }
        for name, (obj, needle) in variants.items():
            root = self.root / "variants" / f"fixture-{name}"
            root.mkdir(parents=True)
            for f in ("session.tlog", "golden.json.gz", "model.onnx", "characterization.json", "c"):
                if f == "session.tlog" and name == "session-empty":
                    (root / f).write_bytes(b"")
                else:
                    os.symlink(HOVER / f, root / f)
            data = '{"format": "caf\xe9"}'.encode("latin-1") if obj is None else json.dumps(obj).encode()
            (root / "fixture.json").write_bytes(data)
            out[name] = (root, needle)
        return out

    def _bad_characterizations(self) -> dict[str, tuple[Path, str]]:
        """Damaged copies of the hover fixture's ``characterization.json``, and the field each must name."""
        import json

        good = json.loads((HOVER / "characterization.json").read_text())
        out = {}
        ragged = [row[:-1] if i == 3 else row for i, row in enumerate(good["cell_waveforms"][0])]
        variants = {
            "not-json": ("{flap_hz: 12", "corrupt"),
            "list": ([good], "the file"),
            "no-wrench": ({k: v for k, v in good.items() if k != "unit_wrench"}, "unit_wrench"),
            "format": (dict(good, format="flapinv-wing-characterization/0"), "format"),
            "wrench-rows": (dict(good, unit_wrench=[r[:5] for r in good["unit_wrench"]]), "unit_wrench"),
            "ragged": (dict(good, cell_waveforms=[ragged, *good["cell_waveforms"][1:]]), "cell_waveforms"),
            "lift-falls": (dict(good, unit_wrench=good["unit_wrench"][::-1]), "unit_wrench"),
            "other-frequency": (dict(good, flap_hz=13.0), "flap_hz"),
            "other-amplitudes": (dict(good, amplitudes=[a * 0.9 for a in good["amplitudes"]]), "amplitudes"),
            "wing-string": (dict(good, wing=dict(good["wing"], rod_mass="light")), "wing.rod_mass"),
        }
        for name, (obj, needle) in variants.items():
            path = self.root / "characterizations" / f"{name}.json"
            path.parent.mkdir(exist_ok=True)
            path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
            out[name] = (path, needle)
        fixture = self.root / "variants" / "fixture-no-characterization"
        fixture.mkdir(parents=True)
        for f in ("session.tlog", "golden.json.gz", "model.onnx", "fixture.json"):
            os.symlink(HOVER / f, fixture / f)
        self.fixture_without_wing = fixture
        return out

    def _latin1_header(self) -> Path:
        def edit(e: Path) -> None:
            h = e / "c" / "flapinv_model.h"
            h.write_bytes(h.read_bytes().replace(b"/* Generated", "/* G\xe9n\xe9r\xe9".encode("latin-1"), 1))

        return self._variant(self.export, "export-latin1-header", edit)


def build_cases(w: World) -> list[Case]:
    """Every case of the corpus."""
    S = str
    run, export, npz, cfg = S(w.run), S(w.export), S(w.npz), S(w.cfg)
    f, d, ro = w.root / "afile", w.root / "adir", w.ro
    below = S(f / "sub")
    cases: list[Case] = []

    def add(cls: str, argv: list[str], *needles: str, prog: str = "flapinv") -> None:
        cases.append(Case(cls, prog, argv, needles))

    # --- output paths: a file where a folder goes, a folder where a file goes, below a file; read-only
    dir_outputs = [
        (["data", "build", "bench-air", "--out"], []),
        (["train", cfg, "--out"], []),
        (["benchmark", "--dataset", "bench-air", "--out"], []),
        (["benchmark", "--dataset", "bench-air", "--results"], []),
        (["ablate", "--dataset", "bench-air", "--out"], []),
        (["ablate", "--dataset", "bench-air", "--results"], []),
        (["sweep", cfg, "--trials", "1", "--out"], []),
        (["firmware", "build", export, "--target", "host", "-o"], []),
        (["simulate", "--out"], []),
        (["hil", "record", "--model", S(HOVER / "model.onnx"), "--out"], []),
        (["demo", "--out"], []),
    ]
    file_outputs = [
        (["data", "plot", npz, "-o"], []),
        (["sweep", cfg, "--trials", "1", "--storage"], []),
        (["firmware", "run", export, "--target", "host", "--json"], []),
        (["autopilot-sim", "--tlog"], []),
        (["autopilot-sim", "--summary"], []),
        (["hil", "replay", S(HOVER), "--summary"], []),
        (["characterize", "-o"], []),
    ]
    dangling = S(w.root / "dangling")
    for argv, _ in dir_outputs + file_outputs:
        add("output-collision", [*argv, dangling], dangling, "symbolic link")
    for argv, _ in dir_outputs:
        add("output-collision", [*argv, S(f)], S(f), "is a file")
        add("output-collision", [*argv, below], below)
        add("output-readonly", [*argv, S(ro / "out")], "read-only")
    for argv, _ in file_outputs:
        add("output-collision", [*argv, S(d)], S(d), "is a folder")
        add("output-collision", [*argv, S(f / "x.json")], S(f))
        add("output-readonly", [*argv, S(ro / "x.json")], "read-only")
    add("output-collision", ["evaluate", S(w.run_eval_file), "--data", npz], "eval", "is a file")
    if w.run_ro_how:
        add("output-readonly", ["evaluate", S(w.run_ro), "--data", npz], "read-only")
    add("output-collision", [run, "-o", S(f)], S(f), prog="flapinv-export")
    add("output-collision", [run, "-o", below], below, prog="flapinv-export")
    add("output-readonly", [run, "-o", S(ro / "e")], "read-only", prog="flapinv-export")
    add("output-collision", [run, "-o", run], "must not contain", prog="flapinv-export")

    # --- JSON: run directories through every verb that reads one
    for name, (bad, needle) in w.bad_runs.items():
        add("json", ["evaluate", S(bad), "--data", npz], needle)
        add("json", [S(bad), "-o", S(w.root / "never")], needle, prog="flapinv-export")
        if name.startswith(("config", "data")):
            add("json", ["simulate", "--model", S(bad), "--out", S(w.root / "never"), "--duration", "0.1"], needle)
    for bad, needle in w.bad_resumes.values():
        add("json", ["train", cfg, "--data", npz, "--out", S(bad), "--resume", "--no-progress"], needle)
    for bad, needle in w.bad_reports.values():
        add("json", ["firmware", "run", S(bad), "--target", "host", "--events", "2"], needle)
    for bad, needle in w.bad_fixtures.values():
        add("json", ["hil", "replay", S(bad), "--lockstep"], needle)
    for bad, needle in w.bad_wings.values():  # wing characterizations, with and without a model
        add(
            "json",
            ["bridge", "--model", S(HOVER / "model.onnx"), "--characterization", S(bad), "--duration", "0.1"],
            S(bad),
            needle,
        )
        add("json", ["bridge", "--characterization", S(bad), "--duration", "0.1"], S(bad), needle)

    # --- corrupt ONNX files given to --model
    for name, path in w.onnx.items():
        p = S(path)
        add("onnx", ["simulate", "--model", p, "--out", S(w.root / "never"), "--duration", "0.1"], p)
        add("onnx", ["bridge", "--model", p, "--duration", "0.1"], p)
        if name in ("random", "truncated", "foreign"):
            add("onnx", ["hil", "record", "--model", p, "--out", S(w.root / "never")], p)
            add("onnx", ["hil", "replay", S(HOVER), "--model", p, "--lockstep"], p)

    # --- numeric options: NaN, ±Inf, 0, negative, words
    bad_positive = ("nan", "inf", "-inf", "0", "-1", "many")
    bad_non_negative = ("nan", "inf", "-1", "x")
    numeric = [
        (["--threads", "{}", "data", "info", npz], ("nan", "0", "-1", "1.5")),
        (["evaluate", run, "--stride", "{}"], ("0", "-2", "nan")),
        (["data", "plot", npz, "--event", "{}", "-o", S(w.root / "never.png")], ("-1", "nan", "1e3x")),
        (["data", "build", "bench-air", "--seed", "{}"], ("-1", "nan")),
        (["benchmark", "--dataset", "bench-air", "--scaling", "{}"], ("nan", "inf", "0", "-2")),
        (["benchmark", "--dataset", "bench-air", "--latency-repeats", "{}"], ("0", "-5", "nan")),
        (["sweep", cfg, "--trials", "{}"], ("0", "-1", "nan", "inf")),
        (["sweep", cfg, "--trials", "1", "--target", "cortex-m4", "--latency-ms", "{}"], bad_positive),
        (["firmware", "build", export, "--target", "host", "--control-hz", "{}"], (*bad_positive, "0.4")),
        (["firmware", "run", export, "--target", "host", "--control-hz", "{}"], ("nan", "inf", "0")),
        (["firmware", "run", export, "--target", "host", "--timeout", "{}"], ("nan", "inf", "0", "-1")),
        (["firmware", "run", export, "--target", "host", "--events", "{}"], ("0", "-3", "nan")),
        (["simulate", "--duration", "{}"], bad_positive),
        (["simulate", "--wing-spread", "{}"], ("nan", "inf", "-0.1", "0.5", "2")),
        (["simulate", "--seed", "{}"], ("-1", "nan")),
        (["simulate", "--threads", "{}"], ("0", "nan")),
        (["bridge", "--duration", "{}"], bad_positive),
        (["bridge", "--heartbeat-timeout", "{}"], ("nan", "inf", "0", "-1")),
        (["bridge", "--setpoint-timeout", "{}"], ("nan", "-1")),
        (["bridge", "--setpoint-rate", "{}"], ("nan", "inf", "0", "-50", "1e9")),
        (["autopilot-sim", "--rate", "{}"], ("nan", "0", "-1")),
        (["autopilot-sim", "--duration", "{}"], ("nan", "inf", "0", "601")),
        (["autopilot-sim", "--wing-spread", "{}"], ("nan", "-1")),
        (["autopilot-sim", "--seed", "{}"], bad_non_negative),
        (["hil", "replay", S(HOVER), "--seek", "{}"], ("nan", "inf", "-1")),
        (["hil", "replay", S(HOVER), "--rate", "{}"], ("nan", "0", "-1", "fast")),
        (["hil", "replay", S(HOVER), "--duration", "{}"], ("nan", "0")),
        (["hil", "replay", S(HOVER), "--seed", "{}"], ("-1", "nan")),
        (
            ["hil", "record", "--model", S(HOVER / "model.onnx"), "--out", S(w.root / "never"), "--rate", "{}"],
            ("nan", "0"),
        ),
    ]
    for template, values in numeric:
        for v in values:
            argv = []
            for a in template:
                if a == "{}" and v.startswith("-"):
                    argv[-1] += f"={v}"  # '--opt -1' would read -1 as an option
                else:
                    argv.append(a.replace("{}", v))
            add("number", argv, v)
    for v in ("0", "-1", "nan"):
        add("number", ["--int8", f"--calibration={v}", run, "-o", S(w.root / "never")], v, prog="flapinv-export")

    # --- encodings: non-UTF-8 TOML configs and C headers
    add("encoding", ["train", S(w.latin1), "--out", S(w.root / "never")], S(w.latin1), "UTF-8")
    add("encoding", ["sweep", S(w.latin1), "--trials", "1", "--out", S(w.root / "never")], S(w.latin1), "UTF-8")
    add(
        "encoding",
        [
            "benchmark",
            "--dataset",
            "toy",
            "--models",
            "lstm",
            "--configs",
            S(w.configs_latin1),
            "--out",
            S(w.root / "never"),
            "--results",
            S(w.root / "never-results"),
        ],
        "UTF-8",
    )
    hdr = w.latin1_header
    add(
        "encoding",
        ["firmware", "build", S(hdr), "--target", "host", "-o", S(w.root / "never")],
        "flapinv_model.h",
        "UTF-8",
    )
    add("encoding", ["firmware", "run", S(hdr), "--target", "host", "--events", "1"], "flapinv_model.h", "UTF-8")

    # --- work that fails after it started must leave nothing: a storage that is no database (no
    # FILE.lock left), C that does not compile (no empty build folder)
    add(
        "output-collision",
        ["sweep", cfg, "--trials", "1", "--storage", S(w.not_a_db), "--out", S(w.root / "never")],
        S(w.not_a_db),
    )
    add(
        "output-collision",
        ["firmware", "build", S(w.broken_c), "--target", "host", "-o", S(w.root / "never" / "fw")],
        "failed",
    )

    # --- names that are not among the choices (beyond the list)
    never = S(w.root / "never")
    for argv, bad in (
        (["simulate", "--scenario", "loop", "--out", never], "loop"),
        (["simulate", "--controller", "pid", "--out", never], "pid"),
        (["simulate", "--vehicle", "hexa", "--out", never], "hexa"),
        (["simulate", "--model", run, "--backend", "tensorrt", "--out", never], "tensorrt"),
        (["autopilot-sim", "--scenario", "loop"], "loop"),
        (["autopilot-sim", "--mode", "rate"], "rate"),
        (["autopilot-sim", "--vehicle", "hexa"], "hexa"),
        (["bridge", "--vehicle", "hexa", "--duration", "0.1"], "hexa"),
        (["characterize", "--vehicle", "hexa", "-o", S(w.root / "never.json")], "hexa"),
        (["firmware", "build", export, "--target", "cortex-m0", "-o", never], "cortex-m0"),
        (["firmware", "build", export, "--target", "host", "--s8-kernel", "turbo", "-o", never], "turbo"),
        (["benchmark", "--dataset", "bench-air", "--models", "gpt", "--out", never, "--results", never], "gpt"),
        (
            [
                "ablate",
                "--dataset",
                "bench-air",
                "--variants",
                "nothing",
                "--configs",
                S(CONFIGS),
                "--out",
                never,
                "--results",
                never,
            ],
            "nothing",
        ),
        (["train", cfg, "--preset", "turbo", "--out", never], "turbo"),
        (["sweep", cfg, "--trials", "1", "--preset", "turbo", "--out", never], "turbo"),
        (["evaluate", run, "--split", "holdout"], "holdout"),
        (["demo", "--out", never, "--from", "deploy-everything"], "deploy-everything"),
        (["hil", "replay", S(HOVER), "--lockstep", "--types", "NOT_A_MESSAGE"], "NOT_A_MESSAGE"),
        (["hil", "replay", S(HOVER), "--inject", "drop=2"], "drop"),
        (["bridge", "--autopilot", "carrier-pigeon:1", "--duration", "0.1"], "carrier-pigeon"),
        (["data", "build", "moon-dust"], "moon-dust"),
        (["data", "info", "moon-dust"], "moon-dust"),
    ):
        add("choice", argv, bad)
    add("choice", ["--calibration-method", "vibes", "--int8", run, "-o", never], "vibes", prog="flapinv-export")
    add("choice", ["--calibration", "8", run, "-o", never], "--int8", prog="flapinv-export")

    # --- missing inputs and the wrong kind of path
    missing = S(w.root / "no-such")
    add("missing", ["evaluate", missing], missing)
    add("missing", [missing, "-o", S(w.root / "never")], missing, prog="flapinv-export")
    add("missing", ["train", missing], missing)
    add("missing", ["train", S(d)], S(d))
    add("missing", ["firmware", "build", missing, "--target", "host", "-o", S(w.root / "never")], missing)
    add("missing", ["simulate", "--model", missing, "--out", S(w.root / "never")], missing)
    add("missing", ["bridge", "--model", missing, "--duration", "0.1"], missing)
    add("missing", ["hil", "replay", missing], missing)
    add("missing", ["hil", "replay", S(w.fixture_without_wing), "--lockstep"], "characterization.json")
    add("missing", ["bridge", "--duration", "0.1"], "--characterization", "flapinv characterize")
    add(
        "missing",
        ["bridge", "--model", S(w.lonely_model), "--duration", "0.1"],
        S(w.lonely_model.parent / "characterization.json"),
        "flapinv characterize",
    )
    add("missing", ["bridge", "--characterization", missing, "--duration", "0.1"], missing)
    add("missing", ["characterize", "--model", missing], missing)
    add("missing", ["characterize"], "-o/--out")
    add("missing", ["data", "info", missing], missing)
    add("number", ["data", "info", S(w.single_samples)], S(w.single_samples), "single sample")
    add("number", ["data", "info", S(w.short_events), "--feature-win", "256"], S(w.short_events), "feature_win")
    add("number", ["train", S(w.huge_cfg), "--out", S(w.root / "never"), "--no-progress"], "model_args", "parameters")
    add("missing", ["sweep", missing, "--trials", "1", "--out", S(w.root / "never")], missing)
    return cases


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Iterator[World]:
    w = World(tmp_path_factory.mktemp("corpus"))
    yield w
    _undo_readonly(w.ro, w.ro_how)
    _undo_readonly(w.run_ro, w.run_ro_how)


def _failures(w: World, cases: list[Case]) -> tuple[list[str], Counter]:
    """Run every case; one message per broken promise, and the cases run per class."""
    problems, ran = [], Counter()
    for case in cases:
        if case.cls == "output-readonly" and w.ro_how is None:
            continue
        before = snapshot(w.root)
        res = run_case(case, w.cwd)
        after = snapshot(w.root)
        ran[case.cls] += 1
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        why = []
        if res.exception:
            why.append("traceback: " + res.exception.strip().splitlines()[-1])
        if res.rc != 2:
            why.append(f"exit {res.rc}")
        if len(lines) != 1:
            why.append(f"{len(lines)} stderr lines")
        elif not lines[0].startswith(f"{case.prog}: error: "):
            why.append("no 'PROG: error:' prefix")
        else:
            line = lines[0]
            missing = [n for n in case.needles if n not in line]
            if missing:
                why.append(f"line lacks {missing}")
            if ";" not in line and "(see " not in line:
                why.append("no fix after ';'")
        if before != after:
            changed = sorted(set(before) ^ set(after) | {k for k in before if k in after and before[k] != after[k]})
            why.append(f"files changed: {changed[:4]}")
            _restore(w, before, after)
        if why:
            problems.append(f"{case.name}\n    {'; '.join(why)}\n    stderr: {res.stderr.strip()[:400]}")
    return problems, ran


def _restore(w: World, before: dict, after: dict) -> None:
    """Remove what a failed case created, so the next cases start from the same world."""
    for rel in sorted(set(after) - set(before), key=len, reverse=True):
        p = w.root / rel
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


def test_corpus_size_by_class(world: World) -> None:
    counts = Counter(c.cls for c in build_cases(world))
    print(
        "\nbad-input corpus by class: "
        + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        + f"; total {sum(counts.values())}"
    )
    for cls, least in MIN_BY_CLASS.items():
        assert counts[cls] >= least, (cls, counts[cls])


def test_every_bad_input_is_one_line_exit_2_and_touches_nothing(world: World) -> None:
    problems, ran = _failures(world, build_cases(world))
    print("\nran by class: " + ", ".join(f"{k} {v}" for k, v in sorted(ran.items())))
    assert not problems, f"{len(problems)} of {sum(ran.values())} cases failed:\n" + "\n".join(problems)


def test_killed_swaps_and_writes_are_cleaned_up_on_the_next_run(tmp_path: Path) -> None:
    """A ``.NAME.XXXXXXXX.old`` left by a swap killed after its first rename is restored (the
    target was gone) or removed (the target exists); stale atomic-write temp files in a run
    directory are removed by the next training, fresh ones (a live writer's) kept."""
    import time

    from flapinv.atomic import atomic_dir, remove_stale_temp_dirs, remove_stale_temp_files

    out = tmp_path / "export"
    old = tmp_path / ".export.abcd1234.old"
    old.mkdir()
    (old / "report.json").write_text("previous")
    assert remove_stale_temp_dirs(out) == [old]
    assert (out / "report.json").read_text() == "previous" and not old.exists()
    old.mkdir()
    (old / "report.json").write_text("older")
    with atomic_dir(out) as tmp:
        (tmp / "report.json").write_text("new")
    assert (out / "report.json").read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["export"]

    run = tmp_path / "run"
    (run / "state").mkdir(parents=True)
    stale = [run / ".metrics.jsonl.k2j4h5g6.tmp", run / "state" / ".state.abcdefgh.safetensors.tmp"]
    fresh = run / ".config.json.zzzzzzzz.tmp"
    keep = [run / "notes.tmp", run / ".config.json.tmp"]
    for path in [*stale, fresh, *keep]:
        path.write_text("partial")
    for path in [*stale, *keep]:
        os.utime(path, (time.time() - 3600, time.time() - 3600))
    removed = remove_stale_temp_files(run) + remove_stale_temp_files(run / "state")
    assert sorted(removed) == sorted(stale)
    assert fresh.exists() and all(p.exists() for p in keep)


def test_an_export_killed_mid_run_leaves_a_temp_folder_the_next_export_removes(world: World, tmp_path: Path) -> None:
    """SIGKILL an export while it writes its temporary folder: the previous export stays intact and
    the next export to the same target removes the killed one's ``.NAME.XXXXXXXX.tmp``."""
    import signal
    import time

    from flapinv.atomic import temp_dir_pattern

    out = tmp_path / "export"
    exe = [str(Path(sys.executable).parent / "flapinv-export"), str(world.run), "-o", str(out), "--force"]
    subprocess.run(exe, check=True, capture_output=True, timeout=300)
    before = (out / "report.json").read_bytes()
    pattern = temp_dir_pattern(out)

    def temps() -> list[Path]:
        return [p for p in tmp_path.iterdir() if pattern.fullmatch(p.name)]

    proc = subprocess.Popen(exe, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not temps() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert temps(), "the export finished before it could be killed"
    assert (out / "report.json").read_bytes() == before
    subprocess.run(exe, check=True, capture_output=True, timeout=300)
    assert not temps() and (out / "report.json").exists()


def test_console_scripts_behave_as_main(world: World) -> None:
    """A sample of the corpus through real processes (the console scripts' module entry points):
    the same exit code and single stderr line as in process, nothing written."""
    cases = build_cases(world)
    sample = [
        next(c for c in cases if c.cls == cls and c.prog == prog)
        for cls, prog in (
            ("number", "flapinv"),
            ("json", "flapinv"),
            ("onnx", "flapinv"),
            ("output-collision", "flapinv-export"),
        )
    ]
    module = {"flapinv": "flapinv", "flapinv-export": "flapinv.export.cli"}
    before = snapshot(world.root)
    for case in sample:
        proc = subprocess.run(
            [sys.executable, "-m", module[case.prog], *case.argv],
            capture_output=True,
            text=True,
            cwd=world.cwd,
            timeout=300,
        )
        here = run_case(case, world.cwd)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, (case.name, proc.stderr)
        assert lines[0] == here.stderr.strip(), case.name
    assert snapshot(world.root) == before
