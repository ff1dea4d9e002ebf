#!/usr/bin/env bash
# The pipeline on one real scenario, from a fresh machine: Python environment (for ONNX
# Runtime and the model export), release build of the stages, the untrained model if none is
# there, then `launcher run`, which prints the latency report and what was planned.
#   bash scripts/demo.sh [SCENARIO.json] [MODE]     MODE: realtime (default) | <N>x | afap
# EMOE_DEADLINE_MS overrides the 36 ms budget (a loaded machine misses it: every frame is then
# answered by the safety stage's fallback, which the summary shows).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"

# everything a fresh machine lacks (idempotent): packages, venv, release build, model
bash "$root/scripts/setup.sh"
# shellcheck source=env.sh
source "$root/scripts/env.sh"
echo "demo: ONNX Runtime $ORT_DYLIB_PATH"

scenario=${1:-$(ls "$root"/../shared/data/real/*.json | head -n1)}
mode=${2:-realtime}
echo "demo: replaying $scenario ($mode)"
deadline=()
[ -n "${EMOE_DEADLINE_MS:-}" ] && deadline=(--deadline-ms "$EMOE_DEADLINE_MS")
exec "${CARGO_TARGET_DIR:-$root/target}/release/launcher" run --config "$root/config/planner.toml" \
  --scenario "$scenario" --mode "$mode" "${deadline[@]}"
