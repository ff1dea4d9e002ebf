"""The paper's result tables (Tables II-V) from the closed-loop and open-loop result files.

    python -m emoe.tables --real R.json --generated G.json --manifest DATASET/manifest.json \
        [--ablation VARIANT=CLOSED_LOOP.json ...] [--open-loop OPEN.json] --out docs/results/tables.md

R.json / G.json are ``eval-planners`` outputs (log replay, IDM, PDM-Closed, emoe, emoe_pp on the
real and the generated test scenarios); each ``--ablation`` is an ``eval-planners --planners emoe``
output for one Table V variant on the generated set; OPEN.json is ``python -m emoe.evaluate``'s.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .compare import compare, scores_of

PLANNER_NAMES = {
    "log_replay": "Log replay (expert)",
    "idm": "IDM",
    "pdm_closed": "PDM-Closed-style",
    # the paper's "without post-processing": the most probable trajectory straight to the tracker
    "emoe_top1": "EMoE w/o post-processing (top-1 to the tracker)",
    # the pipeline's safety stage: kinematic checks on the raw candidates, else a fallback
    "emoe": "EMoE + basic validator (safety stage)",
    "emoe_pp": "EMoE w/ post-processing (scoring)",
}
METRICS = [
    ("no_at_fault_collisions", "NC"),
    ("drivable_area_compliance", "DAC"),
    ("driving_direction_compliance", "DDC"),
    ("making_progress", "MP"),
    ("progress", "EP"),
    ("time_to_collision", "TTC"),
    ("speed_limit", "SLC"),
    ("comfort", "C"),
]
# Table V drives each variant without post-processing, like the paper's ablations
ABLATION_PLANNER = "emoe_top1"
VARIANT_NAMES = {
    "full": "EMoE (full)",
    "no_emoe": "w/o EMoE (one shared FFN)",
    "no_scene_query": "w/o scene-specific query",
    "no_interaction": "w/o interaction loss & prediction",
}


def _load(path: str) -> dict[str, Any]:
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        sys.exit(f"error: {path} not found")
    except json.JSONDecodeError as e:
        sys.exit(f"error: {path} is not JSON: {e}")


def _rows(result: dict[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    return {(r["planner"], r["scene_type"]): r for r in result["summary"]["rows"]}


def _planners(result: dict[str, Any]) -> list[str]:
    seen: list[str] = []
    for r in result["summary"]["rows"]:
        if r["planner"] not in seen:
            seen.append(r["planner"])
    return seen


def table_ii(real: dict, gen: dict) -> str:
    rr, gr = _rows(real), _rows(gen)
    n_real = next((r["count"] for (p, s), r in rr.items() if s == "overall"), 0)
    n_gen = next((r["count"] for (p, s), r in gr.items() if s == "overall"), 0)
    out = [
        "## Table II: closed-loop CLS-NR score",
        "",
        f"| planner | generated test ({n_gen}) | real AV2 ({n_real}) |",
        "| --- | ---: | ---: |",
    ]
    for p in _planners(gen):
        out.append(f"| {PLANNER_NAMES.get(p, p)} | {_score_ci(gr.get((p, 'overall')))} | {_score_ci(rr.get((p, 'overall')))} |")
    out += ["", "Scores x100 with the 95 % bootstrap interval over scenarios in brackets."]
    return "\n".join(out)


def _score_ci(row: dict[str, Any] | None) -> str:
    """``score (lo-hi)`` of one summary row, ``-`` when the planner did not run."""
    if not row:
        return "-"
    ci = row.get("score_ci95")
    return f"{row['score']:.2f} ({ci[0]:.1f}-{ci[1]:.1f})" if ci else f"{row['score']:.2f}"


def table_iii(result: dict, title: str) -> str:
    rows = _rows(result)
    out = [f"## Table III: per-metric CLS-NR, {title}", "", "| planner | score | " + " | ".join(m for _, m in METRICS) + " |", "| --- | ---: | " + " | ".join("---:" for _ in METRICS) + " |"]
    for p in _planners(result):
        r = rows[(p, "overall")]
        out.append(f"| {PLANNER_NAMES.get(p, p)} | {r['score']:.2f} | " + " | ".join(f"{r[k]:.1f}" for k, _ in METRICS) + " |")
    return "\n".join(out)


def table_iv(gen: dict, train_counts: dict[str, int], planners: list[str]) -> str:
    rows = _rows(gen)
    scenes = sorted({s for (_, s) in rows if s != "overall"})
    out = [
        "## Table IV: CLS-NR score per scene type (generated test set)",
        "",
        "| scene type | training samples | test scenarios | " + " | ".join(PLANNER_NAMES.get(p, p) for p in planners) + " |",
        "| --- | ---: | ---: | " + " | ".join("---:" for _ in planners) + " |",
    ]
    for s in scenes + ["overall"]:
        n = next((rows[(p, s)]["count"] for p in planners if (p, s) in rows), 0)
        cells = []
        best = max((rows[(p, s)]["score"] for p in planners if (p, s) in rows and p != "log_replay"), default=None)
        for p in planners:
            r = rows.get((p, s))
            if r is None:
                cells.append("-")
                continue
            v = f"{r['score']:.2f}"
            cells.append(f"**{v}**" if p != "log_replay" and r["score"] == best else v)
        count = sum(train_counts.values()) if s == "overall" else train_counts.get(s, 0)
        out.append(f"| {s} | {count} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(out)


# the equal-budget run folders: scripts/train-ablations.sh's abl-<variant> (the final recipe),
# scripts/train-cpu.sh's cpu-<variant> (the first wave's open-loop recipe)
ABLATION_RUN_PREFIXES = ("abl-", "cpu-")


def _ablation_variant(run_name: str) -> str | None:
    """The variant of one of the equal-budget runs (``abl-<variant>``, ``cpu-<variant>``), else None."""
    for prefix in ABLATION_RUN_PREFIXES:
        if run_name.startswith(prefix) and run_name[len(prefix):] in VARIANT_NAMES:
            return run_name[len(prefix):]
    return None


def _open_loop_cols(o: dict[str, Any]) -> str:
    """Table V's open-loop columns of one emoe.evaluate run entry."""
    return (
        f"{o['ade_m']:.3f} | {o['fde_m']:.3f} | {o.get('min_ade_m', float('nan')):.3f} | {o.get('min_fde_m', float('nan')):.3f} | "
        f"{o['miss_rate_2m']:.3f} | {o['router_accuracy']:.3f} | {o['prediction_ade_m']:.3f} | "
        f"{o.get('checkpoint_epoch', '-')} of {o.get('epochs', '-')} / {o.get('checkpoint_steps', '-')} | {o.get('train_elapsed_s', 0) / 60:.0f}"
    )


