"""The training entry point and the shard reader on a small dataset written in the builder's
format (docs/interfaces.md): shapes checked, contract enforced, checkpoints resume, anchors from
k-means, validation metrics computed."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import save_file

from emoe.config import small_model_config
from emoe.contract import load_contract
from emoe.dataset import DatasetError, ShardDataset, kmeans_anchors
from emoe.sample import random_inputs
from emoe.train import main as train_main

torch.set_num_threads(1)


def write_dataset(root: Path, n_train: int = 12, n_val: int = 6, contract_hash: str | None = None) -> None:
    """A small dataset in the builder's format (the dataset crate: names, dtypes, manifest)."""
    c = load_contract()
    h = contract_hash or c.contract_hash
    t_f, n_a = c.cap("T_F"), c.cap("N_A")
    rng = np.random.default_rng(0)
    splits = {}
    for split, n in (("train", n_train), ("val", n_val)):
        tensors = random_inputs(batch=n, seed=len(split))
        t = np.arange(1, t_f + 1, dtype=np.float32) * 0.1
        speed = rng.uniform(2, 12, size=(n, 1)).astype(np.float32)
        fut = np.zeros((n, t_f, 4), dtype=np.float32)
        fut[..., 0] = speed * t
        fut[..., 3] = speed
        steps = np.zeros((n, n_a, 4), dtype=np.int32)
        kind = np.zeros((n, n_a), dtype=np.uint8)
        steps[:, 0] = [10, 30, 12, 28]
        kind[:, 0] = 2
        steps[:, 1] = [25, 40, 20, 35]
        kind[:, 1] = 1
        tensors.update(
            ego_future=fut,
            ego_future_mask=np.ones((n, t_f), dtype=np.uint8),
            agent_futures=rng.normal(size=(n, n_a, t_f, 4)).astype(np.float32),
            agent_futures_mask=np.repeat(tensors["agents_mask"][:, :, -1:], t_f, axis=2),
            scene_label=(np.arange(n) % c.cap("N_SCENE")).astype(np.int64),
            interaction_steps=steps,
            interaction_kind=kind,
        )
        name = f"{split}-00000.safetensors"
        save_file(tensors, str(root / name), metadata={"contract_hash": h})
        splits[split] = {"samples": n, "shards": [{"file": name, "samples": n}]}
    (root / "manifest.json").write_text(json.dumps({"contract_hash": h, "splits": splits}))


def small_config(tmp: Path) -> Path:
    cfg = {"model": dataclasses.asdict(small_model_config())}
    # the contract-sized fields stay None: the contract fills them
    path = tmp / "cfg.json"
    path.write_text(json.dumps(cfg))
    return path


def test_reader_checks_contract_and_shapes(tmp_path: Path) -> None:
    write_dataset(tmp_path)
    ds = ShardDataset(tmp_path, "train")
    assert len(ds) == 12
    inputs, targets = ds.batch(np.array([0, 3]))
    assert inputs["agents"].shape == (2, 48, 20, 11) and inputs["agents_mask"].dtype == torch.uint8
    assert targets["gt_ego_future"].shape == (2, 80, 4)
    assert targets["gt_agent_future"].shape == (2, 48, 80, 3)
    # the sample's interval is the union of the interacting agents' intervals
    assert targets["interaction_interval"].tolist() == [[10, 40], [10, 40]]
    assert targets["interaction_labels"][0, :3].tolist() == [2, 1, 0]
    other = tmp_path / "other"
    other.mkdir()
    write_dataset(other, contract_hash="0000000000000000")
    with pytest.raises(DatasetError, match="contract"):
        ShardDataset(other, "train")


def test_kmeans_anchors_per_scene(tmp_path: Path) -> None:
    write_dataset(tmp_path, n_train=40)
    ds = ShardDataset(tmp_path, "train")
    g = kmeans_anchors(ds)
    assert g.shape == (7, 24, 2) and np.isfinite(g).all()
    # straight-ahead futures: every anchor of a populated scene lies near the x axis, ahead
    assert (g[0, :, 0] > 0).all()


