#!/usr/bin/env bash
# The map-scaling benchmark: adapter start-up, frame build, tensorize and one closed-loop EMoE
# step on generated grid cities of ~100, ~1,000 and ~10,000 lanes and on the five real
# recordings, written to docs/results/map-scaling.{json,md}, beside the figures of the code
# before the spatial indexes (docs/results/map-scaling-before.json) where that file is there.
#   bash scripts/map-scaling.sh [extra map-scaling flags, e.g. --sizes 100,1000]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
# shellcheck source=env.sh
source "$root/scripts/env.sh"
cargo build --release -p learned-planner --bin map-scaling
# the closed-loop step's model (models/build/emoe.onnx, installed from models/release/ by setup.sh)
[ -f "$root/models/build/emoe.onnx" ] || bash "$root/scripts/setup.sh"
before=()
[ -f docs/results/map-scaling-before.json ] && before=(--before docs/results/map-scaling-before.json)
exec "$root/target/release/map-scaling" --commit "$(git rev-parse --short HEAD)" \
  --label "after: spatial indexes, per-map work once per scenario" \
  --out docs/results/map-scaling "${before[@]}" "$@"