def _ablation_costs(ablations: dict[str, dict]) -> dict[str, dict]:
    """variant -> the full model's paired score difference against it (``emoe.compare``'s row),
    for every variant but the full one, when the full one was driven."""
    full = ablations.get("full")
    if not full:
        return {}
    a = scores_of(full, ABLATION_PLANNER)
    out = {}
    for variant, result in ablations.items():
        if variant != "full":
            out[variant] = compare(a, scores_of(result, ABLATION_PLANNER), resamples=2000, seed=0)[-1]
    return out


def table_v(ablations: dict[str, dict], open_loop: dict | None) -> str:
    out = [
        "## Table V: ablations (same data, same budget; closed loop without post-processing)",
        "",
        "| variant | CLS-NR (generated) | full - variant (95 % paired) | NC | DAC | EP | ADE (m) | FDE (m) | minADE (m) | minFDE (m) | miss@2 m | router acc. | pred. ADE (m) | checkpoint (epoch / steps) | train time (min) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    runs = (open_loop or {}).get("runs", {})
    costs = _ablation_costs(ablations)
    # the equal-budget runs are scripts/train-cpu.sh's cpu-<variant> folders
    by_variant = {v.get("variant"): v for v in runs.values()}
    by_variant.update({_ablation_variant(name): v for name, v in runs.items() if _ablation_variant(name)})
    for variant, result in ablations.items():
        r = _rows(result).get((ABLATION_PLANNER, "overall"))
        o = by_variant.get(variant, {})
        c = costs.get(variant)
        cost = f"{c['diff']:+.2f} ({c['ci95'][0]:+.2f}..{c['ci95'][1]:+.2f})" if c else "-"
        cl = f"{_score_ci(r)} | {cost} | {r['no_at_fault_collisions']:.1f} | {r['drivable_area_compliance']:.1f} | {r['progress']:.1f}" if r else "- | - | - | -"
        ol = (
            _open_loop_cols(o)
            if o
            else "- | - | - | - | - | - | - | - | -"
        )
        out.append(f"| {VARIANT_NAMES.get(variant, variant)} | {cl} | {ol} |")
    # runs that are not one of the equal-budget variants (the deployed model): open loop only
    for name, o in runs.items():
        if not _ablation_variant(name):
            out.append(f"| *{name}: the deployed model, another head and budget (not an ablation)* | Table II | - | - | - | - | {_open_loop_cols(o)} |")
    if costs:
        costly = [VARIANT_NAMES.get(v, v) for v, c in costs.items() if c["diff"] >= 0.5]
        cheap = [VARIANT_NAMES.get(v, v) for v, c in costs.items() if c["diff"] < 0.5]
        out += ["", "Paired over the same scenarios (`python -m emoe.compare`, 2,000 resamples). "
                + (f"Costs >= 0.5 points: {', '.join(costly)}. " if costly else "")
                + (f"Does not cost >= 0.5 points at this budget: {', '.join(cheap)}." if cheap else "")]
    if open_loop:
        out += ["", f"Open-loop columns: the most probable mode (ADE, FDE, miss rate) and the best of the 24 modes (minADE, minFDE) of each run's best.pt (the epoch with the lowest validation FDE) on the dataset's {open_loop['split']} split ({open_loop['samples']} samples, `python -m emoe.evaluate`)."]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m emoe.tables", description=__doc__.split("\n\n")[0])
    ap.add_argument("--real", required=True)
    ap.add_argument("--generated", required=True)
    ap.add_argument("--manifest", required=True, help="the training dataset's manifest.json (training counts per scene type)")
    ap.add_argument("--ablation", action="append", default=[], metavar="VARIANT=JSON")
    ap.add_argument("--open-loop")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    real, gen, manifest = _load(args.real), _load(args.generated), _load(args.manifest)
    counts: dict[str, int] = {}
    for sc in manifest.get("scenarios", []):
        if sc.get("split") == "train":
            for scene, n in sc.get("per_scene", {}).items():
                counts[scene] = counts.get(scene, 0) + int(n)
    if not counts:
        sys.exit(f"error: {args.manifest} has no training counts per scene type")
    ablations: dict[str, dict] = {}
    for a in args.ablation:
        variant, sep, path = a.partition("=")
        if not sep or variant not in VARIANT_NAMES:
            sys.exit(f"error: --ablation wants VARIANT=JSON with VARIANT one of {sorted(VARIANT_NAMES)}, got {a!r}")
        ablations[variant] = _load(path)
    open_loop = _load(args.open_loop) if args.open_loop else None
    planners = _planners(gen)
    parts = [
        "# Results like the paper's Tables II-V",
        "",
        f"Generated by `python -m emoe.tables` from `{args.real}`, `{args.generated}`"
        + (f", `{args.open_loop}`" if args.open_loop else "")
        + "".join(f", `{a.partition('=')[2]}`" for a in args.ablation)
        + ". Each source file ends with the command that made it.",
        "",
        f"Model of the EMoE rows: {gen.get('model_note') or 'see the source files'}",
        "",
        table_ii(real, gen),
        "",
        table_iii(gen, "generated test set"),
        "",
        table_iii(real, "real AV2 scenarios"),
        "",
        table_iv(gen, counts, planners),
    ]
    if ablations:
        parts += ["", table_v(ablations, open_loop)]
    Path(args.out).write_text("\n".join(parts) + "\n", encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
