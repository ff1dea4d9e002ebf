"""Open-loop evaluation of trained checkpoints on a dataset split (paper Table V's ADE/FDE).

    python -m emoe.evaluate --data DATASET --split test --out results.json RUN_DIR [RUN_DIR ...]

Each RUN_DIR is an ``emoe.train`` output folder; its ``best.pt`` (or ``last.pt``) is evaluated
with the same metrics as training's validation (most probable mode: ADE/FDE, miss rate at 2 m;
router accuracy per scene; prediction ADE/FDE) plus the run's training time and steps from
``metrics.jsonl``. The JSON maps each run's folder name to its metrics.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import torch

from .config import Config, ConfigError
from .contract import load_contract
from .dataset import DatasetError, ShardDataset
from .model import build_model
from .train import evaluate


def load_run(run: Path, contract) -> tuple[torch.nn.Module, Config, Path]:
    """The model of an emoe.train run folder (its best.pt, else last.pt), or of a checkpoint
    file given directly."""
    if run.is_file():
        path = run
    else:
        for name in ("best.pt", "last.pt"):
            path = run / name
            if path.is_file():
                break
        else:
            raise ConfigError(f"{run}: no best.pt or last.pt (is it an emoe.train run folder?)")
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt or "config" not in ckpt:
        raise ConfigError(f"{path}: not an emoe.train checkpoint (needs 'state_dict' and 'config')")
    cfg = Config.from_dict(ckpt["config"], str(path)).resolved(contract)
    model = build_model(cfg.model, seed=0, contract=contract)
    model.load_state_dict(ckpt["state_dict"])
    model.eval()
    return model, cfg, path


def load_metrics(run: Path) -> list[dict[str, Any]]:
    """The run's ``metrics.jsonl``, one dict per epoch (empty when there is none yet)."""
    path = run / "metrics.jsonl"
    lines = path.read_text(encoding="utf-8").splitlines() if path.is_file() else []
    return [json.loads(x) for x in lines if x.strip()]


def best_epoch(epochs: list[dict[str, Any]]) -> dict[str, Any]:
    """The epoch ``best.pt`` holds: the lowest validation FDE (emoe.train keeps it)."""
    return min(epochs, key=lambda e: e["val"].get("fde_m", float("inf")))


def training_seconds(epochs: list[dict[str, Any]]) -> float:
    """Wall time of a run over all its processes: ``elapsed_s`` counts from each process's
    start, so a resumed run's clock restarts; each restart adds its own span."""
    total = prev = 0.0
    for e in epochs:
        t = float(e.get("elapsed_s", 0.0))
        total += t - prev if t >= prev else t
        prev = t
    return total


def run_history(run: Path) -> dict[str, Any]:
    epochs = load_metrics(run)
    if not epochs:
        return {}
    last = epochs[-1]
    best = best_epoch(epochs)
    return {
        "epochs": last["epoch"],
        "steps": last["step"],
        "checkpoint_epoch": best["epoch"],
        "checkpoint_steps": best["step"],
        "train_elapsed_s": training_seconds(epochs),
        "val_fde_by_epoch": [e["val"].get("fde_m") for e in epochs],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m emoe.evaluate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="dataset folder (manifest.json + shards)")
    ap.add_argument("--split", default="test", choices=("train", "val", "test"))
    ap.add_argument("--out", required=True, help="JSON file to write")
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("runs", nargs="+", help="emoe.train run folders")
    args = ap.parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    contract = load_contract()
    try:
        ds = ShardDataset(args.data, args.split, contract)
        if len(ds) == 0:
            raise DatasetError(f"{args.data}: the {args.split} split is empty")
        results: dict[str, Any] = {"data": str(args.data), "split": args.split, "samples": len(ds), "runs": {}}
        for run in map(Path, args.runs):
            model, cfg, path = load_run(run, contract)
            metrics = evaluate(model, ds, args.batch_size, torch.device("cpu"))
            results["runs"][run.name] = {"checkpoint": str(path), "variant": cfg.model.variant(), **run_history(run), **metrics}
            print(f"{run.name}: ADE {metrics['ade_m']:.3f} m FDE {metrics['fde_m']:.3f} m miss@2m {metrics['miss_rate_2m']:.3f} router {metrics['router_accuracy']:.3f}", flush=True)
    except (ConfigError, DatasetError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    Path(args.out).write_text(json.dumps(results, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
