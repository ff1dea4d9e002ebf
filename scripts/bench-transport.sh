#!/usr/bin/env bash
# The transport against the alternative (issue 14): the four messages between two processes
# over iceoryx2, over a Unix-domain socket with bincode, and over the socket with raw bytes, at
# 10 / 100 / 1000 Hz (services/ipc-link/examples/transport_bench.rs). Run it on a quiet
# machine: ~4 min.
#
#   bash scripts/bench-transport.sh [OUT_DIR]      # default docs/results/transport
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
source scripts/env.sh
cargo build --release -p ipc-link --example transport_bench
target/release/examples/transport_bench --out "${1:-docs/results/transport}" --seconds 10 --max-messages 3000
