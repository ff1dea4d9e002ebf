#!/usr/bin/env bash
# The world's own figures (issue 11): the rule-based planners and the privileged expert on the
# standard generated test set (350 scenarios, 50 per family, seed 20261216), on the five real
# scenarios, and on the real ones as other sources deliver them (scripts/real_variants.py).
#
#   bash scripts/world-results.sh        -> docs/results/world-v2/{test350,real,real-variants}/
#
# DATA (default /work/data) holds test350/ and real-variants/; both are made when missing.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
data="${DATA:-/work/data}"
out=docs/results/world-v2
planners=log_replay,expert,idm,pdm_closed
[ -x target/release/sim ] || cargo build --release -p sim -p scenario-gen --bins
if [ ! -d "$data/test350" ]; then
  target/release/scenario-gen generate --out "$data/test350" --count 350 --seed 20261216 --cap-per-type 50
fi
[ -d "$data/real-variants" ] || python3 scripts/real_variants.py ../shared/data/real "$data/real-variants"
target/release/sim eval --planners "$planners" --scenarios "$data/test350" --out "$out/test350" --threads "${THREADS:-2}" \
  --title "World v2: the standard generated test set (350, seed 20261216)"
target/release/sim eval --planners "$planners" --scenarios ../shared/data/real --out "$out/real" --threads 1 \
  --title "World v2: the five real Argoverse 2 scenarios"
target/release/sim eval --planners "$planners" --scenarios "$data/real-variants" --out "$out/real-variants" --threads 1 \
  --title "World v2: real logs as other sources deliver them (centreline-only maps, late ego, 2 Hz)"
