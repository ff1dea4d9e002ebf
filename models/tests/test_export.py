"""ONNX export: the contract's interface, metadata, and parity with onnxruntime (<= 1e-4)."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

import emoe

from emoe.config import VARIANTS, Config, ModelConfig
from emoe.export import MAX_VERSION_BYTES, export_model, main as export_main
from emoe.model import OUTPUT_NAMES, build_model
from emoe.sample import as_torch, random_inputs

ORT_DTYPE = {"float32": "tensor(float)", "uint8": "tensor(uint8)"}


def _session(path):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def _parity(model, sess, batch, seed):
    x = random_inputs(batch=batch, seed=seed)
    got = sess.run(list(OUTPUT_NAMES), x)
    with torch.no_grad():
        want = model.eval()(**as_torch(x))
    errs = {}
    for g, n in zip(got, OUTPUT_NAMES):
        assert g.shape == tuple(want[n].shape), n
        errs[n] = float(np.max(np.abs(g - want[n].numpy())))
    return errs


@pytest.fixture(scope="module")
def exported(tmp_path_factory, small_cfg):
    """Each ablation variant at the small width, and the paper config (full variant)."""
    d = tmp_path_factory.mktemp("onnx")
    out = {}
    for v in VARIANTS:
        cfg = Config(model=small_cfg.model.with_variant(v), loss=small_cfg.loss).resolved()
        model = build_model(cfg.model, seed=11)
        out[v] = (model, export_model(model, d / f"{v}.onnx", cfg, seed=11))
    cfg = Config().resolved()
    model = build_model(cfg.model, seed=0)
    out["paper"] = (model, export_model(model, d / "paper.onnx", cfg, seed=0))
    cfg = Config(model=dataclasses.replace(small_cfg.model, trajectory_basis_degree=9, score_trajectory_features=True), loss=small_cfg.loss).resolved()
    model = build_model(cfg.model, seed=12)
    out["curve"] = (model, export_model(model, d / "curve.onnx", cfg, seed=12))
    return out


@pytest.mark.parametrize("name", list(VARIANTS) + ["paper", "curve"])
def test_parity_with_onnxruntime(exported, name):
    model, info = exported[name]
    sess = _session(info["path"])
    for batch, seed in ((1, 21), (3, 22)):
        errs = _parity(model, sess, batch, seed)
        assert max(errs.values()) <= 1e-4, errs


@pytest.mark.parametrize("name", list(VARIANTS) + ["paper", "curve"])
def test_interface_and_metadata(exported, name, contract):
    model, info = exported[name]
    proto = onnx.load(info["path"])
    assert max(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx")) >= 17
    assert proto.ir_version <= 10
    sess = _session(info["path"])
    ins = sess.get_inputs()
    assert [i.name for i in ins] == [s.name for s in contract.model_inputs]
    for i, s in zip(ins, contract.model_inputs):
        assert i.type == ORT_DTYPE[s.dtype], i.name
        assert isinstance(i.shape[0], str) and list(i.shape[1:]) == list(s.shape), i.name
    assert [o.name for o in sess.get_outputs()] == [s.name for s in contract.model_outputs]
    meta = sess.get_modelmeta().custom_metadata_map
    on_disk = json.loads((Path(emoe.__file__).parent / "contract.json").read_text())
    assert meta["emoe.contract_hash"] == on_disk["contract_hash"] == contract.contract_hash
    assert len(meta["emoe.model_version"].encode()) <= MAX_VERSION_BYTES
    assert json.loads(meta["emoe.scene_names"]) == contract.scenes
    anchors = np.array(json.loads(meta["emoe.anchors"]))
    assert anchors.shape == (7, 24, 2)
    assert np.allclose(anchors, model.anchors.numpy(), atol=1e-5)
    cfg = json.loads(meta["emoe.config"])
    assert cfg["model"]["num_agents"] == contract.cap("N_A")
    assert Config.from_dict(cfg).model.variant() == (name if name not in ("paper", "curve") else "full")
    assert cfg["model"]["trajectory_basis_degree"] == (9 if name == "curve" else 0)


def test_model_versions_are_distinct(exported):
    versions = [info["metadata"]["emoe.model_version"] for _, info in exported.values()]
    assert len(set(versions)) == len(versions)


def test_experts_are_gathered_not_mixed(exported):
    """The stacked expert weights [7, ...] feed only Gather nodes: one expert per inference."""
    for name in ("full", "no_emoe"):
        proto = onnx.load(exported[name][1]["path"])
        stacked = {i.name for i in proto.graph.initializer if "ffn.w" in i.name and len(i.dims) == 3 and i.dims[0] == 7}
        if name == "no_emoe":
            assert not stacked
            continue
        assert len(stacked) == 2 * ModelConfig(**{}).decoder_layers
        consumers = {n: [] for n in stacked}
        for node in proto.graph.node:
            for i in node.input:
                if i in consumers:
                    consumers[i].append(node.op_type)
        assert all(ops == ["Gather"] for ops in consumers.values()), consumers


def test_cli_seeds_give_distinct_valid_models(tmp_path, small_cfg, contract):
    cfg_file = tmp_path / "small.json"
    cfg_file.write_text(json.dumps({"model": {k: v for k, v in Config(model=small_cfg.model).to_dict()["model"].items()}}))
    a, b = tmp_path / "a.onnx", tmp_path / "b.onnx"
    assert export_main(["--out", str(a), "--seed", "1", "--config", str(cfg_file)]) == 0
    assert export_main(["--out", str(b), "--seed", "2", "--config", str(cfg_file)]) == 0
    ma, mb = (_session(p).get_modelmeta().custom_metadata_map for p in (a, b))
    assert ma["emoe.model_version"] != mb["emoe.model_version"]
    assert ma["emoe.contract_hash"] == mb["emoe.contract_hash"] == contract.contract_hash
    x = random_inputs(batch=1, seed=0)
    ya, yb = _session(a).run(["trajectories"], x)[0], _session(b).run(["trajectories"], x)[0]
    assert np.abs(ya - yb).max() > 1e-3


def test_cli_checkpoint_roundtrip(tmp_path, small_cfg, capsys):
    cfg = Config(model=small_cfg.model.with_variant("no_emoe"), loss=small_cfg.loss)
    model = build_model(cfg.model, seed=5)
    model.set_anchors(torch.randn(7, 24, 2) * 10)
    ckpt = tmp_path / "m.pt"
    torch.save({"state_dict": model.state_dict(), "config": cfg.to_dict()}, ckpt)
    out = tmp_path / "m.onnx"
    assert export_main(["--out", str(out), "--checkpoint", str(ckpt)]) == 0
    sess = _session(out)
    meta = sess.get_modelmeta().custom_metadata_map
    assert "-ckpt-" in meta["emoe.model_version"] and "no_emoe" in meta["emoe.model_version"]
    assert np.allclose(np.array(json.loads(meta["emoe.anchors"])), model.anchors.numpy(), atol=1e-5)
    assert max(_parity(model, sess, 2, 3).values()) <= 1e-4
    # the same checkpoint forced into another variant does not fit: a clear error, no file
    bad = tmp_path / "bad.onnx"
    assert export_main(["--out", str(bad), "--checkpoint", str(ckpt), "--variant", "full"]) == 2
    assert "does not fit the config" in capsys.readouterr().err
    assert not bad.exists()
    assert export_main(["--out", str(bad), "--checkpoint", str(tmp_path / "none.pt")]) == 2
    assert "not found" in capsys.readouterr().err


def test_graph_has_no_control_flow(exported):
    for name in exported:
        proto = onnx.load(exported[name][1]["path"])
        assert not [n.name for n in proto.graph.node if n.op_type in ("If", "Loop", "Scan")], name


def test_cli_save_checkpoint_keeps_the_decoding_options(tmp_path, small_cfg):
    # a release is written as ONNX plus weights; exporting those weights alone must give the
    # same model, decoding options (here the speed envelope and a lateral bound) included
    mcfg = dataclasses.replace(small_cfg.model, trajectory_basis_degree=9, reference_decode=True)
    cfg = Config(model=mcfg, loss=small_cfg.loss)
    model = build_model(cfg.resolved().model, seed=6)
    ckpt, saved = tmp_path / "trained.pt", tmp_path / "release.pt"
    torch.save({"state_dict": model.state_dict(), "config": cfg.to_dict()}, ckpt)
    first, again = tmp_path / "first.onnx", tmp_path / "again.onnx"
    assert export_main(["--out", str(first), "--checkpoint", str(ckpt), "--speed-envelope",
                        "--lateral-limit", "u_turn=1.5", "--save-checkpoint", str(saved)]) == 0
    stored = torch.load(saved, map_location="cpu", weights_only=True)["config"]["model"]
    assert stored["speed_envelope"] is True and stored["lateral_limit_m"] == {"u_turn": 1.5}
    assert export_main(["--out", str(again), "--checkpoint", str(saved)]) == 0
    ma, mb = (_session(p).get_modelmeta().custom_metadata_map for p in (first, again))
    assert ma["emoe.model_version"] == mb["emoe.model_version"]
    assert ma["emoe.config"] == mb["emoe.config"]
    x = random_inputs(batch=1, seed=2)
    ya, yb = _session(first).run(["trajectories"], x)[0], _session(again).run(["trajectories"], x)[0]
    assert np.abs(ya - yb).max() <= 1e-6


def test_model_card_refresh_keeps_data_and_training(tmp_path, small_cfg, capsys):
    # a re-export of released weights (the run folder gone): the network section and the
    # version are written anew, the data and training sections kept word for word
    from emoe.model_card import main as card_main

    cfg = Config(model=small_cfg.model, loss=small_cfg.loss)
    model = build_model(cfg.resolved().model, seed=8)
    ckpt, onnx_path = tmp_path / "full.pt", tmp_path / "m.onnx"
    torch.save({"state_dict": model.state_dict(), "config": cfg.to_dict()}, ckpt)
    assert export_main(["--out", str(onnx_path), "--checkpoint", str(ckpt)]) == 0
    old = tmp_path / "OLD.md"
    kept = "## Data\nthe manifest's table\n\n## Training\nthe run's epochs\n"
    old.write_text("# Model card: `old-version`\n\n## Network\nold words\n\n" + kept + "\n## Closed loop\nold figures\n")
    new = tmp_path / "NEW.md"
    assert card_main(["--refresh", str(old), "--checkpoint", str(ckpt), "--onnx", str(onnx_path),
                      "--config-file", "small.json", "--out", str(new)]) == 0
    text = new.read_text()
    version = _session(onnx_path).get_modelmeta().custom_metadata_map["emoe.model_version"]
    assert f"`{version}`" in text and "old-version" not in text and "old words" not in text
    assert kept in text and "old figures" not in text
    # neither a run nor a card to refresh: a clear error
    assert card_main(["--onnx", str(onnx_path), "--config-file", "small.json", "--out", str(new)]) == 2
    assert "--refresh" in capsys.readouterr().err
