#!/usr/bin/env bash
# The closed-loop recipe (issue 12) on the 2-core CPU: world-v2 training scenarios, the
# augmented dataset (PlanTF start perturbation + other vehicles as the ego), a warm start from
# the previous release, one DAgger round (states the stage-1 model reaches, labelled by the
# expert), and a last epoch on both (stage 1: runs/cl1); then a second DAgger round with the
# stage-1 model and a fine-tune with the drivable-area loss (stage 2: runs/cl2); then a third
# round with the stage-2 model and a fine-tune on all three rounds (stage 3: runs/cl3).
#
#   bash scripts/train-closed-loop.sh [DATA_ROOT] [RUNS_ROOT]
#
# DATA_ROOT (default /work/data) gets gen-train/ (2,450 scenarios, seed 7001), ds-cl/ (~20 GB),
# visited-r1.jsonl, ds-visited/, visited-r2.jsonl, ds-visited-r2/, visited-r3.jsonl and
# ds-visited-r3/; RUNS_ROOT (default /work/runs) gets cl1/, cl2/ and cl3/. Every step is
# skipped when its output is there; the training resumes from its last epoch. Time on the
# 2-core machine: generation 1 min, dataset 5 min, each epoch 25-40 min (14-8 samples/s,
# slower while the DAgger round shares the cores).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
data="${1:-/work/data}"
runs="${2:-/work/runs}"
cd "$root"
source scripts/env.sh
cargo build --release -p scenario-gen -p dataset -p learned-planner -p sil --bins
mkdir -p "$data" "$runs"
[ -d "$data/gen-train" ] || target/release/scenario-gen generate --out "$data/gen-train" --count 2450 --seed 7001 --cap-per-type 350 --bin-only
[ -f "$data/ds-cl/manifest.json" ] || target/release/build-dataset --out "$data/ds-cl" --config models/configs/dataset-closed-loop.json "$data/gen-train"
# stage 1, epoch 1 of models/configs/cpu-closed-loop.json (3 x 600 steps of 32), warm from the
# release; its checkpoint drives the DAgger round while epoch 2 trains
train() { (cd models && python -m emoe.train --out "$runs/cl1" --config configs/cpu-closed-loop.json \
  --init-from release/emoe-full.pt --resume "$@"); }
if [ ! -f "$runs/cl1-e1.pt" ]; then
  train --data "$data/ds-cl" --stop-after-epoch 1
  cp "$runs/cl1/last.pt" "$runs/cl1-e1.pt"
fi
# DAgger round 1: the epoch-1 model drives training scenarios unchecked (emoe_top1); the expert
# labels every 5th step it reaches
if [ ! -f "$data/visited-r1.jsonl" ]; then
  (cd models && python -m emoe.export --checkpoint "$runs/cl1-e1.pt" --out "$runs/cl1-e1.onnx")
  target/release/dagger-collect --scenarios "$data/gen-train" --model "$runs/cl1-e1.onnx" --limit "${DAGGER_SCENARIOS:-87}" \
    --every 5 --out "$data/visited-r1.jsonl" &
  train --data "$data/ds-cl" --stop-after-epoch 2
  wait
fi
[ -f "$data/ds-visited/manifest.json" ] || target/release/build-dataset --out "$data/ds-visited" \
  --config models/configs/dataset-dagger.json --visited "$data/visited-r1.jsonl" "$data/gen-train"
# the last epoch on both
train --data "$data/ds-cl" "$data/ds-visited"
[ -f "$runs/cl1-final.onnx" ] || (cd models && python -m emoe.export --checkpoint "$runs/cl1/last.pt" --out "$runs/cl1-final.onnx")

