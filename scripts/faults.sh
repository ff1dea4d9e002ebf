#!/usr/bin/env bash
# The fault matrix: kill -9 of each restartable stage in the middle of a real-time replay, seen by
# an outside controller subscribed to SafeTrajectory (tests/tests/faults.rs), written to
# docs/results/faults.md (and faults.json).
#
#   bash scripts/faults.sh [DEADLINE_MS]     (default 250: [pipeline].deadline_ms of the runs)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
# shellcheck source=/dev/null
source scripts/env.sh
deadline_ms=${1:-250}
out=$(mktemp)
trap 'rm -f "$out"' EXIT
EMOE_FAULTS_OUT=$out EMOE_FAULTS_DEADLINE_MS=$deadline_ms \
  cargo test --release -p process-tests --test faults -- --test-threads 1 --nocapture
python3 - "$out" docs/results <<'PY'
import json, os, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
out_dir = sys.argv[2]
cores = os.cpu_count()
load = open("/proc/loadavg").read().split()[0]
md = [
    "# Faults: what the controller saw",
    "",
    "`bash scripts/faults.sh` (`tests/tests/faults.rs`): the real scenario 0a1e6f0a replayed in "
    "real time (10 Hz) through the four stage processes with an outside controller subscribed to "
    "`SafeTrajectory`; once the controller has 20 answers, the stage is killed with SIGKILL; the "
    "launcher restarts it (`[supervision]`). Columns: frames answered (each exactly once and in "
    "order, checked), answers flagged `FALLBACK` from the kill until the model served again, the "
    "longest time between two answers the controller received (before the kill, and over the whole "
    "run), from the kill to the first answer from the model again, and from the restart (death "
    "seen + back-off) to that answer. "
    f"{cores} cores, load average {load} when it ended (a training run shares the machine).",
    "",
    "| stage | fault | deadline ms | frames, each once in order | fallbacks in the outage | worst gap before the kill ms | worst gap ms | kill -> model again ms | restart -> model again ms | back-off ms |",
    "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
]
for r in rows:
    md.append(
        f"| {r['stage']} | {r['fault']} | {r['deadline_ms']:.0f} | {r['frames']}, "
        f"{'yes' if r['answered_once_in_order'] else 'NO'} | {r['fallback_answers']} | "
        f"{r['worst_gap_before_kill_ms']:.0f} | {r['worst_gap_ms']:.0f} | {r['outage_ms']:.0f} | "
        f"{r['model_back_after_restart_ms']:.0f} | {r['backoff_ms']} |"
    )
md += [
    "",
    "A restarted tensorizer or safety stage receives the frames that were in flight through the "
    "PerceptionFrame link's history (`[ipc] frame_history`), so few or no frames need a fallback; "
    "a restarted inference stage loads and warms up its model first (about a second here), the "
    "safety stage answers the frames meanwhile at their deadline. Not in the matrix yet: the feed "
    "killed (not restarted: the pipeline stops), faults other than SIGKILL (a hung stage, a stage "
    "that exits at once on every start: its budget stops the pipeline, `launcher::RestartPolicy` "
    "unit tests).",
    "",
]
open(os.path.join(out_dir, "faults.md"), "w").write("\n".join(md))
json.dump(rows, open(os.path.join(out_dir, "faults.json"), "w"), indent=1)
print(f"wrote {out_dir}/faults.md")
PY
