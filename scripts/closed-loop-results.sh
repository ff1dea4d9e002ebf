#!/usr/bin/env bash
# Closed loop of a trained model on the standard generated test set (350 scenarios, seed
# 20261216, not trained or tuned on: the training set is seed 7001) and the five real scenarios.
#
#   MODEL=models/build/emoe.onnx NAME=cl bash scripts/closed-loop-results.sh
#     -> docs/results/closed-loop-v2/{NAME}-test350.{md,json}, {NAME}-real.{md,json}
#
# PLANNERS (default emoe_top1,emoe_pp): emoe_top1 = the most probable candidate straight to
# the tracker (the paper's "without post-processing"), emoe_pp = the scoring post-processor over
# all 24 candidates, emoe = the basic validator. THREADS (default 2) worker threads.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
source scripts/env.sh
data="${DATA:-/work/data}"
model="${MODEL:-models/build/emoe.onnx}"
name="${NAME:-emoe}"
planners="${PLANNERS:-emoe_top1,emoe_pp}"
out=docs/results/closed-loop-v2
mkdir -p "$out"
[ -d "$data/test350" ] || target/release/scenario-gen generate --out "$data/test350" --count 350 --seed 20261216 --cap-per-type 50
target/release/eval-planners --planners "$planners" --scenarios "$data/test350" --model "$model" \
  --model-note "$name ($model)" --out "$out/$name-test350" --threads "${THREADS:-2}" \
  --title "Closed loop, standard generated test set (350, seed 20261216): $name"
target/release/eval-planners --planners "$planners" --scenarios ../shared/data/real --model "$model" \
  --model-note "$name ($model)" --out "$out/$name-real" --threads 1 \
  --title "Closed loop, the five real scenarios: $name"
