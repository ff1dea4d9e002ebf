"""What holds a trained model back, in one report (issue 12): what earlier sessions computed by hand.

    python -m emoe.diagnose --data DATASET [--split val] [--limit 640] RUN_DIR [--closed-loop RESULTS.json ...]

Open loop, on the dataset split (the same samples training validates on):
- **top-1 vs best-of-K gap**: ADE/FDE of the most probable mode against the best of the K modes
  (minADE/minFDE); a large gap says the modes are good and the choice is not;
- **score-head agreement**: how often the most probable mode is the mode the loss assigns (the
  anchor nearest the ground-truth endpoint, or the nearest mode, as the config says), and the
  mode distribution's mean entropy against ln K (uniform);
- per sample kind (logged, perturbed start, other vehicle as ego, visited state) where the
  dataset says (``sample_kind``), the same ADE/FDE: does the model get back from a perturbed start?

With ``--input-ablations``, on the same samples: what the scene around the ego does to the
choice of speed. For the samples where the logged ego drives (faster than 3 m/s at 3 s), the
speed at 3 s of the chosen mode, the probability-weighted speed and the median over the K modes,
against the log's, with the input as it is and with parts of it masked out (the lanes off the
route, the agents, the static objects, all three, the speed limits). A choice that falls while
the modes stay is the score head reading the context (session 17, the release: on the five real scenes the
chosen mode drove at 2.45 m/s against the log's 5.50 and the modes' median 5.31; with the
route's lanes alone and no agents or static objects, 5.30; on the generated world 7.21 as is and
7.44 so masked, against the log's 7.58).

Closed loop, from ``eval-planners`` JSON files (their ``records`` and ``learned`` counters):
- per planner and scene type: score, drivable-area compliance, no-at-fault-collision rate;
- the kinematic-check pass rate of the basic validator (steps whose candidate passed the Rust
  ``safety::check_candidate``, the only implementation of those limits), and the reasons counted.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .config import ConfigError
from .contract import load_contract
from .dataset import DatasetError, ShardDataset
from .evaluate import load_run
from .losses import heading_to_cos_sin, nearest_anchor, nearest_mode

KINDS = {0: "logged", 1: "perturbed", 2: "other_vehicle", 3: "other_vehicle_perturbed", 4: "visited"}


@torch.no_grad()
def open_loop(model, cfg, ds: ShardDataset, limit: int, batch_size: int = 64) -> dict[str, Any]:
    c = ds.contract
    n = min(limit, len(ds)) if limit else len(ds)
    idx_all = np.linspace(0, len(ds) - 1, n).astype(np.int64) if n < len(ds) else np.arange(len(ds))
    kinds = ds.sample_kind[idx_all]
    rows: dict[str, list[np.ndarray]] = defaultdict(list)
    agree = entropy = 0.0
    count = 0
    k_modes = c.cap("K_A")
    for start in range(0, n, batch_size):
        idx = idx_all[start : start + batch_size]
        inputs, targets = ds.batch(idx)
        out = model(**inputs)
        traj = out["trajectories"][..., :2]
        probs = out["probabilities"]
        top = probs.argmax(-1)
        gt = targets["gt_ego_future"][..., :2]
        m = targets["gt_ego_future_mask"].bool()
        err_k = (traj - gt.unsqueeze(1)).norm(dim=-1)
        mk = m.unsqueeze(1).float()
        ade_k = (err_k * mk).sum(-1) / mk.sum(-1).clamp(min=1)
        last = m.shape[1] - 1 - torch.flip(m, dims=[1]).float().argmax(-1)
        fde_k = err_k.gather(-1, last[:, None, None].expand(-1, err_k.shape[1], 1)).squeeze(-1)
        ar = torch.arange(len(idx))
        gt5 = heading_to_cos_sin(targets["gt_ego_future"], c.channel("traj", "heading"))
        ix = c.channel("model_traj", "x")
        if cfg.loss.mode_assignment == "anchor":
            assigned = nearest_anchor(out["mode_anchors"], gt5[..., ix : ix + 2], m)
        else:
            assigned = nearest_mode(out["trajectories"][..., ix : ix + 2], gt5[..., ix : ix + 2], m)
        valid = m.any(-1)
        agree += float((top == assigned)[valid].sum())
        entropy += float((-(probs.clamp(min=1e-9).log() * probs).sum(-1))[valid].sum())
        count += int(valid.sum())
        stats = torch.stack([ade_k[ar, top], fde_k[ar, top], ade_k.amin(-1), fde_k.amin(-1)], -1).numpy()
        kind = kinds[start : start + len(idx)]
        for j in range(len(idx)):
            if bool(valid[j]):
                rows[KINDS.get(int(kind[j]), str(int(kind[j])))].append(stats[j])
                rows["all"].append(stats[j])
    per_kind = {}
    for name, v in rows.items():
        a = np.array(v)
        per_kind[name] = {"samples": len(a), "ade_top1_m": float(a[:, 0].mean()), "fde_top1_m": float(a[:, 1].mean()), "min_ade_m": float(a[:, 2].mean()), "min_fde_m": float(a[:, 3].mean())}
    return {
        "samples": count,
        "score_head_agrees_with_assigned_mode": agree / max(1, count),
        "mode_entropy_nats": entropy / max(1, count),
        "uniform_entropy_nats": math.log(k_modes),
        "by_kind": per_kind,
    }


def _masked(inputs: dict[str, torch.Tensor], c, what: tuple[str, ...]) -> dict[str, torch.Tensor]:
    x = {k: v.clone() for k, v in inputs.items()}
    if "off_route_lanes" in what:
        off = x["map_attrs"][..., c.channel("map_attr", "on_route")] < 0.5
        x["map_mask"][off] = 0
        x["map_points_mask"][off] = 0
    if "agents" in what:
        x["agents_mask"][:] = 0
        x["agents"][:] = 0
    if "stationary_agents" in what:
        now = x["agents"][:, :, -1]
        v = torch.hypot(now[..., c.channel("agent", "vx")], now[..., c.channel("agent", "vy")])
        standing = (v < 0.5) & (x["agents_mask"][:, :, -1] > 0)
        x["agents_mask"][standing] = 0
        x["agents"][standing] = 0
    if "static_objects" in what:
        x["static_mask"][:] = 0
        x["static_objects"][:] = 0
    if "speed_limits" in what:
        x["map_attrs"][..., c.channel("map_attr", "speed_limit")] = 0
        x["map_attrs"][..., c.channel("map_attr", "has_speed_limit")] = 0
    return x


INPUT_ABLATIONS: dict[str, tuple[str, ...]] = {
    "as is": (),
    "no lanes off the route": ("off_route_lanes",),
    "no agents": ("agents",),
    "no static objects": ("static_objects",),
    "route lanes only, no agents, no static objects": ("off_route_lanes", "agents", "static_objects"),
    "route lanes and agents (no static objects)": ("off_route_lanes", "static_objects"),
    "route lanes and static objects (no agents)": ("off_route_lanes", "agents"),
    "all lanes (no agents, no static objects)": ("agents", "static_objects"),
    "no standing agents (< 0.5 m/s)": ("stationary_agents",),
    "no speed limits": ("speed_limits",),
}


@torch.no_grad()
def input_ablations(model, ds: ShardDataset, limit: int, at_step: int = 30, min_speed_mps: float = 3.0,
                    batch_size: int = 64) -> dict[str, Any]:
    """The chosen mode's speed at ``at_step`` (0.1 s steps) against the log's and the modes'
    median, with parts of the input masked out (:data:`INPUT_ABLATIONS`), over the samples whose
    logged speed there is above ``min_speed_mps``. Also the scene's density (polylines, agents and
    static objects valid), to compare datasets. Batches of ``batch_size``, as :func:`open_loop`."""
    c = ds.contract
    n = min(limit, len(ds)) if limit else len(ds)
    idx_all = np.linspace(0, len(ds) - 1, n).astype(np.int64) if n < len(ds) else np.arange(len(ds))
    dens = {"polylines": 0.0, "agents": 0.0, "static_objects": 0.0}
    sums = {name: np.zeros(3) for name in INPUT_ABLATIONS}
    log_sum, driving = 0.0, 0
    for start in range(0, n, batch_size):
        inputs, targets = ds.batch(idx_all[start : start + batch_size])
        gt = targets["gt_ego_future"][..., :2]
        ok = targets["gt_ego_future_mask"].bool()
        log_v = (gt[:, at_step] - gt[:, at_step - 1]).norm(dim=-1) / c.dt_s
        sel = ok[:, at_step] & ok[:, at_step - 1] & (log_v > min_speed_mps)
        dens["polylines"] += float(inputs["map_mask"].float().sum())
        dens["agents"] += float(inputs["agents_mask"][:, :, -1].float().sum())
        dens["static_objects"] += float(inputs["static_mask"].float().sum())
        if not sel.any():
            continue
        driving += int(sel.sum())
        log_sum += float(log_v[sel].sum())
        for name, what in INPUT_ABLATIONS.items():
            o = model(**_masked(inputs, c, what))
            tr = o["trajectories"][..., :2]
            v = (tr[:, :, at_step] - tr[:, :, at_step - 1]).norm(dim=-1) / c.dt_s  # [B, K]
            p = o["probabilities"]
            chosen = v.gather(1, p.argmax(-1, keepdim=True))[:, 0]
            sums[name] += [float(chosen[sel].sum()), float((p * v).sum(-1)[sel].sum()), float(v.median(dim=1).values[sel].sum())]
    out: dict[str, Any] = {"samples": driving, "of": n, "at_s": at_step * c.dt_s,
                           "log_speed_mps": log_sum / driving if driving else math.nan,
                           "density": {k: v / n for k, v in dens.items()}, "rows": {}}
    if driving:
        for name, (chosen, weighted, median) in sums.items():
            out["rows"][name] = {"chosen_mps": chosen / driving, "probability_weighted_mps": weighted / driving,
                                 "median_mode_mps": median / driving}
    return out


def closed_loop(path: Path) -> dict[str, Any]:
    r = json.loads(path.read_text(encoding="utf-8"))
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for rec in r.get("records", []):
        groups[(rec["planner"], rec["scene_type"])].append(rec["report"])
        groups[(rec["planner"], "overall")].append(rec["report"])
    table = {}
    for (planner, scene), reps in sorted(groups.items()):
        table.setdefault(planner, {})[scene] = {
            "n": len(reps),
            "score": 100 * float(np.mean([x["score"] for x in reps])),
            "dac": 100 * float(np.mean([x["drivable_area_compliance"] for x in reps])),
            "nc": 100 * float(np.mean([x["no_at_fault_collisions"] for x in reps])),
        }
    learned = {}
    for row in r.get("learned", []):
        steps = max(1, int(row.get("steps", 0)))
        learned[row["planner"]] = {
            "post_processor": row.get("post_processor"),
            "candidate_step_rate": row.get("candidate_steps", 0) / steps,
            "reasons": row.get("reasons"),
        }
    return {"file": str(path), "per_scene": table, "learned": learned}


def report_text(result: dict[str, Any]) -> str:
    lines = []
    ol = result.get("open_loop")
    if ol:
        lines.append(f"open loop ({result['data']} {result['split']}, {ol['samples']} samples)")
        lines.append(f"  score head picks the assigned mode: {100 * ol['score_head_agrees_with_assigned_mode']:.1f} %; mode entropy {ol['mode_entropy_nats']:.2f} nats (uniform {ol['uniform_entropy_nats']:.2f})")
        lines.append("  kind                      n   ADE top-1  minADE   FDE top-1  minFDE")
        for k, v in ol["by_kind"].items():
            lines.append(f"  {k:22s} {v['samples']:5d}   {v['ade_top1_m']:7.2f}  {v['min_ade_m']:7.2f}   {v['fde_top1_m']:7.2f}  {v['min_fde_m']:7.2f}")
    ab = result.get("input_ablations")
    if ab:
        d = ab["density"]
        lines.append(f"input ablations ({result['data']} {result['split']}: {ab['samples']} of {ab['of']} samples driving, "
                     f"log {ab['log_speed_mps']:.2f} m/s at {ab['at_s']:.1f} s; on average {d['polylines']:.1f} polylines, "
                     f"{d['agents']:.1f} agents, {d['static_objects']:.1f} static objects)")
        lines.append("  input                                              chosen  prob-weighted  median mode (m/s)")
        for k, v in ab["rows"].items():
            lines.append(f"  {k:48s} {v['chosen_mps']:7.2f}  {v['probability_weighted_mps']:13.2f}  {v['median_mode_mps']:11.2f}")
    for cl in result.get("closed_loop", []):
        lines.append(f"closed loop ({cl['file']})")
        for planner, rows in cl["per_scene"].items():
            lines.append(f"  {planner}: " + ", ".join(f"{s} {v['score']:.1f} (DAC {v['dac']:.0f} %, NC {v['nc']:.0f} %)" for s, v in rows.items()))
        for planner, v in cl["learned"].items():
            lines.append(f"  {planner} ({v['post_processor']}): the model's candidate published on {100 * v['candidate_step_rate']:.1f} % of steps; refusals: {v['reasons']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m emoe.diagnose", description=__doc__.split("\n\n")[0])
    ap.add_argument("run", nargs="?", help="emoe.train run folder, or a checkpoint file (e.g. models/release/emoe-full.pt), for the open-loop part")
    ap.add_argument("--data", help="dataset folder")
    ap.add_argument("--split", default="val", choices=("train", "val", "test"))
    ap.add_argument("--limit", type=int, default=640, help="samples, spread over the split (0: all)")
    ap.add_argument("--input-ablations", action="store_true",
                    help="also: the chosen mode's speed with parts of the input masked out (the context's pull on the choice)")
    ap.add_argument("--closed-loop", nargs="*", default=[], help="eval-planners JSON files")
    ap.add_argument("--out", help="also write the report as JSON")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    result: dict[str, Any] = {"data": args.data, "split": args.split}
    try:
        if args.run:
            if not args.data:
                raise ConfigError("--data is needed with a run folder")
            contract = load_contract()
            model, cfg, _ = load_run(Path(args.run), contract)
            result["run"] = args.run
            ds = ShardDataset(args.data, args.split, contract)
            result["open_loop"] = open_loop(model, cfg, ds, args.limit)
            if args.input_ablations:
                result["input_ablations"] = input_ablations(model, ds, args.limit)
        result["closed_loop"] = [closed_loop(Path(p)) for p in args.closed_loop]
        if not args.run and not args.closed_loop:
            raise ConfigError("nothing to diagnose: give a run folder (with --data) and/or --closed-loop files")
    except (ConfigError, DatasetError, FileNotFoundError, json.JSONDecodeError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(report_text(result))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
