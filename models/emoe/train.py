"""Training of the EMoE-Planner (paper section IV-A: AdamW, lr 1e-3) on the dataset builder's
shards, with checkpoints and resume, seeds, a progress line showing every loss term, and
validation each epoch (ADE/FDE of the chosen mode, miss rate at 2 m, router accuracy per scene
type with a confusion matrix, prediction ADE/FDE).

Runs on a CPU as it is, on one GPU (``--device cuda``), and on several through DDP::

    python -m emoe.train --data DATASET --out runs/emoe --preset cpu
    torchrun --nproc_per_node 4 -m emoe.train --data DATASET --out runs/emoe --device cuda

Before the first epoch the anchor buffer G is filled by the per-scene k-means of the training
split's ground-truth endpoints (section III-D); ``anchors.json`` and ``anchors.svg`` are written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .config import VARIANTS, Config, ConfigError, LossConfig
from .contract import load_contract
from .dataset import DatasetError, ShardDataset, anchors_svg, kmeans_anchors
from .losses import compute_losses, drivable_area_loss

OFF_LANE_M = 0.3  # nuPlan's drivable-area tolerance
from .model import EMoEPlanner, build_model


@dataclass
class TrainConfig:
    epochs: int = 20
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    grad_clip: float = 5.0
    seed: int = 0
    num_threads: int = 2
    max_steps_per_epoch: int = 0  # 0: the whole split each epoch
    max_val_samples: int = 0  # 0: the whole validation split
    log_every: int = 10
    # Standing starts (the ego below standing_speed_mps at its first future step, the expert
    # more than standing_moves_m on 3 s later) drawn this many times each per epoch (1: as
    # often as any sample). Fine-tunes on crowded scenes learnt to stay standing (session 18,
    # docs/results/map-density.md); this weights the samples that say when to go.
    standing_start_repeat: int = 1
    standing_speed_mps: float = 0.5
    standing_moves_m: float = 2.0

    def validate(self) -> "TrainConfig":
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
                raise ConfigError(f"train config {f.name} must be a number >= 0, got {v!r}")
        if self.batch_size < 1 or self.epochs < 1 or self.lr <= 0:
            raise ConfigError("train config needs batch_size >= 1, epochs >= 1, lr > 0")
        if self.standing_start_repeat < 1 or self.standing_start_repeat != int(self.standing_start_repeat):
            raise ConfigError(f"train config standing_start_repeat must be a whole number >= 1, got {self.standing_start_repeat!r}")
        return self


def standing_starts(ds: ShardDataset, speed_mps: float, moves_m: float) -> np.ndarray:
    """Indices of the samples that start standing and go: the ego's future speed at its first
    step below ``speed_mps`` and its position 3 s on (both valid) more than ``moves_m`` from
    the start."""
    fut, mask = ds.data["gt_ego_future"], ds.data["gt_ego_future_mask"]
    if len(fut) == 0:
        return np.zeros(0, np.int64)
    k = min(29, fut.shape[1] - 1)
    ok = (mask[:, 0] > 0) & (mask[:, k] > 0)
    slow = fut[:, 0, 3] < speed_mps
    goes = np.hypot(fut[:, k, 0], fut[:, k, 1]) > moves_m
    return np.nonzero(ok & slow & goes)[0].astype(np.int64)


def epoch_pool(n: int, standing: np.ndarray, repeat: int) -> np.ndarray:
    """The sample indices one epoch draws from: every sample once, the standing starts
    ``repeat`` times."""
    pool = np.arange(n, dtype=np.int64)
    if repeat > 1 and len(standing):
        pool = np.concatenate([pool, np.repeat(standing, repeat - 1)])
    return pool


PRESETS: dict[str, dict[str, Any]] = {
    # The 2-core CPU with models/configs/cpu.json (D = 64, 2 + 2 layers, 0.88 M parameters):
    # 3 x 300 steps of 32 = 28,800 samples, about 2.9 passes over the 10k-sample training set.
    # Measured on the quiet machine: 34 samples/s at 2 threads (about 20 min alone), 20 samples/s
    # at 1 thread; the four Table V variants side by side at 1 thread each took the time in
    # models/MODEL_CARD.md. The paper-size network (D = 128) trains at 8 samples/s at 2 threads.
    "cpu": {"epochs": 3, "batch_size": 32, "max_steps_per_epoch": 300, "max_val_samples": 640, "warmup_steps": 100, "num_threads": 1},
    # CI / tests: seconds
    "smoke": {"epochs": 2, "batch_size": 4, "max_steps_per_epoch": 3, "max_val_samples": 16, "warmup_steps": 1, "log_every": 1},
    # a GPU: the whole data each epoch
    "gpu": {"epochs": 30, "batch_size": 64, "max_steps_per_epoch": 0, "max_val_samples": 0},
}


def load_config(path: str | None, preset: str | None) -> tuple[Config, TrainConfig]:
    raw: dict[str, Any] = {}
    if path:
        p = Path(path)
        try:
            raw = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError as e:
            raise ConfigError(f"config file {p} not found") from e
        except json.JSONDecodeError as e:
            raise ConfigError(f"config file {p} is not valid JSON: {e}") from e
        if not isinstance(raw, dict):
            raise ConfigError(f"{p}: top level must be an object")
    train_raw = dict(PRESETS[preset]) if preset else {}
    if preset and preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; one of {sorted(PRESETS)}")
    train_raw.update(raw.pop("train", {}) or {})
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = set(train_raw) - names
    if unknown:
        raise ConfigError(f"train config: unknown keys {sorted(unknown)}; known: {sorted(names)}")
    return Config.from_dict(raw, path or "config"), TrainConfig(**train_raw).validate()


def lr_at(step: int, total: int, tc: TrainConfig) -> float:
    """Linear warm-up, then cosine decay to 1 % of the peak."""
    if step < tc.warmup_steps:
        return tc.lr * (step + 1) / max(1, tc.warmup_steps)
    frac = (step - tc.warmup_steps) / max(1, total - tc.warmup_steps)
    return tc.lr * (0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * min(1.0, frac))))


@torch.no_grad()
def evaluate(model: EMoEPlanner, ds: ShardDataset, batch_size: int, device: torch.device, limit: int = 0) -> dict[str, Any]:
    """Open-loop validation of the most probable mode (the plan without post-processing) and of
    the router and the predictions."""
    model.eval()
    c = ds.contract
    n = len(ds) if not limit else min(limit, len(ds))
    n_scene = c.cap("N_SCENE")
    conf = np.zeros((n_scene, n_scene), dtype=np.int64)
    ade_sum = fde_sum = miss = min_ade_sum = min_fde_sum = 0.0
    count = 0
    p_ade_sum = p_fde_sum = 0.0
    p_steps = p_agents = 0
    # how often a plan leaves the lanes (a box corner > OFF_LANE_M outside within the first 4 s,
    # L_da's geometry with its defaults), for the top-1 plan, any of the K modes, and the ground
    # truth itself (what the lane-union approximation charges a plan that stays on the road)
    da_cfg = LossConfig()
    ix, ic, isn = c.channel("model_traj", "x"), c.channel("model_traj", "cos_h"), c.channel("model_traj", "sin_h")
    off_top = off_modes = off_gt = 0.0
    for start in range(0, n, batch_size):
        idx = np.arange(start, min(n, start + batch_size))
        inputs, targets = ds.batch(idx, device)
        out = model(**inputs)
        traj = out["trajectories"][..., :2]
        best = out["probabilities"].argmax(-1)
        plan = traj[torch.arange(len(idx), device=device), best]
        gt = targets["gt_ego_future"][..., :2]
        m = targets["gt_ego_future_mask"].bool()
        err = (plan - gt).norm(dim=-1)
        valid = m.any(-1)
        ade = (err * m).sum(-1) / m.sum(-1).clamp(min=1)
        last = m.shape[1] - 1 - torch.flip(m, dims=[1]).float().argmax(-1)
        fde = err[torch.arange(len(idx), device=device), last]
        # best of the K modes (minADE / minFDE): how good the modes are, apart from choosing one
        err_k = (traj - gt.unsqueeze(1)).norm(dim=-1)  # [B, K, T]
        mk = m.unsqueeze(1).to(err_k.dtype)
        min_ade_sum += float(((err_k * mk).sum(-1) / mk.sum(-1).clamp(min=1)).amin(-1)[valid].sum())
        min_fde_sum += float(err_k.gather(-1, last[:, None, None].expand(-1, err_k.shape[1], 1)).squeeze(-1).amin(-1)[valid].sum())
        ade_sum += float(ade[valid].sum())
        fde_sum += float(fde[valid].sum())
        miss += float((fde[valid] > 2.0).sum())
        count += int(valid.sum())
        pred = out["predictions"][..., :2]
        pm = targets["gt_agent_future_mask"].bool()
        perr = (pred - targets["gt_agent_future"][..., :2]).norm(dim=-1)
        p_ade_sum += float((perr * pm).sum())
        p_steps += int(pm.sum())
        has = pm.any(-1)
        plast = pm.shape[-1] - 1 - torch.flip(pm, dims=[-1]).float().argmax(-1)
        pf = perr.gather(-1, plast.unsqueeze(-1)).squeeze(-1)
        p_fde_sum += float(pf[has].sum())
        p_agents += int(has.sum())
        full = out["trajectories"]
        _, outside = drivable_area_loss(full[..., ix : ix + 2], full[..., ic], full[..., isn], inputs, da_cfg, c)
        off = (outside.amax(dim=(-1, -2)) > OFF_LANE_M)  # [B, K]
        off_top += float(off[torch.arange(len(idx), device=device), best][valid].sum())
        off_modes += float(off.float().mean(-1)[valid].sum())
        gh = targets["gt_ego_future"][..., c.channel("traj", "heading")]
        _, gt_out = drivable_area_loss(gt[:, None], gh.cos()[:, None], gh.sin()[:, None], inputs, da_cfg, c)
        off_gt += float((gt_out.amax(dim=(-1, -2))[:, 0] > OFF_LANE_M)[valid].sum())
        routed = out["scene_probabilities"].argmax(-1)
        for t, p in zip(targets["scene_label"].tolist(), routed.tolist()):
            conf[t, p] += 1
    per_scene = {c.scenes[s]: (float(conf[s, s] / conf[s].sum()) if conf[s].sum() else None) for s in range(n_scene)}
    model.train()
    return {
        "samples": count,
        "ade_m": ade_sum / max(1, count),
        "fde_m": fde_sum / max(1, count),
        "miss_rate_2m": miss / max(1, count),
        "min_ade_m": min_ade_sum / max(1, count),
        "min_fde_m": min_fde_sum / max(1, count),
        "router_accuracy": float(np.trace(conf) / max(1, conf.sum())),
        "router_accuracy_per_scene": per_scene,
        "router_confusion": conf.tolist(),
        "off_lane_top1": off_top / max(1, count),
        "off_lane_modes": off_modes / max(1, count),
        "off_lane_ground_truth": off_gt / max(1, count),
        "prediction_ade_m": p_ade_sum / max(1, p_steps),
        "prediction_fde_m": p_fde_sum / max(1, p_agents),
    }


def _progress(epoch: int, step: int, steps: int, losses: dict[str, float], lr: float, rate: float) -> str:
    width = 20
    done = int(width * step / max(1, steps))
    bar = "#" * done + "-" * (width - done)
    terms = " ".join(f"{k}={v:.3f}" for k, v in losses.items())
    return f"epoch {epoch} [{bar}] {step}/{steps} {terms} lr={lr:.2e} {rate:.1f} samples/s"


def _write_anchors(out_dir: Path, anchors: np.ndarray, contract, train_ds: ShardDataset) -> None:
    """The run's G (``[N_SCENE, K_A, 2]``) as ``anchors.json`` (with the training counts) and a plot."""
    (out_dir / "anchors.json").write_text(json.dumps({"scenes": contract.scenes, "anchors": anchors.round(3).tolist(), "train_counts": train_ds.scene_counts()}))
    anchors_svg(anchors, contract.scenes, out_dir / "anchors.svg")


