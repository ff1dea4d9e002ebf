#!/usr/bin/env bash
# One-time setup on a fresh machine: Debian packages, the Python environment (PyTorch, ONNX,
# ONNX Runtime, iceoryx2) outside the clone, the release build, and the model the pipeline runs.
# Safe to re-run: every step is skipped when its result is already there.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"

# Debian packages: only what a bare image may lack (pkg-config/ca-certificates for crates; gcc
# and g++ for the C ABI examples the tests compile).
need=()
for p in pkg-config ca-certificates gcc g++; do
  dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
done
if [ ${#need[@]} -gt 0 ] && command -v apt-get >/dev/null; then
  echo "setup: installing Debian packages: ${need[*]}"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}"
fi

echo "setup: Python environment (first run downloads PyTorch, ~5.5 GB)"
# shellcheck source=env.sh
source "$root/scripts/env.sh"
echo "setup: venv $EMOE_VENV, ONNX Runtime $ORT_DYLIB_PATH"

echo "setup: building the services (release)"
cargo build --release --workspace --bins

# The untrained default model (and a second one for hot-swap checks), re-exported whenever
# the contract changed since they were written: a stale file would be refused by inference.
stale_or_missing() {
  python - "$1" <<'PY'
import json, sys, onnx
from pathlib import Path
path = Path(sys.argv[1])
want = json.loads(Path("models/emoe/contract.json").read_text())["contract_hash"]
try:
    meta = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
except Exception:
    sys.exit(0)
sys.exit(0 if meta.get("emoe.contract_hash") != want else 1)
PY
}
for seed in 0 1; do
  name=emoe-untrained.onnx
  [ "$seed" = 0 ] || name=emoe-untrained-seed$seed.onnx
  model="$root/models/build/$name"
  if stale_or_missing "$model"; then
    echo "setup: exporting the untrained model (seed $seed) to $model"
    mkdir -p "$(dirname "$model")"
    python -m emoe.export --out "$model" --seed "$seed"
  fi
done
# The default model: the trained release (models/release/emoe.onnx, committed) copied to
# models/build/emoe.onnx, where hot-swap may rename over it. When the contract changed since the
# release was exported, it is re-exported from the committed weights (models/release/emoe-full.pt).
# A build copy that differs from a current release (a new release was committed) is replaced too.
model="$root/models/build/emoe.onnx"
release_current=0
stale_or_missing "$root/models/release/emoe.onnx" || release_current=1
if stale_or_missing "$model" || { [ "$release_current" = 1 ] && ! cmp -s "$root/models/release/emoe.onnx" "$model"; }; then
  if [ "$release_current" = 1 ]; then
    echo "setup: installing the trained model models/release/emoe.onnx as $model"
    cp "$root/models/release/emoe.onnx" "$model.tmp" && mv "$model.tmp" "$model"
  else
    echo "setup: the contract changed since models/release/emoe.onnx: re-exporting it from models/release/emoe-full.pt"
    python -m emoe.export --checkpoint "$root/models/release/emoe-full.pt" --out "$model"
  fi
fi
echo "setup: done"
