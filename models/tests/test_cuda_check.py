"""The CUDA provider check: on a machine or wheel without CUDA it falls back to the CPU and says
so; where the provider is there, it runs on it. Either way its outputs and the report are there."""

import json
from pathlib import Path

import onnxruntime as ort

from emoe.config import Config, small_model_config
from emoe.contract import load_contract
from emoe.cuda_check import GPU_PROVIDERS, check, main, markdown
from emoe.export import export_model
from emoe.model import build_model


def _small(tmp_path: Path) -> Path:
    cfg = Config(model=small_model_config()).resolved(load_contract())
    out = tmp_path / "small.onnx"
    export_model(build_model(cfg.model, seed=3), out, cfg, seed=3)
    return out


def test_each_gpu_provider_runs_where_listed_and_falls_back_to_the_cpu_where_not(tmp_path):
    model = _small(tmp_path)
    r = check({"small": model}, runs=3, warmup=1)
    listed = ort.get_available_providers()
    e = r["models"]["small"]
    for p in GPU_PROVIDERS:
        v = e["providers"][p]
        assert v["listed"] == (p in listed)
        # not listed: the session runs on the CPU, and gives the CPU's outputs exactly
        assert v["fell_back_to_cpu"] == (v["runs_on"] == "CPUExecutionProvider")
        if not v["listed"]:
            assert v["fell_back_to_cpu"] and v["max_abs_vs_cpu"] == 0.0
        else:
            assert v["max_abs_vs_cpu"] < 1e-2
    assert {"cpu, 1 thread(s)", "cpu, 2 thread(s)"} <= set(e["latency_ms"])
    assert all(s["p50_ms"] > 0 for s in e["latency_ms"].values())
    assert "| small |" in markdown(r)


def test_the_command_writes_its_report_and_refuses_a_missing_model(tmp_path, capsys):
    model = _small(tmp_path)
    out = tmp_path / "out"
    assert main(["--out", str(out), "--models", f"small={model}", "--runs", "3", "--warmup", "1"]) == 0
    r = json.loads((out / "cuda-check.json").read_text())
    assert set(r["models"]) == {"small"}
    assert (out / "cuda-check.md").read_text().startswith("# CUDA execution provider check")
    assert main(["--out", str(out), "--models", f"x={tmp_path / 'none.onnx'}"]) == 2
    assert "LABEL=PATH of an existing file" in capsys.readouterr().err
