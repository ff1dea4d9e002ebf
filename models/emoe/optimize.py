"""Deployment variants of an exported EMoE model: a batch of one, ONNX Runtime's offline graph
optimisation, and dynamic INT8 quantisation, each checked against the model it came from.

``python -m emoe.optimize build --model IN.onnx --out OUT.onnx [--int8 none|encoders|all]
[--data DATASET [--split val] [--samples 256]] [--max-ade-increase 0.02]
[--min-top1-agreement 0.9] [--force]``

``python -m emoe.optimize bench --name NAME [--out-dir docs/results/optimize] [--threads 1,2]
[--runs 300] LABEL=MODEL.onnx [LABEL=MODEL.onnx ...]``

``build`` writes OUT like any export (the contract's inputs and outputs, its metadata, opset >= 17,
IR version <= 10: the inference stage loads and hot-swaps it as it does any model), in steps:

1. **A batch of one.** The stage runs one frame at a time and the contract allows a batch axis
   of 1 (docs/interfaces.md), so the batch axis is fixed to 1. ONNX Runtime can then fold the
   tracer's shape arithmetic (the ``Shape``/``Gather``/``Concat`` chains of a dynamic batch).
2. **INT8 (optional).** Dynamic quantisation of the MatMul/Gemm weights (signed 8 bit, one scale
   per tensor; activations quantised per run), after ONNX Runtime's pre-processing (symbolic shape
   inference and basic fusions). ``encoders`` quantises the scene encoders only (map, agents,
   static objects, ego, the fusion encoder); ``all`` adds the planner decoder, the router and the
   prediction head. The score head and the router decide which mode is driven, and they are the
   part that INT8 hurts most (see docs/results/optimize/README.md).
3. **Offline optimisation** at ONNX Runtime's extended level, portable across CPUs (the stage
   applies the CPU-specific layout level at load): fewer nodes, a shorter load.
4. **Metadata.** The source's metadata is carried over; ``emoe.model_version`` gains a suffix
   (``-b1``, ``-q8e``, ``-q8``) so the served version says what runs, and ``emoe.optimization``
   records the steps, the ONNX Runtime version and the source file's SHA-256.
5. **Checks before the file is written** (atomically, like the export): the interface, every
   output finite on random contract-valid inputs, and, without INT8, every output within
   ``--tolerance`` of the source. With ``--data``: the top-1 mode's open-loop ADE/FDE against the
   dataset's ground truth for the source and the result, and how often both choose the same
   mode. A result whose ADE rises by more than ``--max-ade-increase`` (relative), or that agrees
   with the source on fewer than ``--min-top1-agreement`` of the samples, is refused.

``bench`` times the given models interleaved (ONNX Runtime CPU provider at batch 1, the session
options of the inference stage: sequential, no spinning) and writes NAME.json and NAME.md.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import onnx

from .contract import Contract, load_contract
from .dataset import DatasetError
from .export import ExportError, check_interface
from .model import OUTPUT_NAMES
from .sample import random_inputs

SCOPES = ("none", "encoders", "all")
# module prefixes of the traced graph's node names (model.py's attribute names)
ENCODER_PREFIXES = ("/model/map", "/model/agent", "/model/static", "/model/ego", "/model/encoder")
VERSION_SUFFIX = {"none": "-b1", "encoders": "-q8e", "all": "-q8"}
MAX_VERSION_BYTES = 47


class OptimizeError(RuntimeError):
    """The variant could not be produced or failed its checks."""


def _meta(proto: onnx.ModelProto) -> dict[str, str]:
    return {p.key: p.value for p in proto.metadata_props}


def _set_meta(proto: onnx.ModelProto, meta: dict[str, str]) -> None:
    del proto.metadata_props[:]
    for k, v in meta.items():
        proto.metadata_props.append(onnx.StringStringEntryProto(key=k, value=v))


def fix_batch(proto: onnx.ModelProto) -> onnx.ModelProto:
    """``proto`` with its dynamic batch axis fixed to 1 on every input and output."""
    from onnxruntime.tools.onnx_model_utils import fix_output_shapes, make_dim_param_fixed

    params = {d.dim_param for vi in list(proto.graph.input) + list(proto.graph.output) for d in vi.type.tensor_type.shape.dim[:1] if d.dim_param}
    if not params:
        raise OptimizeError("the model has no dynamic batch axis to fix (is it an emoe.export file?)")
    for p in params:
        make_dim_param_fixed(proto.graph, p, 1)
    fix_output_shapes(proto)
    return proto


def _matmul_names(proto: onnx.ModelProto) -> list[str]:
    return [n.name for n in proto.graph.node if n.op_type in ("MatMul", "Gemm")]


def quantize(src: Path, dst: Path, scope: str) -> None:
    """Dynamic INT8 quantisation of ``src``'s MatMul/Gemm nodes in ``scope`` into ``dst``."""
    from onnxruntime.quantization import QuantType, quantize_dynamic
    from onnxruntime.quantization.shape_inference import quant_pre_process

    pre = dst.with_name(dst.name + ".pre.onnx")
    quant_pre_process(str(src), str(pre), skip_symbolic_shape=False)
    try:
        names = _matmul_names(onnx.load(str(pre)))
        keep = names if scope == "all" else [n for n in names if n.startswith(ENCODER_PREFIXES)]
        if not keep:
            raise OptimizeError(f"no MatMul/Gemm node in scope {scope!r}: the graph's node names do not match {ENCODER_PREFIXES}")
        excluded = [n for n in names if n not in keep]
        # the quantiser rewrites a Gemm as MatMul + Add first, naming the MatMul "<gemm>_MatMul"
        excluded += [n + "_MatMul" for n in excluded]
        quantize_dynamic(
            str(pre), str(dst), weight_type=QuantType.QInt8, op_types_to_quantize=["MatMul", "Gemm"],
            nodes_to_exclude=excluded, extra_options={"DefaultTensorType": onnx.TensorProto.FLOAT},
        )
    finally:
        pre.unlink(missing_ok=True)


