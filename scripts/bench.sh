#!/usr/bin/env bash
# The speed benchmark: the same frames in process and through the four stage processes,
# written to docs/results/latency.{json,md}.
#   bash scripts/bench.sh [SCENARIO.json] [FRAMES]
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
# shellcheck source=env.sh
source "$root/scripts/env.sh"
cargo build --release -p perception-adapter -p tensorizer -p inference -p safety -p launcher
# the configured model (models/build/emoe.onnx, installed from models/release/ by setup.sh)
[ -f "$root/models/build/emoe.onnx" ] || bash "$root/scripts/setup.sh"
scenario=${1:-$(ls "$root"/../shared/data/real/*.json | sed -n 3p)}
frames=()
[ -n "${2:-}" ] && frames=(--frames "$2")
exec "${CARGO_TARGET_DIR:-$root/target}/release/emoe-bench" --config "$root/config/planner.toml" \
  --scenario "$scenario" "${frames[@]}" --out "$root/docs/results"
