"""Paired comparison of two planners' closed-loop scores on the same scenarios.

    python -m emoe.compare RESULT.json:PLANNER_A RESULT.json:PLANNER_B [--resamples 2000] [--seed 0]

Each side is an ``eval-planners`` JSON and one of its planners. The scores are paired by
scenario id (only scenarios both sides ran count); prints the mean of A, of B and of A - B with
a 95 % paired bootstrap interval over scenarios (x100, as the tables), overall and per scene
type.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
from pathlib import Path


def scores_of(result: dict, planner: str) -> dict[str, tuple[str, float]]:
    """scenario id -> (scene type, score x100) of one planner in a loaded eval-planners result."""
    return {
        r["scenario_id"]: (r["scene_type"], 100.0 * r["report"]["score"])
        for r in result.get("records", [])
        if r["planner"] == planner
    }


def scores(path: str, planner: str) -> dict[str, tuple[str, float]]:
    """:func:`scores_of` an eval-planners JSON file; an error naming the planners it has when
    ``planner`` is not one of them."""
    result = json.loads(Path(path).read_text(encoding="utf-8"))
    out = scores_of(result, planner)
    if not out:
        names = sorted({r["planner"] for r in result.get("records", [])})
        raise SystemExit(f"error: {path} has no records of planner {planner!r} (it has {', '.join(names)})")
    return out


def paired_interval(diffs: list[float], resamples: int, rng: random.Random) -> tuple[float, float]:
    """The 2.5 and 97.5 percentiles of the bootstrap means of ``diffs``."""
    n = len(diffs)
    means = sorted(sum(diffs[rng.randrange(n)] for _ in range(n)) / n for _ in range(resamples))
    return means[int(0.025 * (resamples - 1))], means[int(0.975 * (resamples - 1))]


def compare(a: dict[str, tuple[str, float]], b: dict[str, tuple[str, float]], resamples: int, seed: int) -> list[dict]:
    """One row per scene type and one ``overall``: n, mean A, mean B, mean A - B and its interval."""
    common = sorted(set(a) & set(b))
    if not common:
        raise SystemExit("error: the two sides share no scenario")
    rng = random.Random(seed)
    groups: dict[str, list[str]] = {}
    for sid in common:
        groups.setdefault(a[sid][0], []).append(sid)
    rows = []
    for name, ids in sorted(groups.items()) + [("overall", common)]:
        diffs = [a[s][1] - b[s][1] for s in ids]
        lo, hi = paired_interval(diffs, resamples, rng)
        rows.append({
            "scene_type": name,
            "n": len(ids),
            "a": sum(a[s][1] for s in ids) / len(ids),
            "b": sum(b[s][1] for s in ids) / len(ids),
            "diff": sum(diffs) / len(diffs),
            "ci95": [lo, hi],
        })
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m emoe.compare", description=__doc__.split("\n\n")[0])
    ap.add_argument("a", help="RESULT.json:PLANNER")
    ap.add_argument("b", help="RESULT.json:PLANNER")
    ap.add_argument("--resamples", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    sides = []
    for spec in (args.a, args.b):
        path, sep, planner = spec.rpartition(":")
        if not sep or not path:
            raise SystemExit(f"error: {spec!r}: want RESULT.json:PLANNER")
        sides.append(scores(path, planner))
    print(f"| scene type | n | A: {args.a} | B: {args.b} | A - B (95 % paired) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for r in compare(sides[0], sides[1], args.resamples, args.seed):
        print(f"| {r['scene_type']} | {r['n']} | {r['a']:.2f} | {r['b']:.2f} | {r['diff']:+.2f} ({r['ci95'][0]:+.2f}..{r['ci95'][1]:+.2f}) |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
