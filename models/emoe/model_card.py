"""The model card of a released model, written from the files that describe it.

    python -m emoe.model_card --run RUN --onnx models/release/emoe.onnx --manifest DS/manifest.json \
        --config-file configs/cpu-curve.json --command "bash scripts/train-deploy.sh" \
        [--closed-loop real=../docs/results/closed-loop-real.json ...] --out models/release/MODEL_CARD.md

Everything in the card comes from those files: the version and export parity from the ONNX
metadata, the network from the checkpoint's config (parameters counted, FLOPs counted on the
ONNX graph), the data from the dataset manifest, the training from the run's train config and
``metrics.jsonl``, and the closed-loop summary from ``eval-planners`` JSON. A card is therefore
regenerated, never edited, when the model changes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import onnx
import torch

from .config import ConfigError
from .contract import load_contract
from .efficiency import count_flops, params
from .evaluate import best_epoch, load_metrics, load_run, training_seconds
from .export import load_checkpoint

TERMS = ("total", "regression", "classification", "collision", "prediction", "router")


def _epochs(run: Path) -> list[dict[str, Any]]:
    rows = load_metrics(run)
    if not rows:
        raise ConfigError(f"{run / 'metrics.jsonl'} missing or empty: is {run} an emoe.train run folder?")
    return rows


def _stage(run: Path) -> str:
    """What the run a warm start came from took: steps and minutes, from its metrics."""
    try:
        epochs = _epochs(run)
    except ConfigError:
        return ""
    return f" (that run: {epochs[-1]['step']} steps in {training_seconds(epochs) / 60:.1f} min)"


def _overall(result: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {r["planner"]: r for r in result["summary"]["rows"] if r["scene_type"] == "overall"}


def _kept_sections(old_card: Path) -> str:
    """The data and training sections of an existing card (from ``## Data`` to the closed loop),
    for a re-export of the same weights whose run folder is gone."""
    try:
        text = old_card.read_text(encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"--refresh {old_card}: {e}") from e
    start = text.find("## Data")
    if start < 0:
        raise ConfigError(f"--refresh {old_card}: no '## Data' section to keep (is it a model card?)")
    end = text.find("## Closed loop", start)
    return text[start:end if end >= 0 else len(text)].rstrip("\n") + "\n"


def _run_sections(run: Path, manifest_path: Path, command: str, config_file: str, num_anchors: int) -> str:
    """The data and training sections, from the dataset manifest and the run folder."""
    out: list[str] = []
    w = out.append
    manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    splits = manifest["splits"]
    # best.pt keeps weights and config only; last.pt (emoe.train's resume point) the train config too
    last_pt = run / "last.pt"
    tc = (torch.load(last_pt, map_location="cpu", weights_only=False).get("train_config") or {}) if last_pt.is_file() else {}
    if not tc:
        raise ConfigError(f"{run}: no last.pt with the train config")
    epochs = _epochs(run)
    best = best_epoch(epochs)
    last = epochs[-1]
    warm = (run / "init_from.txt").read_text().strip() if (run / "init_from.txt").is_file() else None
    w("## Data")
    w(f"Dataset manifest `{manifest_path}` (contract `{manifest.get('contract_hash', '?')}`), cut by `build-dataset` with the "
      "service's own frame builder and tensorizer, split by scenario id:\n")
    w("| split | samples | scenarios |\n| --- | ---: | ---: |")
    for s in ("train", "val", "test"):
        if s in splits:
            sc = splits[s].get("scenarios")
            w(f"| {s} | {splits[s]['samples']:,} | {sc if sc is None else format(sc, ',')} |")
    per = splits.get("train", {}).get("per_scene", {})
    if per:
        w("\nTraining samples per scene type (the labeller's, per frame): "
          + ", ".join(f"{k} {v:,}" for k, v in sorted(per.items(), key=lambda kv: -kv[1])) + ".")
    w("No real (AV2) data in training; the five real scenarios are evaluation only.\n")

    w("## Training")
    steps_per_pass = max(1, -(-splits["train"]["samples"] // max(1, tc.get("batch_size", 32))))
    w(f"`{command}` (config `{config_file}`: {tc.get('epochs')} epochs of "
      f"{tc.get('max_steps_per_epoch') or steps_per_pass} steps × {tc.get('batch_size')} samples, AdamW lr {tc.get('lr')}, "
      f"{tc.get('warmup_steps')} warm-up steps then cosine, weight decay {tc.get('weight_decay')}, gradient clip "
      f"{tc.get('grad_clip')}, seed {tc.get('seed')}, {tc.get('num_threads')} threads)"
      + (f", warm-started from `{warm}`{_stage(Path(warm).parent)}" if warm else "")
      + f". {last['step']} steps in {training_seconds(epochs) / 60:.1f} min on the 2-core machine "
      f"({last['step'] * tc.get('batch_size', 32) / max(training_seconds(epochs), 1e-9):.1f} samples/s including validation, shared with the other jobs of the session). "
      f"`best.pt` is the epoch with the lowest validation FDE: **epoch {best['epoch']} ({best['step']} steps, "
      f"{best['step'] * tc.get('batch_size', 32) / splits['train']['samples']:.1f} passes over the training split)**.\n")
    w("| epoch | steps | " + " | ".join(f"train {t}" for t in TERMS) + " | val ADE (m) | val FDE (m) | minADE (m) | minFDE (m) | miss@2 m | router acc | pred ADE (m) |")
    w("| ---: | ---: | " + " | ".join("---:" for _ in TERMS) + " | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for e in epochs:
        v = e["val"]
        ep = f"**{e['epoch']}**" if e is best else str(e["epoch"])
        vals = [f"{e['train_loss'].get(t, float('nan')):.2f}" for t in TERMS]
        cols = [f"{v.get(k, float('nan')):.2f}" for k in ("ade_m", "fde_m", "min_ade_m", "min_fde_m")]
        w(f"| {ep} | {e['step']} | " + " | ".join(vals) + " | " + " | ".join(cols)
          + f" | {v.get('miss_rate_2m', float('nan')):.3f} | {v.get('router_accuracy', float('nan')):.3f} | {v.get('prediction_ade_m', float('nan')):.2f} |")
    w(f"\n(validation on the first {best['val'].get('samples', '?')} validation samples; ADE/FDE of the most probable mode, minADE/minFDE of the best of the {num_anchors})\n")

    return "\n".join(out) + "\n"


def card(
    run: Path | None,
    onnx_path: Path,
    manifest_path: Path | None,
    config_file: str,
    command: str | None,
    closed_loop: dict[str, Path],
    checkpoint: Path | None = None,
    refresh: Path | None = None,
) -> str:
    """The card's text. From a run folder (``run``, ``manifest_path``, ``command``), or, with
    ``refresh`` (an existing card of the same weights) and ``checkpoint`` (those weights and the
    config they are exported with), the network and closed-loop sections anew and the data and
    training sections kept as they are: a re-export with other decoding options, no retraining."""
    contract = load_contract()
    if refresh is not None:
        if checkpoint is None:
            raise ConfigError("--refresh needs --checkpoint (the released weights, emoe-full.pt)")
        model, cfg = load_checkpoint(checkpoint, None, contract)
        kept = _kept_sections(refresh)
    else:
        if run is None or manifest_path is None or command is None:
            raise ConfigError("a card is written from --run, --manifest and --command (or from --refresh CARD --checkpoint PT)")
        model, cfg, _ = load_run(run, contract)
        kept = _run_sections(run, manifest_path, command, config_file, cfg.model.num_anchors)
    m = cfg.model
    n = params(model)
    flops = count_flops(onnx_path)["flops"]
    meta = {p.key: p.value for p in onnx.load(str(onnx_path), load_external_data=False).metadata_props}
    version = meta.get("emoe.model_version", "?")
    results = {name: json.loads(Path(p).read_text(encoding="utf-8")) for name, p in closed_loop.items()}

    head = (
        f"a degree-{m.trajectory_basis_degree} Bezier curve per mode (the control polygon's second differences "
        "regressed, leaving with the ego's current velocity and heading; speed and heading are the curve's own)"
        if m.trajectory_basis_degree
        else "one regressed value per future step and channel (the paper's MLP head)"
    )
    if getattr(m, "reference_decode", False):
        head += (", regressed in the Frenet frame of the route reference line (progress along it, offset beside it, "
                 "heading change) and mapped back to the ego frame (`reference_decode`, `emoe/reference.py`)")
    exported = json.loads(meta.get("emoe.config", "{}")).get("model", {})
    if exported.get("speed_envelope"):
        head += (f"; every mode held inside the speed envelope along the line (`speed_envelope`, no weights): at most "
                 f"sqrt({exported.get('envelope_lat_accel_mps2')} m/s² / |curvature|) in curves, reached braking at "
                 f"{exported.get('envelope_decel_mps2')} m/s², never backwards, standing "
                 f"{exported.get('route_end_margin_m')} m before the route's end; the path is the network's, re-timed, "
                 "and the mode scores are those of the modes as regressed")
    if exported.get("speed_limit_factor"):
        head += (f"; never faster than {exported['speed_limit_factor']:g} x the speed limit of the route lane the ego is on "
                 f"(the route polyline with a known limit nearest the ego, within {exported.get('speed_limit_lane_m', 8.0):g} m; "
                 "`speed_limit_factor`, no weights)")
    if exported.get("yield_to_agents"):
        head += (f"; every mode stands short of the first other road user it would meet on its path (`yield_to_agents`, no "
                 f"weights: the agents and static objects now at constant velocity up to {exported.get('yield_horizon_s')} s, "
                 f"a gap of {exported.get('yield_gap_m')} m + {exported.get('yield_headway_s')} s x the ego's speed, braked into "
                 f"at {exported.get('yield_decel_mps2')} m/s²"
                 + (f"; only where the router chose {', '.join(exported['yield_scenes'])}" if exported.get("yield_scenes") else "")
                 + ")")
    if exported.get("lateral_limit_m"):
        lim = ", ".join(f"{k} {v:g} m" for k, v in sorted(exported["lateral_limit_m"].items()))
        ret = exported.get("lateral_return_mps") or 0.0
        own = (f"or the ego's own offset now when larger, shrinking back at {ret:g} m/s over the horizon (`lateral_return_mps`)"
               if ret else "or the ego's own offset now when larger")
        head += (f"; every mode held within a bound beside the line in the scene the router chose (`lateral_limit_m`, "
                 f"no weights: {lim}; {own}), running parallel to the line where held")
    if exported.get("start_floor_below_mps"):
        head += (f"; for an ego slower than {exported['start_floor_below_mps']:g} m/s every mode that goes starts at once: "
                 f"at least as far along as a start at {exported.get('start_floor_accel_mps2', 1.0):g} m/s² from rest, up to "
                 "its own 8-s progress (`start_floor_below_mps`, no weights)")
    if exported.get("cruise_floor_accel_mps2"):
        head += (f"; every mode never slower along the line than a drive from the ego's speed now rising at "
                 f"{exported['cruise_floor_accel_mps2']:g} m/s² to {exported.get('cruise_floor_speed_factor', 1.0):g} x the route "
                 "lane's speed limit (the speed now held where none is known), where that drive meets no other road user within "
                 f"{exported.get('cruise_floor_clear_s', 8.0):g} s (the agents turning at their turn rate now, "
                 f"{exported.get('cruise_floor_margin_m', 0.3):g} m beside the path, a headway of "
                 f"{exported.get('cruise_floor_headway_s', 0.5):g} s; `cruise_floor_accel_mps2`, no weights); the envelope and the "
                 "yield stops apply after it")
    out: list[str] = []
    w = out.append
    w(f"# Model card: `{version}` ({onnx_path.name})\n")
    w("The pipeline's default model (`config/planner.toml` → `models/build/emoe.onnx`, installed from here by "
      "`scripts/setup.sh`). EMoE-Planner, full variant (scene router, 7 experts, scene-specific anchor queries, "
      "interaction-oriented loss and prediction), trained on this project's generated world on the 2-core CPU. "
      "This card is written by `python -m emoe.model_card` (`scripts/results.sh main`) from the files below.\n")
    if "generated" in results:
        o = _overall(results["generated"])
        if "emoe_top1" in o and "pdm_closed" in o:
            a, b = o["emoe_top1"]["score"], o["pdm_closed"]["score"]
            verdict = "at or above" if a >= b else "below"
            w(f"**Closed loop without post-processing it scores {a:.2f} CLS-NR on the generated test set, {verdict} "
              f"PDM-Closed-style's {b:.2f}** (all figures below and in `docs/results/tables.md`).\n")
    w("| file | what |\n| --- | --- |")
    w(f"| `{onnx_path.name}` | the ONNX export, metadata `emoe.{{contract_hash,model_version,config,scene_names,anchors}}`; "
      f"contract `{meta.get('emoe.contract_hash', '?')}` |")
    w("| `emoe-full.pt` | its weights and config (`{\"state_dict\", \"config\"}`): `setup.sh` re-exports from them when the contract hash changes |")
    w("| `training-metrics.jsonl` | one line per epoch: mean train losses, validation metrics, elapsed time |")
    w("| `anchors.json`, `anchors.svg` | the K_A = 24 anchors per scene type (k-means of training ground-truth endpoints, section III-D) |\n")

    w("## Network")
    w(f"`{config_file}`: D = {m.d_model}, {m.num_heads} heads, {m.encoder_layers} encoder and {m.decoder_layers} decoder layers, "
      f"expert hidden {m.expert_hidden}, FFN hidden {m.ffn_hidden}, {m.fourier_bands} Fourier bands, {m.mixer_blocks} MLP-Mixer "
      f"block(s), dropout {m.dropout}, SDE state dropout {m.state_dropout} on the contract's ego dropout channels, heads in units "
      f"of {m.output_scale:g} m. Trajectory head: {head}. Every other size is the contract's: T_H = {m.history_steps}, "
      f"T_F = {m.future_steps}, N_A = {m.num_agents}, N_S = {m.num_static}, N_M = {m.num_polylines} polylines of "
      f"{m.polyline_points} points, K_A = {m.num_anchors} modes, {m.num_scenes} scenes. {n['total'] / 1e6:.2f} M parameters "
      f"({n['active'] / 1e6:.2f} M active per inference), {flops / 1e9:.3f} GFLOPs per inference (counted on the ONNX graph).\n")
    w(kept)

    if results:
        w("## Closed loop (CLS-NR, nuPlan rules, non-reactive agents)")
        w("| planner | " + " | ".join(f"{k} ({max((row['count'] for row in _overall(r).values()), default='?')} scenarios)" for k, r in results.items()) + " |")
        w("| --- | " + " | ".join("---:" for _ in results) + " |")
        planners: list[str] = []
        for r in results.values():
            planners += [p for p in _overall(r) if p not in planners]
        for p in planners:
            w(f"| {p} | " + " | ".join(f"{_overall(r)[p]['score']:.2f}" if p in _overall(r) else "-" for r in results.values()) + " |")
        w("\n`emoe_top1` is the most probable mode unchecked (the paper's \"without post-processing\"), `emoe` the basic "
          "safety post-processor, `emoe_pp` the scoring post-processor. Per scene type and metric: "
          + ", ".join(f"`{Path(p).with_suffix('.md').as_posix().removeprefix('../')}`" for p in closed_loop.values()) + ".")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m emoe.model_card", description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", help="the emoe.train run folder (best.pt, metrics.jsonl)")
    ap.add_argument("--onnx", required=True, help="the released ONNX export of RUN/best.pt")
    ap.add_argument("--manifest", help="the training dataset's manifest.json (with --run)")
    ap.add_argument("--config-file", required=True, help="the config file the run was trained with (named in the card)")
    ap.add_argument("--command", help="the command that trained it (named in the card; with --run)")
    ap.add_argument("--refresh", metavar="CARD", help="instead of --run: keep this card's data and training sections (the same weights, "
                    "re-exported with other decoding options) and write the rest anew from --checkpoint and --onnx")
    ap.add_argument("--checkpoint", metavar="PT", help="with --refresh: the released weights and config (emoe-full.pt)")
    ap.add_argument("--closed-loop", action="append", default=[], metavar="NAME=JSON", help="eval-planners results (repeatable)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    try:
        loops = {}
        for item in args.closed_loop:
            name, sep, path = item.partition("=")
            if not sep or not Path(path).is_file():
                raise ConfigError(f"--closed-loop wants NAME=JSON of an existing file, got {item!r}")
            loops[name] = Path(path)
        opt = lambda v: Path(v) if v else None  # noqa: E731
        text = card(opt(args.run), Path(args.onnx), opt(args.manifest), args.config_file, args.command, loops,
                    checkpoint=opt(args.checkpoint), refresh=opt(args.refresh))
    except (ConfigError, OSError, KeyError, json.JSONDecodeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    Path(args.out).write_text(text, encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