def test_smoke_training_checkpoints_and_resumes(tmp_path: Path) -> None:
    data = tmp_path / "data"
    data.mkdir()
    write_dataset(data)
    out = tmp_path / "run"
    cfg = small_config(tmp_path)
    args = ["--data", str(data), "--out", str(out), "--config", str(cfg), "--preset", "smoke"]
    assert train_main(args) == 0
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 2
    m = json.loads(lines[-1])
    assert m["epoch"] == 2 and m["val"]["samples"] == 6
    assert set(m["val"]["router_accuracy_per_scene"]) == set(load_contract().scenes)
    assert np.isfinite(m["train_loss"]["total"])
    assert (out / "last.pt").is_file() and (out / "best.pt").is_file() and (out / "anchors.svg").is_file()
    # resume: a finished run has nothing left to do, and the epoch count stays
    assert train_main(args + ["--resume"]) == 0
    assert len((out / "metrics.jsonl").read_text().splitlines()) == 2
    # the checkpoint exports through the export path's loader
    from emoe.export import load_checkpoint

    model, _ = load_checkpoint(out / "best.pt", None, load_contract())
    anchors = json.loads((out / "anchors.json").read_text())["anchors"]
    assert np.allclose(model.anchors.numpy(), np.array(anchors), atol=1e-3)


def test_curve_head_trains_and_its_card_is_written_from_the_run(tmp_path: Path) -> None:
    from emoe.export import main as export_main
    from emoe.model_card import main as card_main

    data = tmp_path / "data"
    data.mkdir()
    write_dataset(data)
    cfg_path = tmp_path / "curve.json"
    cfg_path.write_text(json.dumps({"model": dataclasses.asdict(small_model_config(trajectory_basis_degree=9))}))
    run = tmp_path / "run"
    assert train_main(["--data", str(data), "--out", str(run), "--config", str(cfg_path), "--preset", "smoke"]) == 0
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert all(np.isfinite(r["train_loss"]["total"]) for r in rows)
    onnx_path = tmp_path / "m.onnx"
    assert export_main(["--checkpoint", str(run / "best.pt"), "--out", str(onnx_path)]) == 0
    card = tmp_path / "CARD.md"
    assert card_main(["--run", str(run), "--onnx", str(onnx_path), "--manifest", str(data / "manifest.json"),
                      "--config-file", "curve.json", "--command", "train it", "--out", str(card)]) == 0
    text = card.read_text()
    import onnx

    version = {p.key: p.value for p in onnx.load(str(onnx_path)).metadata_props}["emoe.model_version"]
    assert f"`{version}`" in text and "degree-9 Bezier" in text
    best = min(rows, key=lambda r: r["val"]["fde_m"])
    assert f"| **{best['epoch']}** | {best['step']} |" in text
    assert sum(1 for line in text.splitlines() if line.startswith("| ") and line.split("|")[1].strip().strip("*").isdigit()) == len(rows)
    # a warm start into a config whose score head also reads the trajectories: --init-partial
    # takes every tensor that fits and names the fresh ones; without it the run is refused
    cfg2 = tmp_path / "curve-score.json"
    cfg2.write_text(json.dumps({"model": dataclasses.asdict(small_model_config(trajectory_basis_degree=9, score_trajectory_features=True))}))
    base = ["--data", str(data), "--config", str(cfg2), "--preset", "smoke", "--init-from", str(run / "best.pt")]
    assert train_main(base + ["--out", str(tmp_path / "refused")]) == 2
    assert train_main(base + ["--out", str(tmp_path / "warm"), "--init-partial"]) == 0
    fresh = (tmp_path / "warm" / "init_fresh.txt").read_text().split()
    assert fresh == ["planner.score_head.0.weight"]
    assert (tmp_path / "warm" / "anchors.json").is_file()
    # a run folder without metrics is a clear error, not a card
    (run / "metrics.jsonl").unlink()
    assert card_main(["--run", str(run), "--onnx", str(onnx_path), "--manifest", str(data / "manifest.json"),
                      "--config-file", "x", "--command", "y", "--out", str(tmp_path / "no.md")]) == 2
    assert not (tmp_path / "no.md").exists()


def test_bad_dataset_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert train_main(["--data", str(tmp_path / "missing"), "--out", str(tmp_path / "o"), "--preset", "smoke"]) == 2
    assert "manifest.json not found" in capsys.readouterr().err


