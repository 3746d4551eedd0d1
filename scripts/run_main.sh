#!/usr/bin/env bash
# The main job on a fresh machine: set up, build the default datasets and summarize them,
# then train and evaluate the paper's Seq2Seq+ASL model on each with the quick preset and
# export it (ONNX fp32/int8, C arrays and kernel, parity report).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
FLAPINV=.venv/bin/flapinv
OUT="${FLAPINV_OUT:-out}"
$FLAPINV data build all
for ds in bench-air oil-bayiz; do
  run="$OUT/runs/$ds-seq2seq-asl-quick"
  if [ -f "$run/state/trainer.json" ]; then resume=--resume; else resume=; fi
  $FLAPINV train "configs/$ds-seq2seq-asl.toml" --preset quick --out "$run" $resume
  $FLAPINV evaluate "$run"
  .venv/bin/flapinv-export --int8 "$run" -o "$OUT/exports/$ds-seq2seq-asl-quick" --force
done
