#!/usr/bin/env bash
# The whole test suite on a fresh machine: set up (with the test-only packages), then run pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --test
.venv/bin/python -m pytest -q
