#!/usr/bin/env bash
# The CUDA execution provider check of issue 14, for a GPU machine (the device tool's machine,
# which reaches no package index: it uses the Python it has). For each model it measures CUDA
# (and TensorRT where the wheel lists it) against the CPU at 1 and 2 threads, batch 1, and says
# which provider each session really ran on; without CUDA that is the CPU fallback check.
#
#   bash scripts/device-check.sh            # writes $OUT (the device tool's folder) or docs/results/cuda/
#
# Models: the committed release (models/release/emoe.onnx) and, where torch can export it here, a
# paper-size model (D = 128, 4 + 4 layers, untrained); PAPER_ONNX=FILE measures a carried one.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out="${OUT:-$root/docs/results/cuda}"
py="${PYTHON:-python3}"
mkdir -p "$out"
{ nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>&1 || echo "nvidia-smi: not found"; } | tee "$out/gpu.txt"
if ! "$py" -c "import onnxruntime, onnx, numpy, torch" 2>"$out/imports.txt"; then
  echo "device-check: $py lacks onnxruntime (or onnxruntime-gpu), onnx, numpy or torch:" >&2
  cat "$out/imports.txt" >&2
  echo "install them there (the models/requirements.txt versions; onnxruntime-gpu for CUDA) or set PYTHON" >&2
  exit 2
fi
models=("release=$root/models/release/emoe.onnx")
paper="${PAPER_ONNX:-$out/paper-untrained.onnx}"
if [ ! -f "$paper" ]; then
  (cd "$root/models" && "$py" -m emoe.export --out "$paper" --seed 1) || echo "device-check: no paper-size export ($paper)" >&2
fi
[ -f "$paper" ] && models+=("paper=$paper")
cd "$root/models"
"$py" -m emoe.cuda_check --out "$out" --models "${models[@]}" --runs "${RUNS:-200}"
