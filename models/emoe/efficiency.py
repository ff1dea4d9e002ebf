"""Efficiency table in the manner of the paper's Table VI (section IV): for the paper config and
each ablation variant, the parameter count (all, and active per inference: one expert of seven
per EMoE layer), parameter memory (fp32, MB = 10^6 bytes), FLOPs per inference counted from the
exported ONNX graph at batch 1, and ONNX Runtime CPU latency p50/p99 at batch 1 with 1 and 2
intra-op threads.

``python -m emoe.efficiency [--out-dir docs/results] [--runs 200] [--warmup 20]``

FLOPs counting: MatMul/Gemm count 2 FLOPs per multiply-accumulate (the MACs are reported too);
elementwise ops 1 per output element; Softmax 5 and LayerNormalization 8 per element; reductions
1 per input element; data movement (Gather, Reshape, Concat, Transpose, ...) 0. Shapes are those
of one ONNX Runtime run at batch 1 (every intermediate exposed as an output). Latency is wall-clock per ``session.run`` on
random contract-valid inputs; it depends on the machine and its load, which are recorded.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import onnxruntime as ort
import torch
from onnx import shape_inference

from .config import VARIANTS, Config, ConfigError
from .decoder import ExpertFFN
from .export import export_model
from .model import OUTPUT_NAMES, build_model
from .sample import random_inputs

ELEMENTWISE = {
    "Add", "Sub", "Mul", "Div", "Relu", "Erf", "Cos", "Sin", "Sqrt", "Where", "Exp", "Neg", "Abs",
    "Max", "Min", "Pow", "Tanh", "Sigmoid", "Not", "And", "Or", "Equal", "Greater", "Less", "Clip",
    "GreaterOrEqual", "LessOrEqual", "Reciprocal", "Log",
}
REDUCTIONS = {"ReduceSum", "ReduceMax", "ReduceMean", "ReduceMin", "ArgMax", "ArgMin", "ReduceProd"}
PER_ELEMENT = {"Softmax": 5, "LayerNormalization": 8}


_ORT_NP = {"tensor(float)": np.float32, "tensor(uint8)": np.uint8, "tensor(int64)": np.int64}


def _feed(sess: ort.InferenceSession) -> dict[str, np.ndarray]:
    """Random contract-valid inputs for a planner graph, zeros of batch 1 for any other graph."""
    x = random_inputs(batch=1, seed=0)
    if [i.name for i in sess.get_inputs()] == list(x):
        return x
    return {i.name: np.zeros([1, *i.shape[1:]], _ORT_NP[i.type]) for i in sess.get_inputs()}


def _shapes(model: onnx.ModelProto) -> dict[str, list[int] | None]:
    """The shape of every tensor of the main graph at batch 1, observed by running the graph in
    ONNX Runtime with every intermediate exposed as an output (exact where static shape
    inference gives up on the tracer's Shape/Reshape chains)."""
    typed = shape_inference.infer_shapes(model)
    types = {vi.name: vi.type.tensor_type.elem_type for vi in list(typed.graph.value_info) + list(typed.graph.output)}
    m = onnx.ModelProto()
    m.CopyFrom(model)
    existing = {o.name for o in m.graph.output}
    for node in m.graph.node:
        for name in node.output:
            if name and name not in existing and types.get(name):
                m.graph.output.append(onnx.helper.make_tensor_value_info(name, types[name], None))
                existing.add(name)
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(m.SerializeToString(), opts, providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    values = sess.run(names, _feed(sess))
    out: dict[str, list[int] | None] = {n: list(np.shape(v)) for n, v in zip(names, values)}
    for inp in sess.get_inputs():
        out[inp.name] = [1, *inp.shape[1:]]
    for init in model.graph.initializer:
        out[init.name] = list(init.dims)
    return out


def count_flops(path: str | Path) -> dict[str, Any]:
    model = onnx.load(str(path))
    shapes = _shapes(model)

    def numel(name: str) -> int | None:
        s = shapes.get(name)
        if s is None or any(d < 0 for d in s):
            return None
        return int(np.prod(s)) if s else 1

    macs = 0
    other = 0
    unknown: list[str] = []
    for node in model.graph.node:
        op = node.op_type
        if op == "MatMul":
            a, b, y = (shapes.get(n) for n in (node.input[0], node.input[1], node.output[0]))
            if a is None or y is None or any(d < 0 for d in a + y):
                unknown.append(f"{op}:{node.name}")
                continue
            macs += int(np.prod(y)) * a[-1]
        elif op == "Gemm":
            a, y = shapes.get(node.input[0]), shapes.get(node.output[0])
            if a is None or y is None or any(d < 0 for d in a + y):
                unknown.append(f"{op}:{node.name}")
                continue
            trans_a = any(at.name == "transA" and at.i for at in node.attribute)
            k = a[0] if trans_a else a[-1]
            macs += int(np.prod(y)) * k
            other += int(np.prod(y)) if len(node.input) > 2 else 0
        elif op in ELEMENTWISE or op in PER_ELEMENT:
            n = numel(node.output[0])
            if n is None:
                unknown.append(f"{op}:{node.name}")
                continue
            other += n * PER_ELEMENT.get(op, 1)
        elif op in REDUCTIONS:
            n = numel(node.input[0])
            if n is None:
                unknown.append(f"{op}:{node.name}")
                continue
            other += n
    return {"macs": macs, "flops": 2 * macs + other, "unknown_nodes": unknown}


def params(model: torch.nn.Module) -> dict[str, int]:
    total = sum(p.numel() for p in model.parameters())
    idle = 0
    for m in model.modules():
        if isinstance(m, ExpertFFN):
            per_expert = sum(p[0].numel() for p in (m.w1, m.b1, m.w2, m.b2))
            idle += per_expert * (m.w1.shape[0] - 1)
    return {"total": total, "active": total - idle}


def _session(path: str | Path, threads: int, spinning: bool = True) -> ort.InferenceSession:
    """A CPU session: sequential, all optimisations at load; idle intra-op threads spin unless
    ``spinning`` is off (the inference stage's setting)."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if not spinning:
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


def latencies(paths: dict[str, Path], threads: list[int], runs: int, warmup: int, rounds: int = 10, session_of=None) -> dict[tuple[str, int], dict[str, float]]:
    """Per (variant, threads): p50/p99/min/mean ms of ``session.run`` at batch 1. The variants
    are measured interleaved, ``rounds`` slices each, so a change in machine load hits them alike.
    ``session_of(path, threads)`` makes the sessions (default: this module's options)."""
    x = random_inputs(batch=1, seed=0)
    names = list(OUTPUT_NAMES)
    sessions = {(v, t): (session_of or _session)(p, t) for v, p in paths.items() for t in threads}
    for sess in sessions.values():
        for _ in range(warmup):
            sess.run(names, x)
    times: dict[tuple[str, int], list[float]] = {k: [] for k in sessions}
    per_round = max(1, runs // rounds)
    while any(len(v) < runs for v in times.values()):
        for k, sess in sessions.items():
            for _ in range(min(per_round, runs - len(times[k]))):
                t0 = time.perf_counter()
                sess.run(names, x)
                times[k].append((time.perf_counter() - t0) * 1e3)
    out = {}
    for k, ts in times.items():
        t = np.array(ts)
        out[k] = {
            "p50_ms": float(np.percentile(t, 50)),
            "p99_ms": float(np.percentile(t, 99)),
            "min_ms": float(t.min()),
            "mean_ms": float(t.mean()),
            "runs": len(ts),
        }
    return out


def _machine() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cpus_visible": os.cpu_count(),
        "load_average_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "onnxruntime": ort.__version__,
        "torch": torch.__version__,
        "python": platform.python_version(),
    }


def measure(runs: int, warmup: int, threads: list[int], variants: list[str], base: Config | None = None, config_name: str = "paper") -> dict[str, Any]:
    base = base or Config()
    rows = []
    paths: dict[str, Path] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for v in variants:
            cfg = Config(model=base.model.with_variant(v), loss=base.loss).resolved()
            model = build_model(cfg.model, seed=0)
            path = Path(tmp) / f"{v}.onnx"
            info = export_model(model, path, cfg, seed=0)
            p = params(model)
            fl = count_flops(path)
            row: dict[str, Any] = {
                "variant": v,
                "params": p["total"],
                "active_params": p["active"],
                "param_mb": p["total"] * 4 / 1e6,
                "active_param_mb": p["active"] * 4 / 1e6,
                "onnx_file_mb": path.stat().st_size / 1e6,
                "macs": fl["macs"],
                "gflops": fl["flops"] / 1e9,
                "flops_unknown_nodes": len(fl["unknown_nodes"]),
                "parity_max_abs": info["parity_max_abs"],
                "model_version": info["metadata"]["emoe.model_version"],
                "latency": {},
            }
            paths[v] = path
            rows.append(row)
            print(f"{v}: {row['params'] / 1e6:.2f} M params, {row['gflops']:.3f} GFLOPs", flush=True)
        lat = latencies(paths, threads, runs, warmup)
        for row in rows:
            for t in threads:
                row["latency"][f"{t}_thread"] = lat[(row["variant"], t)]
                l = lat[(row["variant"], t)]
                print(f"{row['variant']} {t} thread(s): p50 {l['p50_ms']:.2f} ms, p99 {l['p99_ms']:.2f} ms, min {l['min_ms']:.2f} ms")
    return {
        "what": "EMoE-Planner efficiency (paper Table VI style), batch 1, ONNX Runtime CPU, untrained weights (seed 0)",
        "config": config_name,
        "model_config": dataclasses.asdict(base.model),
        "command": " ".join(["python -m emoe.efficiency", *sys.argv[1:]]),
        "paper": {"latency_ms": 36.27, "gflops": 2.42, "memory_m": 8.91},
        "machine": _machine(),
        "rows": rows,
    }


def markdown(result: dict[str, Any]) -> str:
    m = result["machine"]
    threads = list(result["rows"][0]["latency"]) if result["rows"] else []
    head = ["variant", "params (M)", "active params (M)", "param MB (fp32)", "GFLOPs", "GMACs"]
    for t in threads:
        n = t.split("_")[0]
        head += [f"p50 ms ({n} thr)", f"p99 ms ({n} thr)", f"min ms ({n} thr)"]
    lines = [
        f"# EMoE-Planner efficiency (Table VI style), {result.get('config', 'paper')} config",
        "",
        f"Generated by `{result['command']}` (models/emoe/efficiency.py). Batch 1, ONNX Runtime "
        f"{m['onnxruntime']} CPU execution provider, untrained weights; FLOPs counted from the exported "
        "ONNX graph (2 per multiply-accumulate, 1 per elementwise output, Softmax 5, LayerNorm 8). "
        "Active params: one expert of seven per EMoE layer runs per inference.",
        "",
        f"Machine: {m['cpu']}, {m['cpus_visible']} CPUs visible, load average at start "
        f"{', '.join(f'{x:.2f}' for x in (m['load_average_at_start'] or []))} (a machine shared with other jobs: p50/p99 include their interference; the minimum is the "
        "closest to an idle machine). Variants are timed interleaved, so they share the same load.",
        "",
        "Paper (Table VI, EMoE-Planner): 36.27 ms latency, 2.42 GFLOPs, 8.91 M memory.",
        "",
        "| " + " | ".join(head) + " |",
        "| " + " | ".join("---" for _ in head) + " |",
    ]
    for r in result["rows"]:
        cells = [
            r["variant"], f"{r['params'] / 1e6:.3f}", f"{r['active_params'] / 1e6:.3f}", f"{r['param_mb']:.2f}",
            f"{r['gflops']:.3f}", f"{r['macs'] / 1e9:.3f}",
        ]
        for t in threads:
            cells += [f"{r['latency'][t][k]:.2f}" for k in ("p50_ms", "p99_ms", "min_ms")]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    root = Path(__file__).resolve().parents[2]
    ap = argparse.ArgumentParser(prog="python -m emoe.efficiency", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out-dir", default=str(root / "docs" / "results"), help="where efficiency.{json,md} go")
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--threads", default="1,2", help="comma-separated intra-op thread counts")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--config", help="model config JSON (default: the paper's Table I sizes)")
    ap.add_argument("--name", default="efficiency", help="output file stem: NAME.json and NAME.md")
    args = ap.parse_args(argv)
    variants = [v for v in args.variants.split(",") if v]
    bad = [v for v in variants if v not in VARIANTS]
    if bad or args.runs < 1 or args.warmup < 0:
        print(f"emoe.efficiency: error: unknown variants {bad} or bad --runs/--warmup", file=sys.stderr)
        return 2
    try:
        threads = [int(t) for t in args.threads.split(",") if t]
    except ValueError:
        print(f"emoe.efficiency: error: --threads must be integers, got {args.threads!r}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    try:
        base = Config.load(args.config) if args.config else Config()
    except ConfigError as e:
        print(f"emoe.efficiency: error: {e}", file=sys.stderr)
        return 2
    result = measure(args.runs, args.warmup, threads, variants, base, args.config or "paper")
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{args.name}.json").write_text(json.dumps(result, indent=2) + "\n")
    (out / f"{args.name}.md").write_text(markdown(result))
    print(f"wrote {out / (args.name + '.json')} and {out / (args.name + '.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
