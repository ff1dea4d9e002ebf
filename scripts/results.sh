#!/usr/bin/env bash
# The paper-style results (Tables II-V, renders) of the trained models.
#
#   bash scripts/results.sh [all | ablations | main | tables]
#
# Environment (defaults): RUNS=/work/runs (scripts/train-cpu.sh's cpu-<variant>/ folders, plus
# curve-full/ and curve-anchor/ from scripts/train-deploy.sh), DEPLOY (the run that becomes the
# default model: the first of RUNS/curve-anchor, curve-full, cpu-full-long, cpu-full that exists), DATA=/work/data (ds2/:
# the training shards, whose test split gives the open-loop columns; test-scen/: the closed-loop
# test set, scenario-gen --count 700 --seed 5000000 --cap-per-type 100, made here when missing),
# COUNT=140 (first test scenarios driven for Tables II-IV: 20 per family), ABLATION_COUNT=70.
#
#   ablations: the four equal-budget variants exported to models/build/ablation-<v>.onnx and
#              driven on the first ABLATION_COUNT test scenarios -> docs/results/ablations/
#   main:      the deployed run exported to models/release/emoe.onnx (the pipeline's default;
#              its weights, training record and MODEL_CARD.md beside it; DEPLOY_CONFIG and
#              DEPLOY_COMMAND name its config file and training command in the card), driven
#              with the baselines on the real and the generated scenarios
#              -> docs/results/closed-loop-{real,generated}.*
#   tables:    open-loop metrics (docs/results/open-loop.json) and docs/results/tables.md
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
what="${1:-all}"
runs="${RUNS:-/work/runs}"
data="${DATA:-/work/data}"
count="${COUNT:-140}"
ablation_count="${ABLATION_COUNT:-70}"
variants=(full no_emoe no_scene_query no_interaction)
cd "$root"
source "$root/scripts/env.sh"
deploy="${DEPLOY:-}"
if [ -z "$deploy" ]; then
  for d in "$runs/curve-anchor" "$runs/curve-full" "$runs/cpu-full-long" "$runs/cpu-full"; do
    [ -f "$d/best.pt" ] && { deploy="$d"; break; }
  done
fi
[ -f "$deploy/best.pt" ] || { echo "error: no deployable run ($deploy/best.pt missing)" >&2; exit 2; }
for v in "${variants[@]}"; do
  [ -f "$runs/cpu-$v/best.pt" ] || { echo "error: $runs/cpu-$v/best.pt missing: run scripts/train-cpu.sh first" >&2; exit 2; }
done
if [ -z "${NO_BUILD:-}" ]; then
  cargo build --release -q -p learned-planner -p sil -p scenario-gen
fi
if [ ! -d "$data/test-scen" ]; then
  target/release/scenario-gen generate --out "$data/test-scen" --count 700 --seed 5000000 --cap-per-type 100 --bin-only
fi
# which checkpoint best.pt is: the epoch with the lowest validation FDE (emoe.train keeps it)
steps_of() {
  (cd "$root/models" && python - "$1" <<'PY'
import sys
from pathlib import Path
from emoe.evaluate import best_epoch, load_metrics
rows = load_metrics(Path(sys.argv[1]))
best = best_epoch(rows)
print(f"epoch {best['epoch']} of {rows[-1]['epoch']} ({best['step']} steps of 32, the lowest validation FDE)")
PY
  )
}
gen_title() { echo "Closed-loop CLS-NR on the generated test set (first $1 of scenario-gen generate --count 700 --seed 5000000 --cap-per-type 100)"; }
mkdir -p models/build models/release docs/results/ablations

if [ "$what" = all ] || [ "$what" = ablations ]; then
  for v in "${variants[@]}"; do
    (cd models && python -m emoe.export --variant "$v" --checkpoint "$runs/cpu-$v/best.pt" --out "$root/models/build/ablation-$v.onnx")
    target/release/eval-planners --scenarios "$data/test-scen" --limit "$ablation_count" --out "docs/results/ablations/$v" \
      --planners emoe_top1 --model "models/build/ablation-$v.onnx" --threads 2 \
      --title "Ablation $v: $(gen_title "$ablation_count")" \
      --model-note "$v variant, $(steps_of "$runs/cpu-$v") (scripts/train-cpu.sh: same data and budget for the four variants)"
  done
fi

