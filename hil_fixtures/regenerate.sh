#!/usr/bin/env bash
# Regenerate every HIL fixture deterministically (lockstep: same model and code → identical files).
# MODEL defaults to the model the fixtures carry; pass another ONNX file or export folder (e.g. the
# embedded preset's export of the README's main command) to re-record them with it. The model's
# exported C (c/ beside it) travels along: the bridge runs an MCU-sized model through it.
set -euo pipefail
cd "$(dirname "$0")/.."
FLAPINV="${FLAPINV:-.venv/bin/flapinv}"
MODEL="${1:-hil_fixtures/hover/model.onnx}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
src="$MODEL"
if [ -d "$src" ]; then src="$src/model_fp32.onnx"; fi
cp "$src" "$tmp/model.onnx"
if [ -d "$(dirname "$src")/c" ]; then cp -r "$(dirname "$src")/c" "$tmp/c"; fi  # the exported C: the bridge's auto backend
$FLAPINV hil record --model "$tmp/model.onnx" --out hil_fixtures/hover --scenario hover --mode attitude --duration 60
$FLAPINV hil record --model "$tmp/model.onnx" --out hil_fixtures/step-roll --scenario step-roll --mode attitude --duration 4
$FLAPINV hil record --model "$tmp/model.onnx" --out hil_fixtures/gust --scenario gust --mode wrench --duration 3
du -sh hil_fixtures
