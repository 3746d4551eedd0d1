"""The stages of ``flapinv demo`` and their cache: each stage reruns only when its inputs change.

A stage is a list of ``flapinv`` commands run as subprocesses (stdout and stderr into
``OUT/demo/logs/<stage>.log``, so a failure names the stage, the cause — the last line of its
log — and the log file) plus the files it must leave behind. Its cache key is the sha256 of
its commands, the contents of its input files, the keys of the stages before it and the
source code of flapinv (``*.py``, C sources, TOML, XML of the package folders); when
``OUT/demo/state/<stage>.json`` holds the same key and every output exists, the stage is
skipped. A stage's state is written only after it succeeded, so a failure leaves everything
finished before it intact, and the next run starts at the failed stage. A stage killed or failed
with the same key resumes (training continues from its last epoch); with a changed key the
folders it owns are cleared and it starts over.
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from flapinv.atomic import write_text_atomic
from flapinv.errors import FlapinvError
from flapinv.resources import package_dir

SOURCE_PACKAGES = ("flapinv", "flapinv.export", "flapinv.controller", "flapinv.firmware_sim", "flapinv.mavlink_bridge")
SOURCE_SUFFIXES = (".py", ".c", ".h", ".toml", ".xml", ".ld")
PROGRESS_S = 30.0


def _tail(path: Path, start: int) -> str:
    """The last non-empty line (``\\r`` or ``\\n`` separated) of ``path`` after byte ``start``."""
    with open(path, "rb") as f:
        f.seek(max(start, 0))
        text = f.read().decode("utf-8", errors="replace")
    lines = [ln.strip() for ln in text.replace("\r", "\n").splitlines() if ln.strip()]
    return lines[-1] if lines else ""


@dataclass(frozen=True)
class Command:
    """One subprocess: ``argv`` (``flapinv …`` runs this interpreter's flapinv), if set a file that
    receives its stdout, and whether it takes ``--resume`` when its stage is rerun after being killed."""

    argv: tuple[str, ...]
    stdout: Path | None = None
    resumable: bool = False

    def resolved(self, resuming: bool = False) -> list[str]:
        """The argv to run (``--resume`` added to a resumable command when its stage was killed)."""
        head, *rest = self.argv
        if self.resumable and resuming:
            rest.append("--resume")
        if head == "flapinv":
            return [sys.executable, "-m", "flapinv", *rest]
        if head == "flapinv-export":
            return [sys.executable, "-m", "flapinv.export.cli", *rest]
        return [head, *rest]

    def text(self) -> str:
        return " ".join(shlex.quote(a) for a in self.argv)


@dataclass(frozen=True)
class Stage:
    """``name``, one-line ``description``, ``commands``, ``inputs`` (files whose content is part of
    the key), ``outputs`` (files that must exist afterwards), ``clean`` (folders it owns, removed before
    a fresh run); ``python`` runs in-process after the commands (the report)."""

    name: str
    description: str
    commands: tuple[Command, ...] = ()
    inputs: tuple[Path, ...] = ()
    outputs: tuple[Path, ...] = ()
    clean: tuple[Path, ...] = ()
    python: Callable[[], object] | None = field(default=None, compare=False)


def source_hash() -> str:
    """sha256 over flapinv's source files but the demo's own, wherever the packages are (a checkout
    or an installed wheel): a code change reruns every stage; the report stage lists the demo's
    folder as an input instead."""
    h = hashlib.sha256()
    demo = package_dir("flapinv.demo")
    seen: set[Path] = set()  # an installed flapinv/ holds the other packages: hash each file once
    for package in SOURCE_PACKAGES:
        base = package_dir(package)
        for p in sorted(base.rglob("*")):
            if p in seen or not p.is_file() or p.suffix not in SOURCE_SUFFIXES:
                continue
            seen.add(p)
            if "__pycache__" not in p.parts and demo not in p.parents:
                h.update(f"{package}/{p.relative_to(base)}".encode())
                h.update(p.read_bytes())
    return h.hexdigest()


def _file_hash(path: Path) -> str:
    h = hashlib.sha256()
    if path.is_dir():
        for p in sorted(path.rglob("*")):
            if p.is_file() and "__pycache__" not in p.parts:
                h.update(str(p.relative_to(path)).encode())
                h.update(p.read_bytes())
    elif path.is_file():
        h.update(path.read_bytes())
    else:
        raise FlapinvError(f"demo: input {path} does not exist")
    return h.hexdigest()


def stage_key(stage: Stage, previous: str, code: str) -> str:
    blob = {
        "stage": stage.name,
        "commands": [c.text() for c in stage.commands],
        "stdout": [str(c.stdout) for c in stage.commands],
        "outputs": [str(p) for p in stage.outputs],
        "inputs": {str(p): _file_hash(p) for p in stage.inputs},
        "previous": previous,
        "code": code,
    }
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()


class Runner:
    """Runs ``stages`` in order under ``out`` (state and logs in ``out/demo``), printing one
    progress line per stage."""

    def __init__(self, stages: Sequence[Stage], out: Path, log: Callable[[str], None] | None = None) -> None:
        self.stages = list(stages)
        self.out = Path(out)
        self.state_dir = self.out / "demo" / "state"
        self.log_dir = self.out / "demo" / "logs"
        self.log = log or (lambda line: print(line, flush=True))

    def state_path(self, stage: Stage) -> Path:
        return self.state_dir / f"{stage.name}.json"

    def cached(self, stage: Stage, key: str) -> dict | None:
        path = self.state_path(stage)
        if not path.is_file():
            return None
        try:
            state = json.loads(path.read_text())
        except ValueError:
            return None
        if not isinstance(state, dict) or state.get("key") != key or not all(p.exists() for p in stage.outputs):
            return None
        return state

    def run(self, start: str | None = None) -> list[dict]:
        """Run (or skip) every stage; ``start`` forces that stage and all after it to rerun."""
        names = [s.name for s in self.stages]
        if start is not None and start not in names:
            raise FlapinvError(f"--from {start!r}: unknown stage; choose one of {', '.join(names)}")
        code = source_hash()
        previous = ""
        forced = False
        results = []
        n = len(self.stages)
        for i, stage in enumerate(self.stages, 1):
            forced = forced or stage.name == start
            key = stage_key(stage, previous, code)
            state = None if forced else self.cached(stage, key)
            prefix = f"[{i}/{n}] {stage.name:10s}"
            if state is not None:
                self.log(f"{prefix} cached ({state['seconds']:.0f} s when it ran) — {stage.description}")
            else:
                self.log(f"{prefix} running — {stage.description}")
                state = self._execute(stage, key, i)
                self.log(f"{prefix} done in {state['seconds']:.0f} s")
            results.append(state)
            previous = key
        return results

    def _execute(self, stage: Stage, key: str, order: int) -> dict:
        """Run one stage. Killed before with the same key → its resumable commands resume; otherwise
        the folders it owns are cleared first (changed inputs train from scratch)."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.state_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{stage.name}.log"
        marker = self.state_dir / f"{stage.name}.running"
        resuming = marker.is_file() and marker.read_text().strip() == key
        if not resuming:
            for folder in stage.clean:
                shutil.rmtree(folder, ignore_errors=True)
        marker.write_text(key + "\n")
        t0 = time.perf_counter()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(log_path, "w", encoding="utf-8") as log:
            for cmd in stage.commands:
                log.write(f"$ {cmd.text()}\n")
                log.flush()
                start = log.tell()
                rc, stdout = self._subprocess(stage, cmd, log, log_path, env, resuming)
                if rc != 0:
                    self._fail(stage, f"`{cmd.text()}` exited {rc}", _tail(log_path, start), log_path)
                if cmd.stdout is not None:
                    write_text_atomic(cmd.stdout, stdout)
            if stage.python is not None:
                try:
                    stage.python()
                except Exception as exc:
                    log.write(f"{type(exc).__name__}: {exc}\n")
                    self._fail(stage, type(exc).__name__, str(exc), log_path)
        missing = [str(p) for p in stage.outputs if not p.exists()]
        if missing:
            self._fail(stage, f"did not write {missing[0]}", "", log_path)
        state = {
            "stage": stage.name,
            "order": order,
            "key": key,
            "seconds": time.perf_counter() - t0,
            "commands": [c.text() for c in stage.commands],
            "log": str(log_path),
        }
        write_text_atomic(self.state_path(stage), json.dumps(state, indent=2) + "\n")
        marker.unlink()
        return state

    def _subprocess(
        self, stage: Stage, cmd: Command, log: IO[str], log_path: Path, env: dict[str, str], resuming: bool
    ) -> tuple[int, str]:
        """Run ``cmd`` with its output appended to ``log``; every ``PROGRESS_S`` print the log's
        last line (the command's progress bar or message). Returns (exit code, stdout if kept)."""
        keep = cmd.stdout is not None
        proc = subprocess.Popen(
            cmd.resolved(resuming), stdout=subprocess.PIPE if keep else log, stderr=log, text=True, env=env
        )
        if keep:
            out, _ = proc.communicate()
            log.write(out)
            log.flush()
            return proc.returncode, out
        t_last = time.monotonic()
        while proc.poll() is None:
            time.sleep(0.5)
            if time.monotonic() - t_last >= PROGRESS_S:
                t_last = time.monotonic()
                log.flush()
                self.log(f"      {stage.name}: {_tail(log_path, 0)[-150:]}")
        return proc.returncode, ""

    @staticmethod
    def _fail(stage: Stage, what: str, output: str, log_path: Path) -> None:
        lines = [ln for ln in output.replace("\r", "\n").strip().splitlines() if ln.strip()]
        cause = lines[-1].strip() if lines else what
        raise FlapinvError(
            f"demo stage {stage.name!r} failed: {what}: {cause} (log: {log_path}); "
            f"fix it and rerun, finished stages are kept"
        )
