#!/usr/bin/env bash
# One DAgger round from the release (issue 12; the recipe of session 13, round r6, run again as
# r7 in session 24): the deployed model, with its decoding options (speed envelope, yield stops,
# held on the line, the speed-limit cap), drives 300 training scenarios no earlier round used
# (gen-train files FIRST+1 .. FIRST+300, two collectors, one per core); the expert labels every
# 5th state it reaches; then one fine-tune epoch from the release's weights
# (models/configs/cpu-dagger-release.json: 500 steps of 32 at a 1e-4 peak) on the augmented
# dataset plus those states, listed REPEAT times (default 12). The export applies the release's
# decoding options. Nothing is released by this script: compare runs/ROUND-final.onnx with the
# release on a fresh seed first.
#
#   [ROUND=r7] [FIRST=1287] bash scripts/train-dagger-release.sh [DATA_ROOT] [RUNS_ROOT]
#
# Rounds so far: r5 drove files 688-987, r6 988-1287 (the session-13 release, from the session-12
# weights), r7 1288-1587 (session 24, from the session-13 weights: not released, dev140 top-1
# -0.70 and real five 68.55 / 86.58 against 70.80 / 89.99; docs/results/closed-loop-v2).
# Every step is skipped when its output is there; the training resumes from its last epoch.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
data="${1:-/work/data}"
runs="${2:-/work/runs}"
repeat="${REPEAT:-12}"
round="${ROUND:-r7}"
first="${FIRST:-1287}"
cd "$root"
source scripts/env.sh
cargo build --release -p scenario-gen -p dataset -p learned-planner -p sil --bins
mkdir -p "$data" "$runs"
[ -d "$data/gen-train" ] || target/release/scenario-gen generate --out "$data/gen-train" --count 2450 --seed 7001 --cap-per-type 350 --bin-only
[ -f "$data/ds-cl/manifest.json" ] || target/release/build-dataset --out "$data/ds-cl" --config models/configs/dataset-closed-loop.json "$data/gen-train"
if [ ! -f "$data/visited-$round.jsonl" ]; then
  files=("$data"/gen-train/*.bin)
  target/release/dagger-collect --scenarios "${files[@]:$first:150}" --model models/release/emoe.onnx --every 5 --out "$data/visited-${round}a.jsonl" &
  target/release/dagger-collect --scenarios "${files[@]:$((first + 150)):150}" --model models/release/emoe.onnx --every 5 --out "$data/visited-${round}b.jsonl"
  wait
  cat "$data/visited-${round}a.jsonl" "$data/visited-${round}b.jsonl" > "$data/visited-$round.jsonl"
fi
[ -f "$data/ds-visited-$round/manifest.json" ] || target/release/build-dataset --out "$data/ds-visited-$round" \
  --config models/configs/dataset-dagger.json --visited "$data/visited-$round.jsonl" "$data/gen-train"
vr=()
for _ in $(seq "$repeat"); do vr+=("$data/ds-visited-$round"); done
(cd models && python -m emoe.train --out "$runs/$round" --config configs/cpu-dagger-release.json \
  --init-from release/emoe-full.pt --init-partial --resume --data "$data/ds-cl" "${vr[@]}")
on_line=left_turn_junction=0.05,straight_junction=0.05,right_turn_junction=0.05,roundabout=0.05,u_turn=0.05,other=0.05,straight=0.05
[ -f "$runs/$round-final.onnx" ] || (cd models && python -m emoe.export --checkpoint "$runs/$round/last.pt" --speed-envelope \
  --lateral-limit "$on_line" --lateral-return 50 \
  --yield --yield-horizon 2.5 --speed-limit 1.0 --out "$runs/$round-final.onnx")
