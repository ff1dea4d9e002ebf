#!/usr/bin/env python3
"""Soak: the four-process pipeline on a looping replay for a given time, watched from outside.

Starts ``launcher run --scenario S --repeat N --mode <rate/10>x`` under its own iceoryx2 prefix
(the scenario replayed back to back, frame ids and scenario time going on), and every
``--sample-s`` seconds reads, for the launcher and each stage it runs (found again at every
sample, so a restarted stage is followed): RSS (``/proc/PID/status`` VmRSS), open files
(``/proc/PID/fd``), and the /dev/shm entries of the run's prefix. Each minute it reads the run
file's new lines and takes the end-to-end latency percentiles of the frames answered in that
minute (SafeTrajectory published - PerceptionFrame published, the launcher report's "end to
end"), with the answers' status counts. At the end (the duration reached: SIGINT to the
launcher, which stops the pipeline as a user would) it checks what a leak would show:

- every stage still running is the one it started with (no restart), the launcher's exit is
  clean, nothing of the prefix is left in /dev/shm after it;
- open files per process the same in the last minute as in the first;
- RSS per process in the last minute within ``--rss-slack-mb`` of the first full minute;
- every frame the feed published answered (the adapter itself fails the run on a missing,
  repeated or out-of-order answer; the run file is checked for gaps too).

Writes ``OUT/soak.json`` (every sample, every minute) and ``OUT/soak.md``; exits 1 when a check
fails. ``--smoke`` is CI's short run (``scripts/test.sh``: 2 minutes). Figures are measurements
of this machine, never asserted on time.

  python3 scripts/soak.py --minutes 60 --out docs/results/soak
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("perception-adapter", "tensorizer", "inference", "safety")


def children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            text = Path(f"/proc/{pid}/task/{task}/children").read_text()
            out.extend(int(c) for c in text.split())
    except OSError:
        pass
    return out


def proc_name(pid: int) -> str | None:
    try:
        argv0 = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0", 1)[0].decode()
    except OSError:
        return None
    name = Path(argv0).name
    # the external post-processor runs as python; the default stages by their binary names
    return name if name in STAGES else ("safety" if "postprocessor" in argv0 else name)


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def open_files(pid: int) -> int | None:
    try:
        return len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None


def shm_entries(prefix: str) -> list[str]:
    found = []
    for dirpath, _dirs, files in os.walk("/dev/shm"):
        found.extend(os.path.join(dirpath, f) for f in files if prefix in f)
    return sorted(found)


def percentile(sorted_v: list[float], q: float) -> float | None:
    """Nearest rank (the report's definition: ceil(q * n)-th value)."""
    if not sorted_v:
        return None
    k = max(1, math.ceil(q * len(sorted_v)))
    return sorted_v[min(k, len(sorted_v)) - 1]


def sample(launcher_pid: int, prefix: str) -> dict:
    procs = {"launcher": launcher_pid}
    for c in children(launcher_pid):
        n = proc_name(c)
        if n:
            procs[n] = c
    return {
        "t_s": time.monotonic(),
        "pids": procs,
        "rss_kb": {n: rss_kb(p) for n, p in procs.items()},
        "open_files": {n: open_files(p) for n, p in procs.items()},
        "shm_entries": len(shm_entries(prefix)),
    }


class RunTail:
    """Reads the run file's lines as they are appended."""

    def __init__(self, path: Path):
        self.path = path
        self.offset = 0
        self.partial = b""

    def new_records(self) -> list[dict]:
        try:
            with open(self.path, "rb") as f:
                f.seek(self.offset)
                data = f.read()
        except FileNotFoundError:
            return []
        self.offset += len(data)
        data = self.partial + data
        lines = data.split(b"\n")
        self.partial = lines.pop()
        out = []
        for line in lines:
            if not line.strip():
                continue
            r = json.loads(line)
            if "frame_id" in r:
                out.append(r)
        return out


def minute_row(minute: int, records: list[dict], samples: list[dict]) -> dict:
    answers = [r for r in records if not r.get("late")]
    e2e = sorted(
        (r["stamps_ns"][3][1] - r["stamps_ns"][0][1]) / 1e6
        for r in answers
        if r["stamps_ns"][0][1] and r["stamps_ns"][3][1] >= r["stamps_ns"][0][1]
    )
    status: dict[str, int] = {}
    for r in answers:
        status[r["status"]] = status.get(r["status"], 0) + 1
    last = samples[-1] if samples else {}
    return {
        "minute": minute,
        "answers": len(answers),
        "rate_hz": len(answers) / 60.0,
        "e2e_ms": {q: percentile(e2e, p) for q, p in (("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("max", 1.0))},
        "status": status,
        "rss_mb": {n: (v / 1024 if v else None) for n, v in last.get("rss_kb", {}).items()},
        "open_files": last.get("open_files", {}),
        "shm_entries": last.get("shm_entries"),
    }


def fmt(v, spec=".1f") -> str:
    return "-" if v is None else format(v, spec)


def write_md(out: Path, result: dict) -> None:
    rows = result["minutes"]
    names = ["launcher", *STAGES]
    lines = [
        f"# Soak: {result['minutes_run']:.1f} min at {result['rate_hz']:g} Hz requested",
        "",
        f"Command: `{result['command']}`",
        f"Scenario `{result['scenario']}`, model `{result['model']}`; {result['frames_answered']} frames answered "
        f"({result['achieved_hz']:.1f} Hz achieved), launcher exit {result['launcher_exit']}.",
        "",
        "| min | answers | Hz | e2e p50 | p99 | max | status | "
        + " | ".join(f"RSS {n} MB" for n in names)
        + " | open files (l/a/t/i/s) | /dev/shm |",
        "| --- | ---: | ---: | ---: | ---: | ---: | --- | " + " | ".join("---:" for _ in names) + " | --- | ---: |",
    ]
    for r in rows:
        st = ", ".join(f"{k} {v}" for k, v in sorted(r["status"].items()))
        rss = " | ".join(fmt(r["rss_mb"].get(n)) for n in names)
        fds = "/".join(str(r["open_files"].get(n, "-")) for n in names)
        e = r["e2e_ms"]
        lines.append(
            f"| {r['minute']} | {r['answers']} | {r['rate_hz']:.1f} | {fmt(e['p50'])} | {fmt(e['p99'])} | "
            f"{fmt(e['max'])} | {st} | {rss} | {fds} | {r['shm_entries']} |"
        )
    lines += ["", "## Checks", ""]
    for c in result["checks"]:
        lines.append(f"- {'ok' if c['ok'] else 'FAILED'}: {c['what']}")
    lines.append("")
    (out / "soak.md").write_text("\n".join(lines))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--rate-hz", type=float, default=100.0, help="frames per second asked of the feed")
    ap.add_argument("--scenario", type=Path, default=None, help="default: the first real scenario")
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "planner.toml")
    ap.add_argument("--model", type=Path, default=None, help="model file (default: the config's)")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "soak")
    ap.add_argument("--sample-s", type=float, default=5.0)
    ap.add_argument("--rss-slack-mb", type=float, default=8.0)
    ap.add_argument("--bin-dir", type=Path, default=None)
    ap.add_argument("--smoke", action="store_true", help="CI's short run: 2 minutes unless --minutes is given")
    args = ap.parse_args()
    if args.smoke and "--minutes" not in sys.argv:
        args.minutes = 2.0
    if args.minutes < 2.0:
        print("soak: --minutes must be >= 2 (the checks compare the first and the last minute)", file=sys.stderr)
        return 2

    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    bin_dir = args.bin_dir or (target / "release")
    launcher = bin_dir / "launcher"
    if not launcher.exists():
        print(f"soak: {launcher} not found: build it first (cargo build --release --workspace)", file=sys.stderr)
        return 2
    if args.scenario is None:
        real = sorted((ROOT.parent / "shared" / "data" / "real").glob("*.json"))
        if not real:
            print("soak: no scenario given and none under ../shared/data/real", file=sys.stderr)
            return 2
        args.scenario = real[0]
    scenario = json.loads(args.scenario.read_text()) if args.scenario.suffix == ".json" else {}
    steps = int(scenario.get("num_steps", 110))
    dt = float(scenario.get("dt_s", 0.1))
    speedup = args.rate_hz * dt
    # passes enough for the duration even if the chain kept up with the rate; the launcher is
    # stopped at the duration (the user's signal), the rest is never played
    passes = max(2, math.ceil(args.minutes * 60 * args.rate_hz / max(1, steps - 19)) + 1)

    args.out.mkdir(parents=True, exist_ok=True)
    prefix = f"soak{os.getpid()}_"
    run_file = args.out / "soak-run.jsonl"
    if run_file.exists():
        run_file.unlink()
    cmd = [
        str(launcher), "run", "--config", str(args.config), "--scenario", str(args.scenario),
        "--repeat", str(passes), "--mode", f"{speedup:g}x", "--prefix", prefix,
        "--run-file", str(run_file), "--bin-dir", str(bin_dir),
    ]
    if args.model:
        cmd += ["--model", str(args.model)]
    log = open(args.out / "soak-launcher.log", "w")
    started = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    tail = RunTail(run_file)
    samples: list[dict] = []
    minutes: list[dict] = []
    minute_records: list[dict] = []
    all_ids: list[int] = []
    first_pids: dict[str, int] = {}
    end = started + args.minutes * 60
    next_minute = started + 60
    exit_code = None
    while True:
        now = time.monotonic()
        exit_code = proc.poll()
        if exit_code is not None:
            break
        s = sample(proc.pid, prefix)
        samples.append(s)
        if not first_pids and all(n in s["pids"] for n in STAGES):
            first_pids = dict(s["pids"])
        recs = tail.new_records()
        minute_records.extend(recs)
        all_ids.extend(r["frame_id"] for r in recs if not r.get("late"))
        if now >= next_minute:
            minutes.append(minute_row(len(minutes) + 1, minute_records, samples))
            m = minutes[-1]
            print(
                f"soak: minute {m['minute']}: {m['answers']} answers, e2e p50 {fmt(m['e2e_ms']['p50'])} / "
                f"p99 {fmt(m['e2e_ms']['p99'])} ms, RSS MB {json.dumps({k: round(v or 0, 1) for k, v in m['rss_mb'].items()})}, "
                f"/dev/shm {m['shm_entries']}",
                flush=True,
            )
            minute_records = []
            next_minute += 60
        if now >= end:
            break
        # wake for the next sample, the minute's end, or the run's end, whichever is first
        time.sleep(max(0.05, min(now + args.sample_s, next_minute, end) - time.monotonic()))
    last_pids = dict(samples[-1]["pids"]) if samples else {}
    stopped_by_us = exit_code is None
    if stopped_by_us:
        proc.send_signal(signal.SIGINT)
        try:
            exit_code = proc.wait(timeout=300)
        except subprocess.TimeoutExpired:
            proc.kill()
            exit_code = proc.wait()
    log.close()
    elapsed_min = (time.monotonic() - started) / 60
    recs = tail.new_records()
    all_ids.extend(r["frame_id"] for r in recs if not r.get("late"))
    left = shm_entries(prefix)

    checks = []

    def check(ok: bool, what: str) -> None:
        checks.append({"ok": bool(ok), "what": what})

    check(stopped_by_us, f"the pipeline ran the whole {args.minutes:g} min (launcher exit code {exit_code}; log {args.out / 'soak-launcher.log'})")
    check(exit_code == 0, f"the launcher stopped cleanly on SIGINT (exit {exit_code})")
    check(bool(first_pids) and all(first_pids.get(n) == last_pids.get(n) for n in STAGES),
          f"no stage restarted (first pids {first_pids}, last {last_pids})")
    check(not left, f"nothing of prefix {prefix} left in /dev/shm after the launcher ({len(left)} entries: {left[:4]})")
    gaps = [b for a, b in zip(all_ids, all_ids[1:]) if b != a + 1]
    check(bool(all_ids) and all_ids[0] == 1 and not gaps,
          f"every frame answered once, in order, in the run file ({len(all_ids)} answers, {len(gaps)} gaps or repeats)")
    if len(minutes) >= 2:
        first, last = minutes[0], minutes[-1]
        for n in ("launcher", *STAGES):
            f0, f1 = first["open_files"].get(n), last["open_files"].get(n)
            check(f0 is not None and f0 == f1, f"{n}: open files in minute 1 and minute {last['minute']}: {f0} -> {f1}")
            r0, r1 = first["rss_mb"].get(n), last["rss_mb"].get(n)
            check(r0 is not None and r1 is not None and r1 - r0 <= args.rss_slack_mb,
                  f"{n}: RSS minute 1 -> {last['minute']}: {fmt(r0)} -> {fmt(r1)} MB (slack {args.rss_slack_mb:g} MB)")
        check(first["shm_entries"] == last["shm_entries"],
              f"/dev/shm entries of the run minute 1 -> {last['minute']}: {first['shm_entries']} -> {last['shm_entries']}")
    else:
        check(False, f"at least two full minutes measured (got {len(minutes)})")

    result = {
        "command": " ".join(["python3", "scripts/soak.py", *sys.argv[1:]]),
        "launcher_command": cmd,
        "scenario": str(args.scenario.name),
        "model": str(args.model or "config"),
        "rate_hz": args.rate_hz,
        "minutes_run": elapsed_min,
        "frames_answered": len(all_ids),
        "achieved_hz": len(all_ids) / max(1e-9, elapsed_min * 60),
        "launcher_exit": exit_code,
        "minutes": minutes,
        "samples": samples,
        "checks": checks,
    }
    (args.out / "soak.json").write_text(json.dumps(result, indent=1))
    write_md(args.out, result)
    failed = [c for c in checks if not c["ok"]]
    for c in checks:
        print(f"soak: {'ok' if c['ok'] else 'FAILED'}: {c['what']}")
    print(f"soak: wrote {args.out / 'soak.md'} and soak.json")
    # the run file of an hour is large and says nothing the summary does not
    if not failed and not args.smoke:
        run_file.unlink(missing_ok=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