REPO = Path(__file__).resolve().parents[2]
# cargo's build folder: CARGO_TARGET_DIR where it is set (a shared build cache), else the repo's
BUILDER = Path(os.environ.get("CARGO_TARGET_DIR") or REPO / "target") / "release" / "build-dataset"
REAL = REPO.parent / "shared" / "data" / "real"


def test_reads_shards_the_rust_builder_wrote(tmp_path: Path) -> None:
    import subprocess

    if not BUILDER.is_file() or not REAL.is_dir():
        pytest.fail(f"needs {BUILDER} (run scripts/setup.sh: it builds the release binaries) and ../shared/data/real")

    real = sorted(REAL.glob("argoverse2-sensor__*.json"))[0]
    subprocess.run([str(BUILDER), "--out", str(tmp_path), "--force-split", "train", "--stride", "20", str(real)], check=True, capture_output=True)
    ds = ShardDataset(tmp_path, "train")
    assert len(ds) > 0
    inputs, targets = ds.batch(np.arange(len(ds)))
    # the builder's ego future is in the sample's ego frame: it starts near the origin
    first = targets["gt_ego_future"][:, 0, :2].norm(dim=-1)
    assert (first < 3.0).all()
    assert set(targets["scene_label"].tolist()) <= set(range(7))
    iv = targets["interaction_interval"]
    assert ((iv[:, 0] <= iv[:, 1]) & (iv[:, 1] <= 80)).all()


def test_memory_mapped_batches_equal_the_stored_rows_across_shards(tmp_path: Path) -> None:
    """Large tensors stay memory-mapped and are gathered per batch: every row of a batch
    drawn across two shards equals the row as stored."""
    from safetensors.numpy import load_file

    write_dataset(tmp_path, n_train=10)
    # a second train shard: the same file under another name, listed twice in the manifest
    import shutil

    shutil.copy(tmp_path / "train-00000.safetensors", tmp_path / "train-00001.safetensors")
    m = json.loads((tmp_path / "manifest.json").read_text())
    m["splits"]["train"]["shards"].append({"file": "train-00001.safetensors", "samples": 10})
    (tmp_path / "manifest.json").write_text(json.dumps(m))
    ds = ShardDataset(tmp_path, "train")
    assert len(ds) == 20
    assert {"map_points", "agents", "agent_futures"} <= ds._big
    stored = load_file(str(tmp_path / "train-00000.safetensors"))
    idx = np.array([13, 2, 19, 7])
    inputs, targets = ds.batch(idx)
    for j, i in enumerate(idx):
        r = i % 10
        assert np.array_equal(inputs["map_points"][j].numpy(), stored["map_points"][r])
        assert np.array_equal(targets["gt_agent_future"][j].numpy(), stored["agent_futures"][r][..., :3])
        assert np.array_equal(targets["gt_ego_future"][j].numpy(), stored["ego_future"][r])
    assert ds.sample_kind.shape == (20,) and (ds.sample_kind == 0).all()


