#!/usr/bin/env bash
# The main job on a fresh machine: set up, then build the default datasets and summarize them.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/flapinv data build all
