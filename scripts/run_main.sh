#!/usr/bin/env bash
# The main job on a fresh machine: set up, then `flapinv demo` — build the default datasets,
# train the quick Seq2Seq+ASL model, evaluate, flapinv-export --int8, the embedded preset on
# emulated Cortex-M4F with its budget verdict, closed-loop hover and roll step, the pair's yaw turn
# with split-cycle strokes, a lockstep HIL replay through the MAVLink bridge, and one report
# (out/report/index.md and index.html).
# Stages are cached: a second run only redoes what changed. Extra arguments go to flapinv demo
# (e.g. --from export). Outputs under $FLAPINV_OUT (default out/).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/flapinv demo --out "${FLAPINV_OUT:-out}" "$@"
