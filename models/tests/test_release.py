"""The committed trained model (models/release/): its ONNX file and its weights agree, its model
card names it, and the copy the pipeline runs (models/build/emoe.onnx, installed by
scripts/setup.sh) carries this checkout's contract hash."""

import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from emoe.contract import load_contract
from emoe.export import load_checkpoint
from emoe.model import OUTPUT_NAMES
from emoe.sample import as_torch, random_inputs

ROOT = Path(__file__).resolve().parents[2]
RELEASE = ROOT / "models" / "release"


def _meta(path: Path) -> dict[str, str]:
    return {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}


def test_release_onnx_and_weights_agree():
    contract = load_contract()
    model, cfg = load_checkpoint(RELEASE / "emoe-full.pt", None, contract)
    assert cfg.model.variant() == "full"
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(RELEASE / "emoe.onnx"), opts, providers=["CPUExecutionProvider"])
    x = random_inputs(batch=2, seed=3)
    got = dict(zip(OUTPUT_NAMES, sess.run(list(OUTPUT_NAMES), x)))
    with torch.no_grad():
        want = model.eval()(**as_torch(x))
    for name in OUTPUT_NAMES:
        assert np.all(np.isfinite(got[name])), name
        assert float(np.max(np.abs(got[name] - want[name].numpy()))) <= 1e-4, name
    meta = _meta(RELEASE / "emoe.onnx")
    assert json.loads(meta["emoe.config"])["model"]["d_model"] == cfg.model.d_model
    card = (RELEASE / "MODEL_CARD.md").read_text(encoding="utf-8")
    assert meta["emoe.model_version"] in card, "the model card names another model version"


def test_installed_default_model_has_this_contract():
    installed = ROOT / "models" / "build" / "emoe.onnx"
    if not installed.is_file():
        pytest.fail("models/build/emoe.onnx is missing: run scripts/setup.sh (it installs the default model)")
    assert _meta(installed)["emoe.contract_hash"] == load_contract().contract_hash, "run scripts/setup.sh: it re-exports the default model"
