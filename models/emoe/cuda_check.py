"""The CUDA execution provider check for a GPU machine (issue 14), and its CPU fallback.

    python -m emoe.cuda_check --out DIR [--models default=PATH paper=PATH ...] [--runs 200]

For each model: ONNX Runtime with ``CUDAExecutionProvider`` first and the CPU behind it (the
inference stage's ``provider = "cuda"``), against the CPU alone at 1 and 2 threads, batch 1:
- which provider each session really runs on (``get_providers()[0]``). A machine without CUDA,
  or a wheel without the provider, falls back to the CPU and the report says so: that is the
  fallback check;
- the largest absolute output difference, CUDA against the CPU;
- p50/p99/mean latency, measured interleaved (``efficiency.latencies``).

TensorRT (``TensorrtExecutionProvider``) is measured the same way where the wheel lists it.
Writes ``cuda-check.json`` and ``cuda-check.md`` to ``--out``. Without ``--models`` it measures
the installed default (``models/build/emoe.onnx``) and a paper-size export (D = 128, 4 + 4
layers, untrained: latency does not depend on the weights), exported into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from .efficiency import _session, latencies
from .model import OUTPUT_NAMES
from .sample import random_inputs

ROOT = Path(__file__).resolve().parents[2]
GPU_PROVIDERS = ("CUDAExecutionProvider", "TensorrtExecutionProvider")


def _gpu_session(provider: str):
    def make(path: str | Path, threads: int) -> ort.InferenceSession:
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        return ort.InferenceSession(str(path), opts, providers=[provider, "CPUExecutionProvider"])
    return make


def check(models: dict[str, Path], runs: int, warmup: int) -> dict[str, Any]:
    available = ort.get_available_providers()
    result: dict[str, Any] = {
        "onnxruntime": ort.__version__,
        "device": ort.get_device(),
        "available_providers": available,
        "machine": platform.platform(),
        "models": {},
    }
    x = random_inputs(batch=1, seed=0)
    names = list(OUTPUT_NAMES)
    for label, path in models.items():
        entry: dict[str, Any] = {"path": str(path), "providers": {}}
        cpu_out = _session(path, 1).run(names, x)
        timed: dict[str, Any] = {}
        for provider in GPU_PROVIDERS:
            with warnings.catch_warnings():
                # a provider the wheel does not list: the report says so (the fallback check)
                warnings.simplefilter("ignore", UserWarning)
                sess = _gpu_session(provider)(path, 1)
            runs_on = sess.get_providers()[0]
            out = sess.run(names, x)
            diff = max(float(np.max(np.abs(a - b))) for a, b in zip(out, cpu_out))
            entry["providers"][provider] = {
                "listed": provider in available,
                "runs_on": runs_on,
                "fell_back_to_cpu": runs_on == "CPUExecutionProvider",
                "max_abs_vs_cpu": diff,
            }
            if runs_on == provider:
                timed[provider] = _gpu_session(provider)
        lat = latencies({"cpu": path}, [1, 2], runs, warmup)
        entry["latency_ms"] = {f"cpu, {t} thread(s)": v for (_, t), v in lat.items()}
        for provider, make in timed.items():
            g = latencies({provider: path}, [1], runs, warmup, session_of=make)
            entry["latency_ms"][provider] = next(iter(g.values()))
        result["models"][label] = entry
    return result


def markdown(r: dict[str, Any]) -> str:
    lines = ["# CUDA execution provider check", "",
             f"ONNX Runtime {r['onnxruntime']} ({r['device']}), providers listed: {', '.join(r['available_providers'])}; {r['machine']}.", ""]
    lines += ["| model | provider asked | listed | runs on | max abs vs CPU |", "| --- | --- | --- | --- | ---: |"]
    for label, e in r["models"].items():
        for p, v in e["providers"].items():
            lines.append(f"| {label} | {p} | {'yes' if v['listed'] else 'no'} | {v['runs_on']}{' (fallback)' if v['fell_back_to_cpu'] else ''} | {v['max_abs_vs_cpu']:.2e} |")
    lines += ["", "| model | session | p50 ms | p99 ms | mean ms |", "| --- | --- | ---: | ---: | ---: |"]
    for label, e in r["models"].items():
        for s, v in e["latency_ms"].items():
            lines.append(f"| {label} | {s} | {v['p50_ms']:.2f} | {v['p99_ms']:.2f} | {v['mean_ms']:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m emoe.cuda_check", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder for cuda-check.{json,md} (and the paper-size export)")
    ap.add_argument("--models", nargs="*", default=None, metavar="LABEL=PATH")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=20)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.models:
        models = {}
        for item in args.models:
            label, sep, path = item.partition("=")
            if not sep or not Path(path).is_file():
                print(f"error: --models wants LABEL=PATH of an existing file, got {item!r}", file=sys.stderr)
                return 2
            models[label] = Path(path)
    else:
        default = ROOT / "models" / "build" / "emoe.onnx"
        if not default.is_file():
            print(f"error: {default} missing: `bash scripts/setup.sh` installs it (or pass --models)", file=sys.stderr)
            return 2
        from .export import main as export_main
        paper = out / "paper-untrained.onnx"
        if not paper.is_file() and export_main(["--out", str(paper), "--seed", "1"]) != 0:
            print("error: the paper-size export failed", file=sys.stderr)
            return 2
        models = {"default (D = 64)": default, "paper (D = 128, untrained)": paper}
    result = check(models, args.runs, args.warmup)
    (out / "cuda-check.json").write_text(json.dumps(result, indent=1), encoding="utf-8")
    (out / "cuda-check.md").write_text(markdown(result), encoding="utf-8")
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
