#!/usr/bin/env bash
# The main job on a fresh machine: set up; build the default datasets and summarize them;
# train, evaluate and export (ONNX fp32/int8, C kernel, parity report) the paper's
# Seq2Seq+ASL model on each with the quick preset; train and export the embedded preset and
# run it in the firmware simulation (host, emulated Cortex-M4F and Cortex-M7) against the
# latency budget; fly the bench-air model in the closed-loop controller simulation.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
FLAPINV=.venv/bin/flapinv
OUT="${FLAPINV_OUT:-out}"

# train CONFIG NAME: quick-preset run (resumed if a previous one was cut), evaluation, int8 export.
train_evaluate_export() {
  local run="$OUT/runs/$2-quick" resume=""
  [ -f "$run/state/trainer.json" ] && resume=--resume
  $FLAPINV train "$1" --preset quick --out "$run" $resume
  $FLAPINV evaluate "$run"
  .venv/bin/flapinv-export --int8 "$run" -o "$OUT/exports/$2-quick" --force
}

$FLAPINV data build all
for ds in bench-air oil-bayiz; do
  train_evaluate_export "configs/$ds-seq2seq-asl.toml" "$ds-seq2seq-asl"
done
train_evaluate_export configs/bench-air-seq2seq-asl-embedded.toml bench-air-seq2seq-asl-embedded
for target in host cortex-m4 cortex-m7; do
  $FLAPINV firmware run "$OUT/exports/bench-air-seq2seq-asl-embedded-quick" --target "$target" --events test --check-budget
done
for scenario in hover step-roll; do
  $FLAPINV simulate --scenario "$scenario" --model "$OUT/runs/bench-air-seq2seq-asl-quick" --out "$OUT/sim/$scenario"
done
