#!/usr/bin/env bash
# Train the four Table V variants (full, no_emoe, no_scene_query, no_interaction) with the same
# data and budget (models/configs/cpu.json, preset cpu), side by side at one thread each.
#
#   bash scripts/train-cpu.sh [DATA_ROOT] [RUNS_ROOT]
#
# DATA_ROOT (default /work/data) gets train-scen/ (2,100 generated scenarios, seed 1000000) and
# ds2/ (shards, stride 10) when they are missing; RUNS_ROOT (default /work/runs) gets
# cpu-<variant>/ with checkpoints, metrics.jsonl, anchors.svg and train.log. A run that stops
# resumes from its last epoch when the script is run again.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
data="${1:-/work/data}"
runs="${2:-/work/runs}"
source "$here/scripts/env.sh"
cd "$here"
if [ ! -d "$data/train-scen" ] || [ ! -f "$data/ds2/manifest.json" ]; then
  cargo build --release -q -p scenario-gen -p dataset
fi
if [ ! -d "$data/train-scen" ]; then
  target/release/scenario-gen generate --out "$data/train-scen" --count 2100 --seed 1000000 --cap-per-type 300 --bin-only
fi
if [ ! -f "$data/ds2/manifest.json" ]; then
  target/release/build-dataset --out "$data/ds2" --stride 10 "$data/train-scen"
fi
mkdir -p "$runs"
pids=()
for v in full no_emoe no_scene_query no_interaction; do
  (cd models && python -m emoe.train --data "$data/ds2" --out "$runs/cpu-$v" --config configs/cpu.json \
      --preset cpu --variant "$v" --resume > "$runs/cpu-$v.log" 2>&1) &
  pids+=($!)
done
status=0
for p in "${pids[@]}"; do wait "$p" || status=1; done
for v in full no_emoe no_scene_query no_interaction; do echo "== $v"; tail -n 2 "$runs/cpu-$v.log"; done
exit $status
