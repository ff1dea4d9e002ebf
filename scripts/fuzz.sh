#!/usr/bin/env bash
# The border fuzzer's benchmark run: ten million inputs over every border (scenario JSON and
# bincode, the four messages, the live-feed inputs, control requests, model files with a share
# loaded by ONNX Runtime, planner.toml), through the code that takes them in the pipeline.
# Writes docs/results/fuzz.{json,md}; exits non-zero on any crash. CI runs the smoke
# (tests/fuzz/tests/smoke.rs) instead. A crash is replayed with the line the run prints.
#   bash scripts/fuzz.sh [OUT_DIR] [SEED]
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
OUT=${1:-docs/results/fuzz}
SEED=${2:-20261218}
cargo build --release -p border-fuzz
budget="ego_status=3000000,object_list=2000000,control_request=2000000,feature_tensors=1500000"
budget+=",plan_candidates=600000,planner_toml=400000,perception_frame=300000"
budget+=",scenario_bincode=150000,scenario_json=50000,onnx_model=5000"
"${CARGO_TARGET_DIR:-target}/release/fuzz-borders" --seed "$SEED" --budget "$budget" \
  --out "$OUT" --root .
rm -rf "$OUT/scratch"
echo "wrote $OUT/fuzz.md"