def test_diagnose_reports_the_mode_gap_and_closed_loop_counters(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from emoe.diagnose import main as diagnose_main

    data = tmp_path / "data"
    data.mkdir()
    write_dataset(data)
    out = tmp_path / "run"
    assert train_main(["--data", str(data), "--out", str(out), "--config", str(small_config(tmp_path)), "--preset", "smoke"]) == 0
    cl = tmp_path / "cl.json"
    rep = {"score": 0.5, "drivable_area_compliance": 1.0, "no_at_fault_collisions": 0.0}
    cl.write_text(json.dumps({
        "records": [{"planner": "emoe_top1", "scene_type": "straight", "report": rep}],
        "learned": [{"planner": "emoe", "post_processor": "basic", "steps": 10, "candidate_steps": 7, "reasons": "kinematic_limit: 3"}],
    }))
    report = tmp_path / "diag.json"
    assert diagnose_main([str(out), "--data", str(data), "--split", "val", "--closed-loop", str(cl), "--out", str(report), "--threads", "1"]) == 0
    r = json.loads(report.read_text())
    ol = r["open_loop"]
    assert ol["samples"] == 6
    assert 0.0 <= ol["score_head_agrees_with_assigned_mode"] <= 1.0
    a = ol["by_kind"]["all"]
    assert a["min_ade_m"] <= a["ade_top1_m"] + 1e-6
    assert r["closed_loop"][0]["per_scene"]["emoe_top1"]["straight"] == {"n": 1, "score": 50.0, "dac": 100.0, "nc": 0.0}
    assert abs(r["closed_loop"][0]["learned"]["emoe"]["candidate_step_rate"] - 0.7) < 1e-9
    assert "70.0 % of steps" in capsys.readouterr().out
    # the input ablations: every sample counted (no speed floor), "as is" is the model's own
    # choice, and masking what a sample does not have changes nothing
    from emoe.diagnose import INPUT_ABLATIONS, input_ablations
    from emoe.evaluate import load_run
    contract = load_contract()
    model, _, _ = load_run(out, contract)
    ds = ShardDataset(data, "val", contract)
    ab = input_ablations(model, ds, 0, min_speed_mps=-1.0)
    assert ab["samples"] == ab["of"] == len(ds)
    assert set(ab["rows"]) == set(INPUT_ABLATIONS)
    inputs, _ = ds.batch(np.arange(len(ds)))
    with torch.no_grad():
        o = model(**inputs)
    tr = o["trajectories"][..., :2]
    v = (tr[:, :, 30] - tr[:, :, 29]).norm(dim=-1) / contract.dt_s
    own = float(v.gather(1, o["probabilities"].argmax(-1, keepdim=True)).mean())
    assert abs(ab["rows"]["as is"]["chosen_mps"] - own) < 1e-5
    if not (inputs["static_mask"] > 0).any():
        assert ab["rows"]["no static objects"] == ab["rows"]["as is"]
    assert diagnose_main([str(out / "last.pt"), "--data", str(data), "--split", "val", "--input-ablations", "--threads", "1"]) == 0
    assert "route lanes only, no agents, no static objects" in capsys.readouterr().out
    # nothing to diagnose is a clear error
    assert diagnose_main([]) == 2


def test_staged_training_stops_resumes_and_reads_several_folders(tmp_path: Path) -> None:
    """The closed-loop recipe's stages: stop after an epoch, resume on the main set plus a
    second folder (a DAgger round's states), read as one."""
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    write_dataset(a, n_train=12)
    write_dataset(b, n_train=5)
    both = ShardDataset([a, b], "train")
    assert len(both) == 17
    out = tmp_path / "run"
    cfg = small_config(tmp_path)
    base = ["--out", str(out), "--config", str(cfg), "--preset", "smoke"]
    assert train_main(["--data", str(a), *base, "--stop-after-epoch", "1"]) == 0
    assert len((out / "metrics.jsonl").read_text().splitlines()) == 1
    assert train_main(["--data", str(a), str(b), *base, "--resume"]) == 0
    lines = (out / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [1, 2]


def test_standing_starts_are_found_and_drawn_more_often(tmp_path: Path) -> None:
    """The standing-start weighting (train.standing_start_repeat): the samples whose ego stands
    at the first future step and has gone on 3 s later are found, and an epoch draws them
    `repeat` times; a repeat below 1 is refused."""
    from emoe.config import ConfigError
    from emoe.train import TrainConfig, epoch_pool, standing_starts

    write_dataset(tmp_path, n_train=10)
    ds = ShardDataset(tmp_path, "train")
    # samples 2 and 5 stand and go (0 -> 3 m/s), sample 7 stands and stays
    fut = ds.data["gt_ego_future"]
    t = np.arange(1, fut.shape[1] + 1, dtype=np.float32) * 0.1
    for i in (2, 5):
        fut[i, :, 3] = np.minimum(3.0, 1.0 * t)
        fut[i, :, 3][0] = 0.1
        fut[i, :, 0] = np.cumsum(fut[i, :, 3]) * 0.1
    fut[7, :, 0] = 0.0
    fut[7, :, 3] = 0.0
    found = standing_starts(ds, 0.5, 2.0)
    assert found.tolist() == [2, 5]
    pool = epoch_pool(len(ds), found, 4)
    counts = np.bincount(pool, minlength=len(ds))
    assert counts[2] == counts[5] == 4 and counts[7] == 1 and len(pool) == 10 + 2 * 3
    assert len(epoch_pool(len(ds), found, 1)) == 10
    with pytest.raises(ConfigError, match="standing_start_repeat"):
        TrainConfig(standing_start_repeat=0).validate()
