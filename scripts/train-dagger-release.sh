#!/usr/bin/env bash
# One DAgger round from the release (issue 12, session 13): the deployed model, with its
# decoding options (speed envelope, yield stops, held on the line), drives 300 training
# scenarios no earlier round used (gen-train files 988-1287, two collectors, one per core); the
# expert labels every 5th state it reaches; then one fine-tune epoch from the release's weights
# (models/configs/cpu-dagger-release.json: 500 steps of 32 at a 1e-4 peak) on the augmented
# dataset plus those states, listed REPEAT times (default 12). The export applies the release's
# decoding options. Nothing is released by this script: compare runs/r6-final.onnx with the
# release on a fresh seed first.
#
#   bash scripts/train-dagger-release.sh [DATA_ROOT] [RUNS_ROOT]
#
# Every step is skipped when its output is there; the training resumes from its last epoch.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
data="${1:-/work/data}"
runs="${2:-/work/runs}"
repeat="${REPEAT:-12}"
cd "$root"
source scripts/env.sh
cargo build --release -p scenario-gen -p dataset -p learned-planner -p sil --bins
mkdir -p "$data" "$runs"
[ -d "$data/gen-train" ] || target/release/scenario-gen generate --out "$data/gen-train" --count 2450 --seed 7001 --cap-per-type 350 --bin-only
[ -f "$data/ds-cl/manifest.json" ] || target/release/build-dataset --out "$data/ds-cl" --config models/configs/dataset-closed-loop.json "$data/gen-train"
if [ ! -f "$data/visited-r6.jsonl" ]; then
  files=("$data"/gen-train/*.bin)
  target/release/dagger-collect --scenarios "${files[@]:987:150}" --model models/release/emoe.onnx --every 5 --out "$data/visited-r6a.jsonl" &
  target/release/dagger-collect --scenarios "${files[@]:1137:150}" --model models/release/emoe.onnx --every 5 --out "$data/visited-r6b.jsonl"
  wait
  cat "$data/visited-r6a.jsonl" "$data/visited-r6b.jsonl" > "$data/visited-r6.jsonl"
fi
[ -f "$data/ds-visited-r6/manifest.json" ] || target/release/build-dataset --out "$data/ds-visited-r6" \
  --config models/configs/dataset-dagger.json --visited "$data/visited-r6.jsonl" "$data/gen-train"
v6=()
for _ in $(seq "$repeat"); do v6+=("$data/ds-visited-r6"); done
(cd models && python -m emoe.train --out "$runs/r6" --config configs/cpu-dagger-release.json \
  --init-from release/emoe-full.pt --init-partial --resume --data "$data/ds-cl" "${v6[@]}")
on_line=left_turn_junction=0.05,straight_junction=0.05,right_turn_junction=0.05,roundabout=0.05,u_turn=0.05,other=0.05,straight=0.05
[ -f "$runs/r6-final.onnx" ] || (cd models && python -m emoe.export --checkpoint "$runs/r6/last.pt" --speed-envelope \
  --lateral-limit "$on_line" --lateral-return 50 \
  --yield --yield-horizon 2.5 --out "$runs/r6-final.onnx")
