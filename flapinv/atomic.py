"""Atomic writes: build a file or folder under a temporary name in the target folder, then rename."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from flapinv.errors import FlapinvError

try:
    import fcntl
except ImportError:  # no flock: stale folders are never removed
    fcntl = None  # type: ignore[assignment]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it onto ``path``.

    On any exception the temporary file is removed and ``path`` is left untouched, so a
    crash never leaves a half-written artifact. ``suffix`` keeps extensions that writers
    such as ``numpy.savez`` insist on (``.npz``).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix + ".tmp", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the file normal permissions
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _lock_dir(path: Path) -> int | None:
    """An open descriptor holding an exclusive flock on folder ``path``, or None if it is taken or unsupported."""
    if fcntl is None:
        return None
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def temp_dir_pattern(path: str | os.PathLike) -> re.Pattern[str]:
    """Names :func:`atomic_dir` gives its temporary folders for ``path``: ``.NAME.XXXXXXXX.tmp``."""
    return re.compile(re.escape(f".{Path(path).name}.") + r"[a-z0-9_]{8}\.tmp")


def old_dir_pattern(path: str | os.PathLike) -> re.Pattern[str]:
    """Names :func:`atomic_dir` gives the previous ``path`` while swapping: ``.NAME.XXXXXXXX.old``."""
    return re.compile(re.escape(f".{Path(path).name}.") + r"[a-z0-9_]{8}\.old")


def remove_stale_temp_dirs(path: str | os.PathLike) -> list[Path]:
    """Clean up after :func:`atomic_dir` runs that were killed next to ``path``.

    Only folders (not links or files) named exactly as :func:`temp_dir_pattern` or
    :func:`old_dir_pattern` are touched, and only when no live process holds their lock.
    A stale temporary folder is removed. A stale set-aside previous version is removed when
    ``path`` exists (the swap had finished) and renamed back onto ``path`` when it does not
    (the run was killed between the two renames), so no version is ever lost. Returns the
    removed (or restored) folders.
    """
    target = Path(path)
    tmp_pattern, old_pattern = temp_dir_pattern(target), old_dir_pattern(target)
    done = []
    try:
        entries = [
            e for e in os.scandir(target.parent) if tmp_pattern.fullmatch(e.name) or old_pattern.fullmatch(e.name)
        ]
    except OSError:
        return []
    for entry in sorted(entries, key=lambda e: e.name):
        if not entry.is_dir(follow_symlinks=False):
            continue
        fd = _lock_dir(Path(entry.path))
        if fd is None:
            continue
        try:
            if old_pattern.fullmatch(entry.name) and not (target.exists() or target.is_symlink()):
                os.rename(entry.path, target)
            else:
                shutil.rmtree(entry.path, ignore_errors=True)
        except OSError:
            continue
        finally:
            os.close(fd)
        done.append(Path(entry.path))
    return done


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh temporary folder next to ``path``; on success swap it into place.

    An existing ``path`` is replaced (the caller decides whether that is allowed). On any
    exception the temporary folder is removed and ``path`` is left untouched. The folder is
    flock-ed while in use; what killed earlier runs left is cleaned up first
    (:func:`remove_stale_temp_dirs`).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_dirs(target)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    lock = _lock_dir(tmp)
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; give the folder normal permissions
        yield tmp
        if target.exists() or target.is_symlink():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent))
            old.rmdir()
            held = _lock_dir(target) if target.is_dir() and not target.is_symlink() else None
            try:  # locked while set aside, so a concurrent clean-up neither removes nor restores it
                target.rename(old)
                tmp.rename(target)
                if old.is_dir() and not old.is_symlink():
                    shutil.rmtree(old, ignore_errors=True)
                else:
                    old.unlink()
            finally:
                if held is not None:
                    os.close(held)
        else:
            tmp.rename(target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if lock is not None:
            os.close(lock)


def check_output_path(path: str | os.PathLike, kind: str, what: str) -> Path:
    """Refuse, before any work starts, an output ``path`` that cannot be written as a ``kind``
    (``"file"`` or ``"dir"``): a file where a folder is wanted or the reverse, a file in the way
    of a folder to create, a broken symbolic link, or a read-only location. ``what`` names the option in the message."""
    p = Path(path)
    name = f"{what} {p}" if what else str(p)
    if p.is_symlink() and not p.exists():
        raise FlapinvError(f"{name}: is a broken symbolic link; remove it or give another path")
    if kind == "dir" and p.exists() and not p.is_dir():
        raise FlapinvError(f"{name}: is a file, not a folder; give a folder path or move the file away")
    if kind == "file" and p.is_dir():
        raise FlapinvError(f"{name}: is a folder, not a file; give a file path")
    probe = p
    while not (probe.exists() or probe.is_symlink()) and probe != probe.parent:
        probe = probe.parent
    if probe != p and not probe.is_dir():
        raise FlapinvError(
            f"{name}: {probe} is a file, not a folder, so nothing can be made below it; choose another path"
        )
    targets = [p.parent if probe == p else probe] + ([p] if probe == p and kind == "dir" else [])
    for t in targets:
        if not os.access(t if str(t) else ".", os.W_OK | os.X_OK):
            raise FlapinvError(f"{name}: {t} is read-only; choose a writable location")
    return p


ATOMIC_FILE_TEMP = re.compile(r"\..+\.[a-z0-9_]{8}(\.[A-Za-z0-9]+)?\.tmp")
STALE_AFTER_S = 600.0


def remove_stale_temp_files(folder: str | os.PathLike[str], older_than_s: float = STALE_AFTER_S) -> list[Path]:
    """Remove the temporary files killed :func:`atomic_path` writes left in ``folder``
    (``.NAME.XXXXXXXX[.ext].tmp``, regular files only) that are older than ``older_than_s``
    (a live write's file is fresh). Returns the removed files."""
    import time

    removed = []
    now = time.time()
    try:
        entries = list(os.scandir(os.fspath(folder)))
    except OSError:
        return []
    for entry in entries:
        try:
            if (
                ATOMIC_FILE_TEMP.fullmatch(entry.name)
                and entry.is_file(follow_symlinks=False)
                and now - entry.stat(follow_symlinks=False).st_mtime > older_than_s
            ):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            continue
    return removed
