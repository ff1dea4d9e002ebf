#!/usr/bin/env bash
# The paper-style results (Tables II-V) of the released model and the equal-budget ablations.
#
#   bash scripts/results.sh [all | ablations | closed-loop | tables]
#
# Environment (defaults): RUNS=/work/runs (scripts/train-ablations.sh's abl-<variant>/ runs
# and abl-<variant>.onnx exports), DATA=/work/data (ds-cl/: the training shards, whose test
# split gives the open-loop columns), TEST (DATA/fresh350-s15: scenario-gen generate --count
# 350 --seed 20261222 --cap-per-type 50, made here when missing; no model was trained or tuned
# on it), COUNT=0 (test scenarios driven for Tables II-IV, 0: all), ABLATION_COUNT=140.
#
#   ablations:   the four variants driven without post-processing on the first ABLATION_COUNT
#                test scenarios -> docs/results/ablations/<variant>.{md,json}
#   closed-loop: the release (models/release/emoe.onnx) with the baselines on the real and the
#                generated scenarios -> docs/results/closed-loop-{real,generated}.{md,json}
#   tables:      open-loop metrics (docs/results/open-loop.json) and docs/results/tables.md
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
what="${1:-all}"
runs="${RUNS:-/work/runs}"
data="${DATA:-/work/data}"
test_set="${TEST:-$data/fresh350-s15}"
count="${COUNT:-0}"
ablation_count="${ABLATION_COUNT:-140}"
variants=(full no_emoe no_scene_query no_interaction)
planners=log_replay,idm,pdm_closed,emoe_top1,emoe,emoe_pp
rel=models/release
cd "$root"
source "$root/scripts/env.sh"
if [ -z "${NO_BUILD:-}" ]; then
  cargo build --release -q -p sil -p scenario-gen
fi
[ -d "$test_set" ] || target/release/scenario-gen generate --out "$test_set" --count 350 --seed 20261222 --cap-per-type 50 --bin-only
n_test=$(find "$test_set" -maxdepth 1 \( -name '*.bin' -o -name '*.json' \) | wc -l)
set_title() {
  local n=$1; [ "$n" -gt 0 ] && [ "$n" -lt "$n_test" ] || n=$n_test
  echo "first $n of $(basename "$test_set") ($n_test scenarios)"
}
mkdir -p docs/results/ablations

if [ "$what" = all ] || [ "$what" = ablations ]; then
  for v in "${variants[@]}"; do
    [ -f "$runs/abl-$v.onnx" ] || { echo "error: $runs/abl-$v.onnx missing: run scripts/train-ablations.sh first" >&2; exit 2; }
  done
  for v in "${variants[@]}"; do
    target/release/eval-planners --planners emoe_top1 --model "$runs/abl-$v.onnx" --scenarios "$test_set" \
      --limit "$ablation_count" --threads 2 --out "docs/results/ablations/$v" \
      --title "Ablation $v, the final recipe at equal budget: $(set_title "$ablation_count")" \
      --model-note "the $v variant (scripts/train-ablations.sh: configs/cpu-ablation-final.json, 800 steps of 32 from scratch, the same data for the four variants)"
  done
fi

if [ "$what" = all ] || [ "$what" = closed-loop ]; then
  note="the release ($rel/MODEL_CARD.md)"
  target/release/eval-planners --scenarios ../shared/data/real --out docs/results/closed-loop-real \
    --planners "$planners" --model "$rel/emoe.onnx" --threads 2 \
    --render-dir docs/results/renders --render-per-type 1 --render-planners pdm_closed,emoe_top1,emoe_pp \
    --title "Closed-loop CLS-NR on the real scenarios (shared/data/real)" --model-note "$note"
  target/release/eval-planners --scenarios "$test_set" --limit "$count" --out docs/results/closed-loop-generated \
    --planners "$planners" --model "$rel/emoe.onnx" --threads 2 \
    --title "Closed-loop CLS-NR on the generated test set: $(set_title "$count")" --model-note "$note"
fi

if [ "$what" = all ] || [ "$what" = tables ]; then
  # the release as an emoe.evaluate run folder: its weights and training record
  release_run="$runs/release"
  mkdir -p "$release_run"
  cp "$rel/emoe-full.pt" "$release_run/best.pt"
  cp "$rel/training-metrics.jsonl" "$release_run/metrics.jsonl"
  runs_list=()
  for v in "${variants[@]}"; do runs_list+=("$runs/abl-$v"); done
  (cd models && python -m emoe.evaluate --data "$data/ds-cl" --split test --out ../docs/results/open-loop.json "${runs_list[@]}" "$release_run")
  abl=()
  for v in "${variants[@]}"; do abl+=(--ablation "$v=../docs/results/ablations/$v.json"); done
  (cd models && python -m emoe.tables --real ../docs/results/closed-loop-real.json --generated ../docs/results/closed-loop-generated.json \
    --manifest "$data/ds-cl/manifest.json" --open-loop ../docs/results/open-loop.json "${abl[@]}" --out ../docs/results/tables.md)
fi