def optimize_offline(src: Path, dst: Path) -> None:
    """ONNX Runtime's extended-level graph optimisation of ``src``, saved to ``dst``."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    opts.optimized_model_filepath = str(dst)
    ort.InferenceSession(str(src), opts, providers=["CPUExecutionProvider"])


def session(path: Path | str, threads: int = 1):
    """A CPU session with the inference stage's options (sequential, no spinning, all
    optimisations at load)."""
    from .efficiency import _session

    return _session(path, threads, spinning=False)


def random_check(src: Path, out: Path, contract: Contract, exact: bool, tolerance: float, samples: int = 4) -> float:
    """Max abs difference between ``src`` and ``out`` over every output on random inputs (one
    frame at a time); refuses non-finite outputs, and differences over ``tolerance`` when
    ``exact``."""
    a, b = session(src), session(out)
    worst = 0.0
    for seed in range(samples):
        x = random_inputs(batch=1, seed=seed, contract=contract)
        want = a.run(list(OUTPUT_NAMES), x)
        got = b.run(list(OUTPUT_NAMES), x)
        for name, g, w in zip(OUTPUT_NAMES, got, want):
            if g.shape != w.shape:
                raise OptimizeError(f"output {name}: shape {g.shape}, the source gives {w.shape}")
            if not np.isfinite(g).all():
                raise OptimizeError(f"output {name} is not finite on random input {seed}")
            worst = max(worst, float(np.abs(g - w).max()))
    if exact and not worst <= tolerance:
        raise OptimizeError(f"the optimised graph disagrees with its source: max abs {worst:.3g} > {tolerance}")
    return worst


def open_loop(paths: dict[str, Path], data: Path | list[Path], split: str, samples: int, seed: int = 0) -> dict[str, Any]:
    """Top-1 open-loop ADE/FDE of each model on ``samples`` random samples of a dataset split,
    and the share of samples on which each model chooses the same mode as the first."""
    import torch

    from .dataset import ShardDataset

    ds = ShardDataset(data, split)
    n = min(samples, len(ds))
    if n == 0:
        raise OptimizeError(f"{data}: the {split} split is empty")
    idx = np.sort(np.random.default_rng(seed).choice(len(ds), n, replace=False))
    sessions = {k: session(p) for k, p in paths.items()}
    first = next(iter(paths))
    err: dict[str, list[tuple[float, float]]] = {k: [] for k in paths}
    agree = dict.fromkeys(paths, 0)
    for i in idx:
        inputs, targets = ds.batch(np.array([i]), torch.device("cpu"))
        mask = targets["gt_ego_future_mask"][0].numpy().astype(bool)
        if not mask.any():
            continue
        x = {name: t.numpy() for name, t in inputs.items()}
        gt = targets["gt_ego_future"][0, :, :2].numpy()
        last = int(np.nonzero(mask)[0][-1])
        chosen: dict[str, int] = {}
        for k, s in sessions.items():
            traj, prob = s.run(["trajectories", "probabilities"], x)
            chosen[k] = int(prob[0].argmax())
            e = np.linalg.norm(traj[0, chosen[k], :, :2] - gt, axis=-1)
            err[k].append((float(e[mask].mean()), float(e[last])))
        for k in paths:
            agree[k] += chosen[k] == chosen[first]
    counted = len(err[first])
    if counted == 0:
        raise OptimizeError(f"{data}: no sample of the {split} split has a ground-truth future")
    out: dict[str, Any] = {"dataset": [str(d) for d in (data if isinstance(data, list) else [data])], "split": split, "samples": counted}
    for k, v in err.items():
        a = np.array(v)
        out[k] = {"ade_m": float(a[:, 0].mean()), "fde_m": float(a[:, 1].mean()), "top1_agreement": agree[k] / counted}
    return out


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def build(
    src: Path,
    out: Path,
    scope: str = "none",
    data: Path | list[Path] | None = None,
    split: str = "val",
    samples: int = 256,
    max_ade_increase: float = 0.02,
    min_top1_agreement: float = 0.9,
    tolerance: float = 1e-4,
    contract: Contract | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """Writes the ``scope`` variant of ``src`` to ``out`` after its checks; returns the report.
    ``force`` writes a variant that fails the open-loop check too (for timing it), the report's
    ``open_loop_check`` saying why it failed."""
    import onnxruntime as ort

    if scope not in SCOPES:
        raise OptimizeError(f"unknown INT8 scope {scope!r}; one of {SCOPES}")
    c = contract or load_contract()
    try:
        proto = onnx.load(str(src))
    except Exception as e:  # noqa: BLE001 - onnx raises DecodeError, OSError, ...
        raise OptimizeError(f"{src}: not a readable ONNX model: {e}") from e
    meta = _meta(proto)
    if meta.get("emoe.contract_hash") != c.contract_hash:
        raise OptimizeError(f"{src}: emoe.contract_hash {meta.get('emoe.contract_hash')!r}, this contract is {c.contract_hash}")
    version = meta.get("emoe.model_version", "")
    suffix = VERSION_SUFFIX[scope]
    meta["emoe.model_version"] = version[: MAX_VERSION_BYTES - len(suffix)] + suffix
    steps = ["batch=1"] + ([f"int8-dynamic:{scope}"] if scope != "none" else []) + ["ort-extended"]
    meta["emoe.optimization"] = json.dumps({"steps": steps, "onnxruntime": ort.__version__, "source_sha256": _sha256(src)})
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        t = Path(tmp)
        b1 = t / "b1.onnx"
        onnx.save(fix_batch(proto), str(b1))
        stage = b1
        if scope != "none":
            stage = t / "q.onnx"
            quantize(b1, stage, scope)
        final = t / "final.onnx"
        optimize_offline(stage, final)
        result = onnx.load(str(final))
        _set_meta(result, meta)
        result.producer_name = "emoe.optimize"
        if result.ir_version > 10:
            result.ir_version = 10
        try:
            check_interface(result, c, batch_one=True)
        except ExportError as e:
            raise OptimizeError(str(e)) from e
        onnx.save(result, str(final))
        worst = random_check(src, final, c, exact=scope == "none", tolerance=tolerance)
        report: dict[str, Any] = {
            "source": str(src), "out": str(out), "scope": scope, "steps": steps,
            "model_version": meta["emoe.model_version"], "max_abs_vs_source_random": worst,
            "nodes": {"source": len(proto.graph.node), "out": len(result.graph.node)},
            "bytes": {"source": src.stat().st_size, "out": final.stat().st_size},
        }
        if data is not None:
            ol = open_loop({"source": src, "out": final}, data, split, samples)
            report["open_loop"] = ol
            rise = ol["out"]["ade_m"] / ol["source"]["ade_m"] - 1.0
            report["ade_increase"] = rise
            failed = None
            if rise > max_ade_increase:
                failed = f"top-1 ADE rises by {100 * rise:.1f} % ({ol['source']['ade_m']:.3f} -> {ol['out']['ade_m']:.3f} m) > {100 * max_ade_increase:.1f} %"
            elif ol["out"]["top1_agreement"] < min_top1_agreement:
                failed = f"the same mode as the source on {100 * ol['out']['top1_agreement']:.1f} % of the samples < {100 * min_top1_agreement:.1f} %"
            report["open_loop_check"] = failed or "passed"
            if failed and not force:
                raise OptimizeError(f"{failed}: not written")
        os.replace(final, out)  # readers (hot swap) never see a half-written file
    return report


def bench(models: dict[str, Path], threads: list[int], runs: int, warmup: int) -> dict[str, Any]:
    """Interleaved latency of every model at every thread count (emoe.efficiency's timing)."""
    from .efficiency import _machine, latencies

    lat = latencies(models, threads, runs, warmup, session_of=session)
    rows = []
    for label, path in models.items():
        for t in threads:
            rows.append({"model": label, "file": str(path), "threads": t, "version": _meta(onnx.load(str(path))).get("emoe.model_version"), **lat[(label, t)]})
    return {"machine": _machine(), "runs": runs, "warmup": warmup, "rows": rows}


def bench_markdown(result: dict[str, Any], command: str) -> str:
    m = result["machine"]
    lines = [
        "# Deployment variants: latency of `session.run` at batch 1",
        "",
        f"Generated by `{command}`. ONNX Runtime {m['onnxruntime']} CPU execution provider, the inference stage's session options "
        "(sequential, no spinning, all optimisations at load); random contract-valid inputs; variants timed interleaved, so they share the machine's load.",
        "",
        f"Machine: {m['cpu']}, {m['cpus_visible']} CPUs visible, load average at start {', '.join(f'{x:.2f}' for x in m['load_average_at_start'] or [])}.",
        "",
        "| model | threads | version | p50 ms | p99 ms | min ms | mean ms |",
        "| --- | ---: | --- | ---: | ---: | ---: | ---: |",
    ]
    for r in result["rows"]:
        lines.append(f"| {r['model']} | {r['threads']} | `{r['version']}` | {r['p50_ms']:.2f} | {r['p99_ms']:.2f} | {r['min_ms']:.2f} | {r['mean_ms']:.2f} |")
    return "\n".join(lines) + "\n"


def _labelled(items: list[str]) -> dict[str, Path]:
    out: dict[str, Path] = {}
    for item in items:
        label, sep, path = item.partition("=")
        if not sep or not label or not path:
            raise OptimizeError(f"models are given as LABEL=PATH, got {item!r}")
        if not Path(path).is_file():
            raise OptimizeError(f"{path}: no such model file")
        out[label] = Path(path)
    return out


def main(argv: list[str] | None = None) -> int:
    root = Path(__file__).resolve().parents[2]
    ap = argparse.ArgumentParser(prog="python -m emoe.optimize", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="write one optimised / quantised variant after its checks")
    b.add_argument("--model", required=True, help="an emoe.export model file")
    b.add_argument("--out", required=True)
    b.add_argument("--int8", default="none", choices=SCOPES)
    b.add_argument("--data", action="append", help="dataset folder for the open-loop check (repeatable)")
    b.add_argument("--split", default="val")
    b.add_argument("--samples", type=int, default=256)
    b.add_argument("--max-ade-increase", type=float, default=0.02, help="relative, e.g. 0.02 = 2 %%")
    b.add_argument("--min-top1-agreement", type=float, default=0.9)
    b.add_argument("--report", help="JSON report (default: OUT with .json)")
    b.add_argument("--force", action="store_true", help="write it even when the open-loop check fails (to time it); the report says why")
    t = sub.add_parser("bench", help="time models interleaved")
    t.add_argument("--name", required=True, help="output stem: NAME.json and NAME.md")
    t.add_argument("--out-dir", default=str(root / "docs" / "results" / "optimize"))
    t.add_argument("--threads", default="1,2")
    t.add_argument("--runs", type=int, default=300)
    t.add_argument("--warmup", type=int, default=20)
    t.add_argument("models", nargs="+", help="LABEL=MODEL.onnx")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "build":
            if args.samples < 1 or not 0 <= args.min_top1_agreement <= 1:
                raise OptimizeError("--samples must be >= 1 and --min-top1-agreement in [0, 1]")
            report = build(Path(args.model), Path(args.out), args.int8, args.data, args.split, args.samples, args.max_ade_increase, args.min_top1_agreement, force=args.force)
            rp = Path(args.report) if args.report else Path(args.out).with_suffix(".json")
            rp.write_text(json.dumps(report, indent=2) + "\n")
            ol = report.get("open_loop")
            extra = ""
            if ol:
                extra = f"; top-1 ADE {ol['source']['ade_m']:.3f} -> {ol['out']['ade_m']:.3f} m, same mode on {100 * ol['out']['top1_agreement']:.1f} % of {ol['samples']}; open-loop check: {report['open_loop_check']}"
            print(f"wrote {args.out}: {report['model_version']} ({report['nodes']['source']} -> {report['nodes']['out']} nodes, max abs vs source {report['max_abs_vs_source_random']:.3g}{extra}); report {rp}")
        else:
            threads = [int(x) for x in args.threads.split(",") if x]
            if not threads or min(threads) < 1 or args.runs < 1 or args.warmup < 0:
                raise OptimizeError("--threads needs integers >= 1, --runs >= 1, --warmup >= 0")
            result = bench(_labelled(args.models), threads, args.runs, args.warmup)
            out = Path(args.out_dir)
            out.mkdir(parents=True, exist_ok=True)
            command = "python -m emoe.optimize " + " ".join(argv if argv is not None else sys.argv[1:])
            (out / f"{args.name}.json").write_text(json.dumps(result, indent=2) + "\n")
            (out / f"{args.name}.md").write_text(bench_markdown(result, command))
            print(f"wrote {out / (args.name + '.json')} and {out / (args.name + '.md')}")
    except (OptimizeError, DatasetError, ValueError) as e:
        print(f"emoe.optimize: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
