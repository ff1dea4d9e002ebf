#!/usr/bin/env bash
# Table V at equal budget with the final recipe (issue 12): the four variants (full, no_emoe,
# no_scene_query, no_interaction) trained from scratch on the same data as the release's last
# round: ds-cl (PlanTF start perturbation with re-normalisation, other vehicles as ego
# demonstrations) plus the DAgger states the release reached on gen-train files 988-1287,
# labelled by the expert (ds-visited-r6, listed REPEAT times, default 12, about 30 % of the
# draws), drivable-area loss, reference-line decoding; configs/cpu-ablation-final.json (2 x 400
# steps of 32 at a 3e-4 peak, one thread each, two variants side by side). Each is exported
# with the release's decoding options (speed envelope, yield stops, held on the line) to
# RUNS_ROOT/abl-<variant>.onnx; `bash scripts/results.sh ablations` drives them.
#
#   bash scripts/train-ablations.sh [DATA_ROOT] [RUNS_ROOT]
#
# Needs DATA_ROOT/gen-train, ds-cl and ds-visited-r6 (`ROUND=r6 FIRST=987 bash
# scripts/train-dagger-release.sh` makes them, the visited states driven by today's release).
# Every step is skipped when its output is there; a training resumes from its last epoch.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
data="${1:-/work/data}"
runs="${2:-/work/runs}"
repeat="${REPEAT:-12}"
cd "$root"
source scripts/env.sh
for d in ds-cl ds-visited-r6; do
  [ -f "$data/$d/manifest.json" ] || { echo "error: $data/$d missing: run ROUND=r6 FIRST=987 bash scripts/train-dagger-release.sh first (its data steps)" >&2; exit 2; }
done
v6=()
for _ in $(seq "$repeat"); do v6+=("$data/ds-visited-r6"); done
train() {
  (cd models && python -m emoe.train --out "$runs/abl-$1" --config configs/cpu-ablation-final.json \
    --variant "$1" --resume --data "$data/ds-cl" "${v6[@]}" > "$runs/abl-$1.log" 2>&1)
}
on_line=left_turn_junction=0.05,straight_junction=0.05,right_turn_junction=0.05,roundabout=0.05,u_turn=0.05,other=0.05,straight=0.05
export_variant() {
  [ -f "$runs/abl-$1.onnx" ] || (cd models && python -m emoe.export --variant "$1" --checkpoint "$runs/abl-$1/best.pt" \
    --speed-envelope --lateral-limit "$on_line" --lateral-return 50 --yield --yield-horizon 2.5 --out "$runs/abl-$1.onnx")
}
mkdir -p "$runs"
for pair in "full no_emoe" "no_scene_query no_interaction"; do
  set -- $pair
  train "$1" & p1=$!
  train "$2" & p2=$!
  wait "$p1"; wait "$p2"
  export_variant "$1"; export_variant "$2"
done
