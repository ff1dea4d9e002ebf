#!/usr/bin/env python3
"""Real logs as other sources deliver them (issue 11), derived from the five Argoverse 2 files:

- ``__centreline-only``: lanes without boundaries or connectivity, no road edges (nuScenes-,
  Lyft-style maps); the simulator then derives each lane's area from its centreline and the
  documented default width;
- ``__late-ego``: every track, the ego's included, unobserved for the first 0.9 s (Waymo-style
  logs whose first samples are invalid); simulation starts at the first valid ego step;
- ``__2hz``: tracks annotated at 2 Hz and linearly interpolated to 10 Hz (nuScenes keyframes).

    python3 scripts/real_variants.py ../shared/data/real OUT_DIR
"""
import json
import math
import sys
from pathlib import Path


def centreline_only(s):
    s["id"] += "-centreline-only"
    for lane in s["lanes"]:
        lane.update(left_boundary=None, right_boundary=None, successors=[], predecessors=[],
                    left_neighbors=[], right_neighbors=[], is_intersection=None)
    s["road_edges"] = []
    return s


def late_ego(s, steps=9):
    s["id"] += "-late-ego"
    for a in s["agents"]:
        for t in range(min(steps, s["num_steps"])):
            a["valid"][t] = False
            for k in ("x", "y", "heading", "vx", "vy"):
                a[k][t] = None
    return s


def two_hz(s):
    s["id"] += "-2hz"
    n = s["num_steps"]
    for a in s["agents"]:
        for t in range(n):
            t0, t1 = (t // 5) * 5, (t // 5) * 5 + 5
            if t % 5 == 0 or not a["valid"][t] or t1 >= n or not (a["valid"][t0] and a["valid"][t1]):
                continue
            u = (t - t0) / 5
            for k in ("x", "y", "vx", "vy"):
                a[k][t] = a[k][t0] + (a[k][t1] - a[k][t0]) * u
            dh = math.atan2(math.sin(a["heading"][t1] - a["heading"][t0]), math.cos(a["heading"][t1] - a["heading"][t0]))
            a["heading"][t] = a["heading"][t0] + dh * u
    return s


def main(src: str, out: str) -> None:
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = sorted(Path(src).glob("*.json"))
    if not files:
        sys.exit(f"no scenario files in {src}")
    for f in files:
        for name, fn in (("centreline-only", centreline_only), ("late-ego", late_ego), ("2hz", two_hz)):
            s = fn(json.loads(f.read_text()))
            (out_dir / f"{f.stem}__{name}.json").write_text(json.dumps(s))
    print(f"{3 * len(files)} variants in {out_dir}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