def train(args: argparse.Namespace) -> dict[str, Any]:
    cfg, tc = load_config(args.config, args.preset)
    if getattr(args, "variant", None):
        cfg = dataclasses.replace(cfg, model=cfg.model.with_variant(args.variant))
    contract = load_contract()
    cfg = cfg.resolved(contract)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = torch.device(args.device if args.device != "cuda" else f"cuda:{local_rank}")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda given but no CUDA device is available")
    if world > 1:
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    torch.set_num_threads(max(1, tc.num_threads))
    torch.manual_seed(tc.seed + rank)
    rng = np.random.default_rng(tc.seed + rank)

    train_ds = ShardDataset(args.data, "train", contract)
    val_ds = ShardDataset(args.data, "val", contract)
    if len(train_ds) == 0:
        raise DatasetError(f"{args.data}: the train split is empty")
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)

    model = build_model(cfg.model, seed=tc.seed, contract=contract).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    state = {"epoch": 0, "step": 0, "best_fde": float("inf")}
    last = out_dir / "last.pt"
    if args.resume and last.is_file():
        ckpt = torch.load(last, map_location=device, weights_only=False)
        if ckpt.get("config") != cfg.to_dict():
            raise ConfigError(f"{last} was trained with another config; start a new --out or drop --resume")
        model.load_state_dict(ckpt["state_dict"])
        opt.load_state_dict(ckpt["optimizer"])
        state = ckpt["state"]
        rng = np.random.default_rng(ckpt.get("rng_seed", tc.seed) + state["epoch"])
        print(f"resumed from {last} at epoch {state['epoch']}, step {state['step']}", flush=True)
    elif getattr(args, "init_from", None):
        # warm start: another run's weights (anchors included), a fresh optimizer and schedule
        init = torch.load(args.init_from, map_location=device, weights_only=False)
        fresh: list[str] = []
        if init.get("config") == cfg.to_dict():
            model.load_state_dict(init["state_dict"])
        elif getattr(args, "init_partial", False):
            # another config: take every tensor whose name and shape match, keep the rest fresh
            own = model.state_dict()
            take = {k: v for k, v in init["state_dict"].items() if k in own and own[k].shape == v.shape}
            fresh = sorted(k for k in own if k not in take)
            if not take:
                raise ConfigError(f"{args.init_from}: no tensor fits this model; nothing to start from")
            model.load_state_dict(take, strict=False)
            print(f"--init-partial: {len(take)} tensors from {args.init_from}, {len(fresh)} fresh: {', '.join(fresh)}", flush=True)
        else:
            raise ConfigError(
                f"{args.init_from} was trained with another config; --init-from needs the same model and loss config "
                "(--init-partial takes the tensors that fit)"
            )
        print(f"initialised from {args.init_from}", flush=True)
        if rank == 0:
            (out_dir / "init_from.txt").write_text(str(Path(args.init_from).resolve()) + "\n")
            if fresh:
                (out_dir / "init_fresh.txt").write_text("\n".join(fresh) + "\n")
            if init.get("config", {}).get("model", {}).get("reference_decode", False) != cfg.model.reference_decode:
                # the other run's G is in the other frame (ego vs reference line): fit it anew
                model.set_anchors(torch.from_numpy(kmeans_anchors(train_ds, seed=tc.seed, frenet=cfg.model.reference_decode)))
                print("anchors refitted: the initial run decodes in another frame", flush=True)
            _write_anchors(out_dir, model.anchors.detach().cpu().numpy(), contract, train_ds)
    else:
        anchors = kmeans_anchors(train_ds, seed=tc.seed, frenet=cfg.model.reference_decode)
        model.set_anchors(torch.from_numpy(anchors))
        if rank == 0:
            _write_anchors(out_dir, anchors, contract, train_ds)

    net: torch.nn.Module = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[local_rank] if device.type == "cuda" else None)

    standing = standing_starts(train_ds, tc.standing_speed_mps, tc.standing_moves_m) if tc.standing_start_repeat > 1 else np.zeros(0, np.int64)
    pool = epoch_pool(len(train_ds), standing, tc.standing_start_repeat)
    if rank == 0 and tc.standing_start_repeat > 1:
        print(f"standing starts: {len(standing)} of {len(train_ds)} samples, each drawn {tc.standing_start_repeat} times an epoch", flush=True)
    # an epoch is one pass over the pool (the standing starts counted as often as drawn)
    steps_per_epoch = math.ceil(len(pool) / (tc.batch_size * world))
    if tc.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, tc.max_steps_per_epoch)
    total_steps = steps_per_epoch * tc.epochs
    metrics_path = out_dir / "metrics.jsonl"
    t_start = time.monotonic()
    result: dict[str, Any] = {}
    for epoch in range(state["epoch"], tc.epochs):
        order = rng.permutation(pool)[rank::world]
        model.train()
        sums: dict[str, float] = {}
        t0 = time.monotonic()
        for i in range(steps_per_epoch):
            idx = order[(i * tc.batch_size) % max(1, len(order)) :][: tc.batch_size]
            if len(idx) == 0:
                break
            inputs, targets = train_ds.batch(np.sort(idx), device)
            lr = lr_at(state["step"], total_steps, tc)
            for g in opt.param_groups:
                g["lr"] = lr
            out = net(**inputs, scene_label=targets["scene_label"])
            losses = compute_losses(out, inputs, targets, cfg.loss, use_interaction=cfg.model.use_interaction, contract=contract)
            opt.zero_grad(set_to_none=True)
            losses["total"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
            opt.step()
            state["step"] += 1
            vals = {k: float(v.detach()) for k, v in losses.items() if v.ndim == 0}
            for k, v in vals.items():
                sums[k] = sums.get(k, 0.0) + v
            if rank == 0 and ((i + 1) % tc.log_every == 0 or i + 1 == steps_per_epoch):
                rate = (i + 1) * tc.batch_size * world / max(1e-9, time.monotonic() - t0)
                end = "\n" if (i + 1 == steps_per_epoch or not sys.stdout.isatty()) else "\r"
                print(_progress(epoch, i + 1, steps_per_epoch, vals, lr, rate), end=end, flush=True)
        state["epoch"] = epoch + 1
        if rank == 0:
            val = evaluate(model, val_ds, tc.batch_size, device, tc.max_val_samples) if len(val_ds) else {}
            train_means = {k: v / max(1, steps_per_epoch) for k, v in sums.items()}
            result = {"epoch": epoch + 1, "step": state["step"], "train_loss": train_means, "val": val, "elapsed_s": time.monotonic() - t_start}
            with metrics_path.open("a", encoding="utf-8") as f:
                f.write(json.dumps(result) + "\n")
            print(f"epoch {epoch + 1}: val ADE {val.get('ade_m', float('nan')):.3f} m FDE {val.get('fde_m', float('nan')):.3f} m miss@2m {val.get('miss_rate_2m', float('nan')):.3f} router acc {val.get('router_accuracy', float('nan')):.3f}", flush=True)
            ckpt = {"state_dict": model.state_dict(), "config": cfg.to_dict(), "optimizer": opt.state_dict(), "state": state, "rng_seed": tc.seed, "train_config": dataclasses.asdict(tc)}
            tmp = out_dir / "last.pt.tmp"
            torch.save(ckpt, tmp)
            os.replace(tmp, last)
            fde = val.get("fde_m", float("inf"))
            if fde <= state["best_fde"]:
                state["best_fde"] = fde
                torch.save({"state_dict": model.state_dict(), "config": cfg.to_dict()}, out_dir / "best.pt")
        stop = getattr(args, "stop_after_epoch", 0)
        if stop and state["epoch"] >= stop and state["epoch"] < tc.epochs:
            # a staged recipe: the run continues later with --resume (on more data, say)
            print(f"stopping after epoch {state['epoch']} of {tc.epochs} (--stop-after-epoch)", flush=True)
            break
    if world > 1:
        torch.distributed.destroy_process_group()
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m emoe.train", description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, nargs="+", help="dataset folder(s) (manifest.json + shards), read as one")
    ap.add_argument("--out", required=True, help="run folder: checkpoints, metrics.jsonl, anchors")
    ap.add_argument("--config", help="JSON with optional 'model', 'loss' and 'train' objects")
    ap.add_argument("--preset", choices=sorted(PRESETS), help="training budget preset")
    ap.add_argument("--variant", choices=VARIANTS, help="train this ablation of the config's model (paper Table V)")
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    ap.add_argument("--stop-after-epoch", type=int, default=0, help="stop once this many epochs are done (continue later with --resume)")
    ap.add_argument("--init-from", help="start from this checkpoint's weights (same config) with a fresh optimizer and schedule")
    ap.add_argument("--init-partial", action="store_true", help="with --init-from: the checkpoint may have another config; take the tensors whose name and shape fit")
    args = ap.parse_args(argv)
    try:
        result = train(args)
    except (ConfigError, DatasetError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(result.get("val", {}), indent=None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
