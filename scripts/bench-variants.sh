#!/usr/bin/env bash
# Deployment variants (issue 14): the release model and an untrained paper-size export, each as
# exported (FP32), as a batch of one (b1) and with INT8 encoders (q8e), the paper size also with
# INT8 everywhere (q8). Writes into docs/results/optimize/:
#   ort.{json,md}                  session.run alone, every variant interleaved (emoe.optimize bench)
#   e2e-<model>-<post>/latency.*   the four stage processes (emoe-bench), basic and scoring
#   variants/*.json                each variant's build report (open-loop check on DATA's val split)
#   bash scripts/bench-variants.sh [DATA]     (DATA: a dataset folder, default /work/data/ds-cl)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
# shellcheck source=env.sh
source "$root/scripts/env.sh"
data=${1:-/work/data/ds-cl}
out="$root/docs/results/optimize"
work=${BENCH_WORK:-$(mktemp -d)}
mkdir -p "$out/variants" "$work"
[ -f "$root/models/build/emoe.onnx" ] || bash "$root/scripts/setup.sh"
cargo build --release -p perception-adapter -p tensorizer -p inference -p safety -p launcher
release="$root/models/build/emoe.onnx"
check=()
# timed whatever the open-loop check says (--force); each report records the verdict
[ -f "$data/manifest.json" ] && check=(--data "$data" --samples 256 --force)
(
  cd models
  python -m emoe.export --out "$work/paper.onnx" --seed 1
  for scope in none encoders; do
    python -m emoe.optimize build --model "$release" --out "$work/release-$scope.onnx" --int8 "$scope" \
      "${check[@]}" --report "$out/variants/release-$scope.json"
  done
  for scope in none encoders all; do
    python -m emoe.optimize build --model "$work/paper.onnx" --out "$work/paper-$scope.onnx" --int8 "$scope" \
      --report "$out/variants/paper-$scope.json"
  done
  python -m emoe.optimize bench --name ort --out-dir "$out" \
    "release-fp32=$release" "release-b1=$work/release-none.onnx" "release-q8e=$work/release-encoders.onnx" \
    "paper-fp32=$work/paper.onnx" "paper-b1=$work/paper-none.onnx" "paper-q8e=$work/paper-encoders.onnx" \
    "paper-q8=$work/paper-all.onnx"
)
scenario=$(ls "$root"/../shared/data/real/*.json | sed -n 3p)
for m in release-fp32:"$release" release-b1:"$work/release-none.onnx" release-q8e:"$work/release-encoders.onnx" \
  paper-fp32:"$work/paper.onnx" paper-q8:"$work/paper-all.onnx"; do
  name=${m%%:*} model=${m#*:}
  for post in basic scoring; do
    cfg="$work/planner-$name-$post.toml"
    # the shipped config with the model and the post-processor replaced, its relative paths made absolute
    sed -e "s|^model = .*|model = \"$model\"|" -e "s|^run_dir = .*|run_dir = \"$root/runs\"|" \
      -e "s|^iceoryx2_config = \"|iceoryx2_config = \"$root/config/|" \
      -e "s|^#\{0,1\} *post_processor = .*|post_processor = \"$post\"|" "$root/config/planner.toml" > "$cfg"
    grep -q "^post_processor = \"$post\"" "$cfg" || { echo "bench-variants: could not set post_processor in $cfg" >&2; exit 1; }
    mkdir -p "$out/e2e-$name-$post"
    "${CARGO_TARGET_DIR:-$root/target}/release/emoe-bench" --config "$cfg" --scenario "$scenario" \
      --out "$out/e2e-$name-$post"
  done
done
echo "bench-variants: wrote $out"