if [ "$what" = all ] || [ "$what" = main ]; then
  rel="$root/models/release"
  (cd models && python -m emoe.export --checkpoint "$deploy/best.pt" --out "$rel/emoe.onnx")
  python - "$deploy/best.pt" "$rel/emoe-full.pt" <<'PY'
import sys, torch
ckpt = torch.load(sys.argv[1], map_location="cpu", weights_only=False)
torch.save({"state_dict": ckpt["state_dict"], "config": ckpt["config"]}, sys.argv[2])
PY
  : > "$rel/training-metrics.jsonl"
  if [ -f "$deploy/init_from.txt" ]; then  # warm-started: the run it started from first
    cat "$(dirname "$(cat "$deploy/init_from.txt")")/metrics.jsonl" >> "$rel/training-metrics.jsonl"
  fi
  cat "$deploy/metrics.jsonl" >> "$rel/training-metrics.jsonl"
  cp "$deploy/anchors.svg" "$deploy/anchors.json" "$rel/"
  head_of() {
    python - "$1/best.pt" <<'PY'
import sys, torch
m = torch.load(sys.argv[1], map_location="cpu", weights_only=False)["config"]["model"]
deg = m.get("trajectory_basis_degree", 0)
print(f"D = {m['d_model']}, " + (f"degree-{deg} curve head" if deg else "per-step head"))
PY
  }
  note="trained on the 2-core CPU (models/release/MODEL_CARD.md): $(head_of "$deploy"), $(steps_of "$deploy")"
  [ -f "$deploy/init_from.txt" ] && note="$note, warm-started from $(basename "$(dirname "$(cat "$deploy/init_from.txt")")")"
  target/release/eval-planners --scenarios ../shared/data/real --out docs/results/closed-loop-real \
    --planners log_replay,idm,pdm_closed,emoe_top1,emoe,emoe_pp --model "$rel/emoe.onnx" --threads 2 \
    --render-dir docs/results/renders --render-per-type 1 --render-planners pdm_closed,emoe_top1 \
    --title "Closed-loop CLS-NR on the real scenarios (shared/data/real)" --model-note "$note"
  target/release/eval-planners --scenarios "$data/test-scen" --limit "$count" --out docs/results/closed-loop-generated \
    --planners log_replay,idm,pdm_closed,emoe_top1,emoe,emoe_pp --model "$rel/emoe.onnx" --threads 2 \
    --render-dir docs/results/renders --render-per-type 1 --render-planners pdm_closed,emoe_top1 \
    --title "$(gen_title "$count")" --model-note "$note"
  case "$(basename "$deploy")" in
    curve-anchor) default_cfg=models/configs/cpu-curve-anchor.json ;;
    curve-full) default_cfg=models/configs/cpu-curve.json ;;
    cpu-full-long) default_cfg=models/configs/cpu-continue.json ;;
    *) default_cfg=models/configs/cpu.json ;;
  esac
  cfg_file="${DEPLOY_CONFIG:-$default_cfg}"
  cmd="${DEPLOY_COMMAND:-bash scripts/train-deploy.sh}"
  (cd models && python -m emoe.model_card --run "$deploy" --onnx "$rel/emoe.onnx" --manifest "$data/ds2/manifest.json" \
    --config-file "$cfg_file" --command "$cmd" \
    --closed-loop real=../docs/results/closed-loop-real.json --closed-loop generated=../docs/results/closed-loop-generated.json \
    --out "$rel/MODEL_CARD.md")
fi

if [ "$what" = all ] || [ "$what" = tables ]; then
  runs_list=("$runs/cpu-full" "$runs/cpu-no_emoe" "$runs/cpu-no_scene_query" "$runs/cpu-no_interaction")
  [ "$deploy" = "$runs/cpu-full" ] || runs_list+=("$deploy")
  (cd models && python -m emoe.evaluate --data "$data/ds2" --split test --out ../docs/results/open-loop.json "${runs_list[@]}")
  abl=()
  for v in "${variants[@]}"; do abl+=(--ablation "$v=../docs/results/ablations/$v.json"); done
  (cd models && python -m emoe.tables --real ../docs/results/closed-loop-real.json --generated ../docs/results/closed-loop-generated.json \
    --manifest "$data/ds2/manifest.json" --open-loop ../docs/results/open-loop.json "${abl[@]}" --out ../docs/results/tables.md)
fi