# Stage 2 (session 5): DAgger round 2 with the stage-1 model on 300 further training scenarios
# (files 88-387, two collectors side by side, one per core), then a fine-tune with the
# drivable-area loss (models/configs/cpu-closed-loop-da.json: w6_drivable 2, 2 x 450 steps at a
# 2e-4 peak) on ds-cl plus both DAgger rounds, each listed 4 times (about 15 % of the draws).
if [ ! -f "$data/visited-r2.jsonl" ]; then
  files=("$data"/gen-train/*.bin)
  target/release/dagger-collect --scenarios "${files[@]:87:150}" --model "$runs/cl1-final.onnx" --every 5 --out "$data/visited-r2a.jsonl" &
  target/release/dagger-collect --scenarios "${files[@]:237:150}" --model "$runs/cl1-final.onnx" --every 5 --out "$data/visited-r2b.jsonl"
  wait
  cat "$data/visited-r2a.jsonl" "$data/visited-r2b.jsonl" > "$data/visited-r2.jsonl"
fi
[ -f "$data/ds-visited-r2/manifest.json" ] || target/release/build-dataset --out "$data/ds-visited-r2" \
  --config models/configs/dataset-dagger.json --visited "$data/visited-r2.jsonl" "$data/gen-train"
v1="$data/ds-visited"; v2="$data/ds-visited-r2"
(cd models && python -m emoe.train --out "$runs/cl2" --config configs/cpu-closed-loop-da.json \
  --init-from "$runs/cl1/last.pt" --init-partial --resume --data "$data/ds-cl" $v1 $v1 $v1 $v1 $v2 $v2 $v2 $v2)
[ -f "$runs/cl2-final.onnx" ] || (cd models && python -m emoe.export --checkpoint "$runs/cl2/last.pt" --out "$runs/cl2-final.onnx")

# Stage 3 (session 6): DAgger round 3 with the stage-2 model on gen-train files 388-537 (one
# collector), then a fine-tune from cl2 (models/configs/cpu-closed-loop-r3.json: 2 x 500 steps
# at a 1.5e-4 peak, the drivable-area loss kept) on ds-cl plus the three rounds, the newest
# weighted most (r1 x3, r2 x4, r3 x6: about 21 % of the draws).
if [ ! -f "$data/visited-r3.jsonl" ]; then
  files=("$data"/gen-train/*.bin)
  target/release/dagger-collect --scenarios "${files[@]:387:150}" --model "$runs/cl2-final.onnx" --every 5 --out "$data/visited-r3.jsonl"
fi
[ -f "$data/ds-visited-r3/manifest.json" ] || target/release/build-dataset --out "$data/ds-visited-r3" \
  --config models/configs/dataset-dagger.json --visited "$data/visited-r3.jsonl" "$data/gen-train"
v3="$data/ds-visited-r3"
(cd models && python -m emoe.train --out "$runs/cl3" --config configs/cpu-closed-loop-r3.json \
  --init-from "$runs/cl2/last.pt" --resume --data "$data/ds-cl" $v1 $v1 $v1 $v2 $v2 $v2 $v2 $v3 $v3 $v3 $v3 $v3 $v3)
[ -f "$runs/cl3-final.onnx" ] || (cd models && python -m emoe.export --checkpoint "$runs/cl3/last.pt" --out "$runs/cl3-final.onnx")

# Stage 4 (session 6, not released): DAgger round 4 with the stage-3 model on gen-train files
# 538-687, then a fine-tune from cl2 with the visited states at about 35 % of the draws (r1 x4,
# r2 x6, r3 x8, r4 x8). Top-1 46.75 on test350 and 43.53 on a fresh seed (cl2: 40.56 / 32.40),
# worse on the five real scenarios: docs/results/closed-loop-v2/README.md.
if [ ! -f "$data/visited-r4.jsonl" ]; then
  files=("$data"/gen-train/*.bin)
  target/release/dagger-collect --scenarios "${files[@]:537:150}" --model "$runs/cl3-final.onnx" --every 5 --out "$data/visited-r4.jsonl"
fi
[ -f "$data/ds-visited-r4/manifest.json" ] || target/release/build-dataset --out "$data/ds-visited-r4" \
  --config models/configs/dataset-dagger.json --visited "$data/visited-r4.jsonl" "$data/gen-train"
v4="$data/ds-visited-r4"
(cd models && python -m emoe.train --out "$runs/cl4" --config configs/cpu-closed-loop-r3.json \
  --init-from "$runs/cl2/last.pt" --resume --data "$data/ds-cl" $v1 $v1 $v1 $v1 $v2 $v2 $v2 $v2 $v2 $v2 \
  $v3 $v3 $v3 $v3 $v3 $v3 $v3 $v3 $v4 $v4 $v4 $v4 $v4 $v4 $v4 $v4)
[ -f "$runs/cl4-final.onnx" ] || (cd models && python -m emoe.export --checkpoint "$runs/cl4/last.pt" --out "$runs/cl4-final.onnx")

# Stage 5 (session 7): decoding along the route reference line (`reference_decode`, the
# contract's `reference_line` input). DAgger round 5 with the stage-4 model on gen-train files
# 688-987 (two collectors side by side), then a fine-tune from cl4 whose anchors are refitted in
# the line's frame, with the visited states of all five rounds (r1 x4, r2 x6, r3..r5 x8).
if [ ! -f "$data/visited-r5.jsonl" ]; then
  files=("$data"/gen-train/*.bin)
  target/release/dagger-collect --scenarios "${files[@]:687:150}" --model "$runs/cl4-final.onnx" --every 5 --out "$data/visited-r5a.jsonl" &
  target/release/dagger-collect --scenarios "${files[@]:837:150}" --model "$runs/cl4-final.onnx" --every 5 --out "$data/visited-r5b.jsonl"
  wait
  cat "$data/visited-r5a.jsonl" "$data/visited-r5b.jsonl" > "$data/visited-r5.jsonl"
fi
[ -f "$data/ds-visited-r5/manifest.json" ] || target/release/build-dataset --out "$data/ds-visited-r5" \
  --config models/configs/dataset-dagger.json --visited "$data/visited-r5.jsonl" "$data/gen-train"
v5="$data/ds-visited-r5"
(cd models && python -m emoe.train --out "$runs/ref1" --config configs/cpu-closed-loop-ref.json \
  --init-from "$runs/cl4/last.pt" --init-partial --resume --data "$data/ds-cl" $v1 $v1 $v1 $v1 $v2 $v2 $v2 $v2 $v2 $v2 \
  $v3 $v3 $v3 $v3 $v3 $v3 $v3 $v3 $v4 $v4 $v4 $v4 $v4 $v4 $v4 $v4 $v5 $v5 $v5 $v5 $v5 $v5 $v5 $v5)
# the decoding options (no weights) are switched on at export: the speed envelope (curves, the
# route's end, never backwards), yielding to the road users on each mode's path (session 10),
# and every mode held on the line, parallel to it (a 0.05 m bound in every scene; session 11),
# and the ego's own offset back on the line at once (return 50 m/s; session 12). The release
# (models/release/) is this export:
#   --out ../models/release/emoe.onnx --save-checkpoint ../models/release/emoe-full.pt
on_line=left_turn_junction=0.05,straight_junction=0.05,right_turn_junction=0.05,roundabout=0.05,u_turn=0.05,other=0.05,straight=0.05
[ -f "$runs/ref1-final.onnx" ] || (cd models && python -m emoe.export --checkpoint "$runs/ref1/last.pt" --speed-envelope \
  --lateral-limit "$on_line" --lateral-return 50 \
  --yield --yield-horizon 2.5 --out "$runs/ref1-final.onnx")
