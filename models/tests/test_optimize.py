"""Deployment variants (emoe.optimize): a batch of one that computes what its source computes,
INT8 only where it was asked for, metadata that says what runs, and refusals that name the
reason."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest

from emoe.config import Config, small_model_config
from emoe.export import export_model
from emoe.model import OUTPUT_NAMES, build_model
from emoe.optimize import ENCODER_PREFIXES, OptimizeError, build, main as optimize_main, session
from emoe.sample import random_inputs

from test_train import write_dataset

QUANTISED_OPS = {"MatMulInteger", "DynamicQuantizeMatMul", "DynamicQuantizeLinear", "MatMulIntegerToFloat"}


@pytest.fixture(scope="module")
def small_model(tmp_path_factory) -> Path:
    cfg = Config(model=small_model_config())
    out = tmp_path_factory.mktemp("opt") / "small.onnx"
    export_model(build_model(cfg.model, seed=3), out, cfg, seed=3)
    return out


def _meta(path: Path) -> dict[str, str]:
    return {p.key: p.value for p in onnx.load(str(path)).metadata_props}


def test_a_batch_of_one_computes_what_its_source_computes(small_model, tmp_path):
    out = tmp_path / "b1.onnx"
    report = build(small_model, out)
    proto = onnx.load(str(out))
    for vi in list(proto.graph.input) + list(proto.graph.output):
        assert vi.type.tensor_type.shape.dim[0].dim_value == 1, vi.name
    assert not {n.op_type for n in proto.graph.node} & QUANTISED_OPS
    src, got = _meta(small_model), _meta(out)
    assert got["emoe.contract_hash"] == src["emoe.contract_hash"]
    assert got["emoe.model_version"] == src["emoe.model_version"] + "-b1"
    assert got["emoe.anchors"] == src["emoe.anchors"]
    opt = json.loads(got["emoe.optimization"])
    assert opt["steps"] == ["batch=1", "ort-extended"]
    assert len(opt["source_sha256"]) == 64
    assert report["nodes"]["out"] < report["nodes"]["source"]
    a, b = session(small_model), session(out)
    x = random_inputs(batch=1, seed=11)
    for name, w, g in zip(OUTPUT_NAMES, a.run(list(OUTPUT_NAMES), x), b.run(list(OUTPUT_NAMES), x)):
        assert np.abs(w - g).max() <= 1e-4, name


def test_int8_of_the_encoders_leaves_the_decoder_in_float(small_model, tmp_path):
    out = tmp_path / "q8e.onnx"
    build(small_model, out, scope="encoders")
    proto = onnx.load(str(out))
    quantised = [n.name for n in proto.graph.node if n.op_type in QUANTISED_OPS - {"DynamicQuantizeLinear"}]
    assert quantised, "no quantised MatMul in the encoders"
    assert all(n.startswith(ENCODER_PREFIXES) for n in quantised), quantised
    floats = [n.name for n in proto.graph.node if n.op_type in ("MatMul", "FusedMatMul", "Gemm")]
    assert any(n.startswith("/model/planner") for n in floats)
    assert _meta(out)["emoe.model_version"].endswith("-q8e")
    outs = session(out).run(list(OUTPUT_NAMES), random_inputs(batch=1, seed=2))
    assert all(np.isfinite(o).all() for o in outs)


def test_int8_everywhere_quantises_the_planner_too(small_model, tmp_path):
    out = tmp_path / "q8.onnx"
    build(small_model, out, scope="all")
    proto = onnx.load(str(out))
    quantised = [n.name for n in proto.graph.node if n.op_type in QUANTISED_OPS - {"DynamicQuantizeLinear"}]
    assert any(n.startswith("/model/planner") for n in quantised), quantised


def test_a_model_of_another_contract_is_refused(small_model, tmp_path):
    proto = onnx.load(str(small_model))
    for p in proto.metadata_props:
        if p.key == "emoe.contract_hash":
            p.value = "0123456789abcdef"
    bad = tmp_path / "other.onnx"
    onnx.save(proto, str(bad))
    with pytest.raises(OptimizeError, match="contract_hash"):
        build(bad, tmp_path / "out.onnx")
    assert not (tmp_path / "out.onnx").exists()


def test_the_open_loop_check_refuses_a_variant_that_drifts(small_model, tmp_path):
    data = tmp_path / "ds"
    data.mkdir()
    write_dataset(data, n_train=4, n_val=6)
    out = tmp_path / "q8.onnx"
    report = build(small_model, tmp_path / "b1.onnx", data=data, samples=6)
    assert report["open_loop"]["out"]["top1_agreement"] == 1.0
    assert report["open_loop"]["samples"] == 6
    # no INT8 variant can rise by less than -100 %: the guard must refuse it and write nothing
    with pytest.raises(OptimizeError, match="not written"):
        build(small_model, out, scope="all", data=data, samples=6, max_ade_increase=-1.0)
    assert not out.exists()
    report = build(small_model, out, scope="all", data=data, samples=6, max_ade_increase=-1.0, force=True)
    assert out.exists() and report["open_loop_check"].startswith("top-1 ADE rises")


def test_the_command_line_reports_a_bad_argument(small_model, tmp_path, capsys):
    assert optimize_main(["build", "--model", str(tmp_path / "missing.onnx"), "--out", str(tmp_path / "o.onnx")]) == 2
    assert "not a readable ONNX model" in capsys.readouterr().err
    assert optimize_main(["bench", "--name", "x", "--out-dir", str(tmp_path), "no-label.onnx"]) == 2
    assert "LABEL=PATH" in capsys.readouterr().err
