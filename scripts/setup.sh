#!/usr/bin/env bash
# Set up a fresh machine for flapinv: system packages (as root, via apt), a virtual
# environment in .venv and the package with its test extras at the versions of requirements.lock.
# Safe to re-run; a re-run with unchanged pyproject.toml and requirements.lock skips pip (stamp in
# .venv). `--test` adds what only the tests need.
set -euo pipefail
cd "$(dirname "$0")/.."

# gcc builds the exported C kernel for the host; arm-none-eabi-gcc + newlib build the
# Cortex-M firmware and qemu-system-arm runs it (netduinoplus2 M4F, mps2-an500 M7).
APT_PACKAGES=(gcc gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)
# headless Chromium renders the demo report in tests/test_demo.py; clang builds the exported C a
# second time (warnings are errors under both compilers, tests/test_export_c.py).
if [ "${1:-}" = "--test" ]; then APT_PACKAGES+=(chromium-headless-shell clang); fi

missing=()
for p in "${APT_PACKAGES[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ "${#missing[@]}" -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi

PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
stamp=".venv/.flapinv-setup"
want="$(cat pyproject.toml requirements.lock scripts/setup.sh | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  # torch is pinned (CPU build): install it first so nothing pulls a CUDA build. Then the exact
  # versions the tests passed with (requirements.lock, written by scripts/lock.py), then flapinv
  # itself without resolving anything again.
  .venv/bin/python -m pip install --quiet --disable-pip-version-check torch==2.13.0
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements.lock
  .venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps -e ".[test]"
  echo "$want" > "$stamp"
fi
