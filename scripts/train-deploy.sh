#!/usr/bin/env bash
# Train the pipeline's default model, the full EMoE with the curve head, in two stages:
#   1. curve-full: models/configs/cpu-curve.json (D = 64, degree-9 Bezier modes, nearest-mode
#      assignment, 10 passes over the training split at 2 threads; about 55 min on the quiet
#      2-core machine, 34 samples/s);
#   2. curve-anchor: models/configs/cpu-curve-anchor.json, warm-started from stage 1's best.pt
#      (--init-partial: the score head that also reads each mode's trajectory starts fresh),
#      anchor assignment, 4 passes at lr 5e-4 (about 22 min).
#
#   bash scripts/train-deploy.sh [DATA_ROOT] [RUNS_ROOT]
#
# DATA_ROOT (default /work/data) must hold ds2/ (scripts/train-cpu.sh makes it); RUNS_ROOT
# (default /work/runs) gets curve-full/ and curve-anchor/ (checkpoints, metrics.jsonl, anchors)
# and their logs.
# A stopped run resumes from its last epoch. Then `bash scripts/results.sh main` exports it to
# models/release/ and drives it.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
data="${1:-/work/data}"
runs="${2:-/work/runs}"
source "$here/scripts/env.sh"
[ -f "$data/ds2/manifest.json" ] || { echo "error: $data/ds2/manifest.json missing: run scripts/train-cpu.sh (it builds the dataset) first" >&2; exit 2; }
mkdir -p "$runs"
cd "$here/models"
python -m emoe.train --data "$data/ds2" --out "$runs/curve-full" --config configs/cpu-curve.json --resume 2>&1 | tee -a "$runs/curve-full.log"
python -m emoe.train --data "$data/ds2" --out "$runs/curve-anchor" --config configs/cpu-curve-anchor.json \
  --init-from "$runs/curve-full/best.pt" --init-partial --resume 2>&1 | tee -a "$runs/curve-anchor.log"
