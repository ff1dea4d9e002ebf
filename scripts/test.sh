#!/usr/bin/env bash
# Runs every test: the Rust workspace (unit and process-level tests over real iceoryx2 and real
# ONNX Runtime) and the Python model tests. Needs scripts/setup.sh first (it is idempotent).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
bash scripts/setup.sh
source scripts/env.sh
echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy (workspace, warnings are errors)"
cargo clippy --release --workspace --all-targets -- -D warnings
echo "== unused dependencies"
python3 scripts/unused-deps.py
echo "== cargo test (workspace)"
cargo test --workspace --release --no-fail-fast
# the transport benchmark's smoke: every case of scripts/bench-transport.sh at one rate, a few
# messages each; fails on a lost, reordered or changed message (timings are not asserted)
echo "== transport benchmark smoke"
cargo build --release -p ipc-link --example transport_bench
"${CARGO_TARGET_DIR:-target}/release/examples/transport_bench" --seconds 0.2 --rates 100 --max-messages 20
echo "== pytest (models)"
python -m pytest -q models/tests
# the soak's smoke: the four processes at 100 Hz on a looping replay for 2 minutes; fails on a
# restart, a lost or repeated answer, open files or /dev/shm entries that grew, RSS beyond its
# slack (the hour-long run: python3 scripts/soak.py --minutes 60 --out docs/results/soak)
echo "== soak smoke (2 min)"
python3 scripts/soak.py --smoke --out "${CARGO_TARGET_DIR:-target}/soak-smoke"
