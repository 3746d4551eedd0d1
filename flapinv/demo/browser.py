"""Open an HTML file in headless Chromium: count its images that loaded, take a screenshot."""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from flapinv.errors import FlapinvError

CANDIDATES = ("chromium-headless-shell", "chromium", "chromium-browser", "google-chrome")


def chromium() -> str:
    """Path of a Chromium binary (the test setup installs Debian's chromium-headless-shell)."""
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    raise FlapinvError("no Chromium found; install chromium-headless-shell (apt) or chromium")


def _run(args: list[str], timeout: float) -> str:
    with tempfile.TemporaryDirectory(prefix="flapinv-chromium-") as profile:
        proc = subprocess.run(
            [
                chromium(),
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                f"--user-data-dir={profile}",
                "--virtual-time-budget=5000",
                *args,
            ],
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    if proc.returncode != 0:
        raise FlapinvError(f"chromium failed ({proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}")
    return proc.stdout


def images_loaded(html: Path, timeout: float = 120.0) -> tuple[int, int]:
    """(images in the page, images that loaded with a non-zero size), read from the attributes the
    report's load handler sets on ``<body>``."""
    dom = _run(["--dump-dom", Path(html).resolve().as_uri()], timeout)
    total = re.search(r'data-images="(\d+)"', dom)
    loaded = re.search(r'data-images-loaded="(\d+)"', dom)
    if not total or not loaded:
        raise FlapinvError(f"{html}: the page did not report its images (load handler missing or did not run)")
    return int(total.group(1)), int(loaded.group(1))


def screenshot(html: Path, png: Path, width: int = 1200, height: int = 4000, timeout: float = 120.0) -> Path:
    """A full-width screenshot of ``html`` (the top ``height`` pixels)."""
    _run(
        [f"--screenshot={Path(png).resolve()}", f"--window-size={width},{height}", Path(html).resolve().as_uri()],
        timeout,
    )
    return png
