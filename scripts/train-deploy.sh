#!/usr/bin/env bash
# Train the pipeline's default model: the full EMoE with the curve head
# (models/configs/cpu-curve.json: D = 64, degree-9 Bezier modes, 10 passes over the training
# split at 2 threads; about 55 min on the quiet 2-core machine, 34 samples/s).
#
#   bash scripts/train-deploy.sh [DATA_ROOT] [RUNS_ROOT]
#
# DATA_ROOT (default /work/data) must hold ds2/ (scripts/train-cpu.sh makes it); RUNS_ROOT
# (default /work/runs) gets curve-full/ (checkpoints, metrics.jsonl, anchors) and curve-full.log.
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
