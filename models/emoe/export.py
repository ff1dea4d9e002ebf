"""ONNX export of the EMoE-Planner for the Rust inference stage (docs/interfaces.md, "Model file").

``python -m emoe.export --out PATH [--seed N] [--config FILE] [--checkpoint CKPT]
[--variant full|no_emoe|no_scene_query|no_interaction]``

The graph has exactly the contract's inputs and outputs (names, order, dtypes, a dynamic
``batch`` axis), opset >= 17 and IR version <= 10 (ONNX Runtime 1.31 loads it), the explicit-MoE
expert selection as a Gather on stacked weights (paper section III-C), and the metadata
``emoe.contract_hash``, ``emoe.model_version`` (<= 47 bytes, derived from variant, seed and a hash
of the weights), ``emoe.config``, ``emoe.scene_names``, ``emoe.anchors`` (G of eq. 6). Every export
is checked before it is written: ONNX Runtime loads it and agrees with PyTorch to ``--tolerance``
on random contract-valid inputs.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch

from .config import VARIANTS, Config, ConfigError, ModelConfig
from .contract import Contract, load_contract
from .model import INPUT_NAMES, OUTPUT_NAMES, TURN_STEPS, EMoEPlanner, ExportWrapper, build_model
from .sample import as_torch, random_inputs

OPSET = 17
MAX_IR_VERSION = 10
MAX_VERSION_BYTES = 47
META_KEYS = ("emoe.contract_hash", "emoe.model_version", "emoe.config", "emoe.scene_names", "emoe.anchors")


class ExportError(RuntimeError):
    """The export could not be produced or failed its own checks."""


DECODING_FIELDS = ("speed_envelope", "envelope_lat_accel_mps2", "envelope_decel_mps2", "route_end_margin_m",
                   "lateral_limit_m", "lateral_return_mps", "held_heading_parallel", "start_floor_below_mps", "start_floor_accel_mps2",
                   "cruise_floor_accel_mps2", "cruise_floor_speed_factor", "cruise_floor_clear_s", "cruise_floor_margin_m",
                   "cruise_floor_headway_s", "speed_limit_factor", "speed_limit_lane_m", "yield_to_agents", "yield_horizon_s", "yield_gap_m",
                   "yield_headway_s", "yield_lateral_margin_m", "yield_decel_mps2", "yield_scenes")


def decoding_options(cfg: ModelConfig) -> dict[str, Any]:
    """The weight-free decoding options of ``cfg`` that differ from their defaults (the speed
    envelope in closed form, the lateral bound, yielding)."""
    base = ModelConfig()
    out = {f: getattr(cfg, f) for f in DECODING_FIELDS if getattr(cfg, f) != getattr(base, f)}
    if cfg.speed_envelope:
        out["envelope_form"] = "closed"  # the time along the envelope, not session 8's 80-step recursion
    if cfg.yield_to_agents:
        out["yield_form"] = "ahead-now"  # only others ahead of the ego now (session 10), not those carried past it
    if cfg.cruise_floor_accel_mps2 > 0.0:
        # every setting of the floor, defaults too (a default may change), and its look ahead's form
        for f in ("cruise_floor_speed_factor", "cruise_floor_clear_s", "cruise_floor_margin_m", "cruise_floor_headway_s"):
            out[f] = getattr(cfg, f)
        out["cruise_form"] = f"speed-max-turning-others-{TURN_STEPS}"
    return out


# bumped when the graph of the decoding options changes with the same options, so that two
# different files never carry one version
DECODING_GRAPH_REVISION = 2


def weights_digest(model: EMoEPlanner) -> str:
    h = hashlib.sha256()
    for name, t in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    # the weight-free decoding options change the outputs: the same weights make another model
    opts = decoding_options(model.cfg)
    if opts:
        # with the graph's revision: the graph changed with the same options (session 11: the
        # others' projection from matrix products; a held mode parallel to the line), and a
        # new file gets a new version
        h.update(("decoding " + json.dumps(opts, sort_keys=True)).encode())
        h.update(f"decoding graph {DECODING_GRAPH_REVISION}".encode())
    return h.hexdigest()


def model_version(variant: str, seed: int | None, digest: str) -> str:
    origin = f"s{seed}" if seed is not None else "ckpt"
    v = f"emoe-{variant}-{origin}-{digest[:12]}"
    if len(v.encode()) > MAX_VERSION_BYTES:
        v = f"emoe-{variant[:8]}-{digest[:16]}"
    assert len(v.encode()) <= MAX_VERSION_BYTES
    return v


def load_checkpoint(
    path: str | Path, cfg: Config | None, contract: Contract, variant: str | None = None
) -> tuple[EMoEPlanner, Config]:
    """A checkpoint is ``{"state_dict": ..., "config": Config.to_dict()}`` (or a bare state dict,
    then ``cfg`` or the default config describes it). ``cfg`` overrides the stored config;
    ``variant`` overrides its ablation switches."""
    p = Path(path)
    if not p.is_file():
        raise ExportError(f"checkpoint {p} not found")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many kinds; report the file and why
        raise ExportError(f"checkpoint {p} cannot be read: {e}") from e
    if isinstance(ckpt, dict) and "state_dict" in ckpt:
        state = ckpt["state_dict"]
        if cfg is None and "config" in ckpt:
            cfg = Config.from_dict(ckpt["config"], f"{p}: config")
    else:
        state = ckpt
    cfg = cfg or Config()
    if variant:
        cfg = Config(model=cfg.model.with_variant(variant), loss=cfg.loss)
    cfg = cfg.resolved(contract)
    model = EMoEPlanner(cfg.model, contract)
    if not isinstance(state, dict):
        raise ExportError(f"checkpoint {p} holds no state dict")
    try:
        missing, unexpected = model.load_state_dict(state, strict=False)
    except RuntimeError as e:  # shape mismatches
        raise ExportError(f"checkpoint {p} does not fit the config (variant {cfg.model.variant()}): {e}") from e
    if missing or unexpected:
        raise ExportError(
            f"checkpoint {p} does not fit the config (variant {cfg.model.variant()}): "
            f"missing {list(missing)[:5]}{'...' if len(missing) > 5 else ''}, "
            f"unexpected {list(unexpected)[:5]}{'...' if len(unexpected) > 5 else ''}"
        )
    return model, cfg


def _to_onnx(model: EMoEPlanner, contract: Contract) -> onnx.ModelProto:
    """Trace with the TorchScript exporter (seconds, where the dynamo exporter takes ~30 s; the
    graph has no data-dependent control flow, so tracing is exact) with a dynamic batch axis."""
    wrapper = ExportWrapper(model).eval()
    example = tuple(as_torch(random_inputs(batch=2, seed=1, contract=contract)).values())
    dynamic = {name: {0: "batch"} for name in INPUT_NAMES + OUTPUT_NAMES}
    with warnings.catch_warnings(), tempfile.TemporaryDirectory() as tmp:
        warnings.simplefilter("ignore")
        path = os.path.join(tmp, "m.onnx")
        torch.onnx.export(
            wrapper,
            example,
            path,
            input_names=list(INPUT_NAMES),
            output_names=list(OUTPUT_NAMES),
            dynamic_axes=dynamic,
            opset_version=OPSET,
            dynamo=False,
            do_constant_folding=True,
        )
        proto = onnx.load(path)
    # the tracer leaves symbolic output dims; state the contract's (ORT checks them at run time)
    for out, spec in zip(proto.graph.output, contract.model_outputs):
        dims = out.type.tensor_type.shape.dim
        del dims[:]
        dims.add().dim_param = "batch"
        for n in spec.shape:
            dims.add().dim_value = n
    _declare_unused_inputs(proto, contract)
    for inp in proto.graph.input:
        inp.type.tensor_type.shape.dim[0].dim_param = "batch"
    return proto


def _declare_unused_inputs(proto: onnx.ModelProto, contract: Contract) -> None:
    """The tracer drops inputs no node reads (the reference line of a model that decodes in the
    ego frame); declare them again, in the contract's order, so every model file takes exactly
    the contract's inputs and the runtime binds them all."""
    present = {i.name: i for i in proto.graph.input}
    if all(s.name in present for s in contract.model_inputs):
        return
    elem = {"float32": onnx.TensorProto.FLOAT, "uint8": onnx.TensorProto.UINT8}
    ordered = []
    for s in contract.model_inputs:
        if s.name in present:
            ordered.append(present[s.name])
        else:
            ordered.append(onnx.helper.make_tensor_value_info(s.name, elem[s.dtype], ["batch", *s.shape]))
    extra = [i for i in proto.graph.input if i.name not in {s.name for s in contract.model_inputs}]
    del proto.graph.input[:]
    proto.graph.input.extend(ordered + extra)


def check_interface(proto: onnx.ModelProto, contract: Contract, batch_one: bool = False) -> None:
    """Refuses a graph whose inputs and outputs differ from the contract's (names, order, dtypes,
    shapes after a dynamic batch axis; a batch axis fixed to 1 too when ``batch_one``), or whose
    opset or IR version the inference stage does not load."""
    np_of = {onnx.TensorProto.FLOAT: "float32", onnx.TensorProto.UINT8: "uint8"}
    for kind, got, want in (("input", proto.graph.input, contract.model_inputs), ("output", proto.graph.output, contract.model_outputs)):
        if [g.name for g in got] != [w.name for w in want]:
            raise ExportError(f"graph {kind}s {[g.name for g in got]} differ from the contract's {[w.name for w in want]}")
        for g, w in zip(got, want):
            tt = g.type.tensor_type
            dtype = np_of.get(tt.elem_type, str(tt.elem_type))
            dims = [d.dim_param or d.dim_value for d in tt.shape.dim]
            batch_ok = not isinstance(dims[0], int) or (batch_one and dims[0] == 1)
            if dtype != w.dtype or [int(x) for x in dims[1:]] != list(w.shape) or not batch_ok:
                raise ExportError(f"graph {kind} {g.name}: {dtype}{dims} but the contract says {w.dtype}[batch, {w.shape}]")
    opset = max(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx"))
    if opset < 17:
        raise ExportError(f"opset {opset} < 17")
    if proto.ir_version > MAX_IR_VERSION:
        raise ExportError(f"IR version {proto.ir_version} > {MAX_IR_VERSION}")


def parity(model: EMoEPlanner, onnx_path: str, contract: Contract, batch: int = 2, seed: int = 7) -> float:
    """Max abs difference between PyTorch and ONNX Runtime (CPU) over all outputs."""
    import onnxruntime as ort

    inputs = random_inputs(batch=batch, seed=seed, contract=contract)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(onnx_path, opts, providers=["CPUExecutionProvider"])
    got = sess.run(list(OUTPUT_NAMES), inputs)
    model.eval()
    with torch.no_grad():
        want = model(**as_torch(inputs))
    for g, n in zip(got, OUTPUT_NAMES):
        if g.shape != tuple(want[n].shape):
            raise ExportError(f"ONNX output {n} has shape {g.shape}, PyTorch {tuple(want[n].shape)}")
    return max(float(np.max(np.abs(g - want[n].numpy()))) for g, n in zip(got, OUTPUT_NAMES))


def export_model(
    model: EMoEPlanner,
    out: str | Path,
    cfg: Config,
    seed: int | None,
    contract: Contract | None = None,
    tolerance: float = 1e-4,
) -> dict[str, Any]:
    """Export ``model`` to ``out``; returns the metadata and the parity figure."""
    c = contract or load_contract()
    cfg = cfg.resolved(c)  # refuses a config that disagrees with the contract
    if model.cfg != cfg.model:
        raise ExportError("the model was built with a different model config than the one given")
    if model.contract.contract_hash != c.contract_hash:
        raise ExportError(f"model built for contract {model.contract.contract_hash}, exporting for {c.contract_hash}")
    model = model.eval()
    proto = _to_onnx(model, c)
    if proto.ir_version > MAX_IR_VERSION:
        proto.ir_version = MAX_IR_VERSION
    variant = cfg.model.variant()
    digest = weights_digest(model)
    meta = {
        "emoe.contract_hash": c.contract_hash,
        "emoe.model_version": model_version(variant, seed, digest),
        "emoe.config": cfg.to_json(),
        "emoe.scene_names": json.dumps(c.scenes),
        "emoe.anchors": json.dumps([[[round(float(v), 6) for v in p] for p in s] for s in model.anchors.tolist()]),
    }
    del proto.metadata_props[:]
    for k, v in meta.items():
        proto.metadata_props.append(onnx.StringStringEntryProto(key=k, value=v))
    proto.producer_name = "emoe.export"
    proto.doc_string = f"EMoE-Planner {variant}, contract {c.contract_hash}"
    check_interface(proto, c)
    onnx.checker.check_model(proto)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    onnx.save(proto, str(tmp))
    try:
        err = parity(model, str(tmp), c)
        if not err <= tolerance:
            raise ExportError(f"ONNX Runtime disagrees with PyTorch: max abs {err:.3g} > {tolerance}")
        os.replace(tmp, out)  # readers (hot swap) never see a half-written file
    finally:
        if tmp.exists():
            tmp.unlink()
    return {"path": str(out), "metadata": meta, "parity_max_abs": err, "variant": variant, "opset": OPSET, "ir_version": proto.ir_version}


def parse_lateral_limit(text: str) -> dict[str, float]:
    """``--lateral-limit`` as ``SCENE=METRES,SCENE=METRES`` (checked against the contract by
    ``ModelConfig.resolved``)."""
    out: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = part.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise ConfigError(f"--lateral-limit takes SCENE=METRES[,SCENE=METRES...], got {part!r}") from None
    if not out:
        raise ConfigError("--lateral-limit takes SCENE=METRES[,SCENE=METRES...], got nothing")
    return out


def with_decode_options(model: EMoEPlanner, cfg: Config, contract: Contract, **changes: Any) -> tuple[EMoEPlanner, Config]:
    """The same weights with the weight-free decoding options ``changes`` (``speed_envelope``,
    ``yield_to_agents``, ``lateral_limit_m``) set; refused for a model that does not decode
    along the reference line."""
    cfg = Config(model=dataclasses.replace(cfg.model, **changes), loss=cfg.loss).resolved(contract)
    out = EMoEPlanner(cfg.model, contract)
    out.load_state_dict(model.state_dict())
    return out, cfg


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m emoe.export", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="ONNX file to write")
    ap.add_argument("--seed", type=int, default=0, help="initialisation seed (untrained export; default 0)")
    ap.add_argument("--config", help="config JSON ({'model': {...}, 'loss': {...}})")
    ap.add_argument("--checkpoint", help="trained weights (torch.save of {'state_dict', 'config'})")
    ap.add_argument("--variant", choices=VARIANTS, help="ablation switches to apply over the config")
    ap.add_argument("--speed-envelope", action="store_true",
                    help="hold every mode inside the speed envelope along the reference line: curves, the route's end (ModelConfig.speed_envelope; no weights, "
                         "so it applies to any reference-decoding checkpoint)")
    ap.add_argument("--envelope-lat-accel", dest="envelope_lat_accel_mps2", type=float, metavar="M/S2",
                    help="with --speed-envelope: the lateral acceleration the envelope allows in curves, sqrt(A / |curvature|) "
                         "(ModelConfig.envelope_lat_accel_mps2; default 2.5)")
    ap.add_argument("--lateral-limit", metavar="SCENE=M,...",
                    help="the largest offset beside the reference line a mode may take, per scene name (ModelConfig.lateral_limit_m; no weights; "
                         "e.g. left_turn_junction=2,right_turn_junction=2)")
    ap.add_argument("--lateral-return", dest="lateral_return_mps", type=float, metavar="M/S",
                    help="with --lateral-limit: the ego's offset beyond the bound shrinks back to it at this rate over the horizon "
                         "(ModelConfig.lateral_return_mps; default 0: held as it is now)")
    ap.add_argument("--parallel-heading", dest="held_heading_parallel", action="store_true",
                    help="with --lateral-limit: every point of a mode parallel to the line, inside its bound too "
                         "(ModelConfig.held_heading_parallel; default: inside the bound the network's heading change is kept)")
    ap.add_argument("--start-floor", dest="start_floor_below_mps", type=float, metavar="M/S",
                    help="with --speed-envelope: for an ego slower than this, every mode that goes moves at once (at least a constant "
                         "acceleration from rest to its own 8-s progress; ModelConfig.start_floor_below_mps; default 0: off)")
    ap.add_argument("--start-accel", dest="start_floor_accel_mps2", type=float, metavar="M/S2",
                    help="with --start-floor: the start's acceleration from rest (ModelConfig.start_floor_accel_mps2; default 1)")
    ap.add_argument("--cruise-floor", dest="cruise_floor_accel_mps2", type=float, metavar="M/S2",
                    help="with --speed-envelope: every mode never slower along the line than a drive from the ego's speed now, "
                         "accelerating at this rate up to the route lane's speed limit, where that drive meets no road user "
                         "(ModelConfig.cruise_floor_accel_mps2; default 0: off)")
    ap.add_argument("--cruise-speed", dest="cruise_floor_speed_factor", type=float, metavar="FACTOR",
                    help="with --cruise-floor: the floor's speed as a factor of the lane's limit (ModelConfig.cruise_floor_speed_factor; "
                         "default 1)")
    ap.add_argument("--cruise-clear", dest="cruise_floor_clear_s", type=float, metavar="S",
                    help="with --cruise-floor: a mode is floored only where the floored drive meets no road user within this "
                         "horizon (ModelConfig.cruise_floor_clear_s; default 8; 0: everywhere)")
    ap.add_argument("--cruise-margin", dest="cruise_floor_margin_m", type=float, metavar="M",
                    help="with --cruise-floor: the look ahead's margin beside the path (ModelConfig.cruise_floor_margin_m; default 0.3)")
    ap.add_argument("--cruise-headway", dest="cruise_floor_headway_s", type=float, metavar="S",
                    help="with --cruise-floor: the look ahead's headway behind a road user ahead, s per m/s of the ego's speed "
                         "(ModelConfig.cruise_floor_headway_s; default 0.5)")
    ap.add_argument("--speed-limit", dest="speed_limit_factor", type=float, metavar="FACTOR",
                    help="with --speed-envelope: no mode faster than FACTOR x the speed limit of the route lane the ego is on "
                         "(ModelConfig.speed_limit_factor; no weights; default 0: off)")
    ap.add_argument("--yield", dest="yield_to_agents", action="store_true",
                    help="with --speed-envelope: every mode stands short of the first other road user it would meet on its path "
                         "(ModelConfig.yield_to_agents; no weights)")
    ap.add_argument("--yield-decel", dest="yield_decel_mps2", type=float, metavar="M/S2",
                    help="with --yield: the braking into a yield stop (ModelConfig.yield_decel_mps2; default 1.5)")
    ap.add_argument("--yield-horizon", dest="yield_horizon_s", type=float, metavar="S",
                    help="with --yield: how far ahead the others are looked at (ModelConfig.yield_horizon_s; default 4)")
    ap.add_argument("--yield-headway", dest="yield_headway_s", type=float, metavar="S",
                    help="with --yield: the gap's share per m/s of the ego's speed (ModelConfig.yield_headway_s; default 0.5)")
    ap.add_argument("--yield-scenes", metavar="SCENE,...",
                    help="with --yield: only in these scenes (the router's choice) do the modes yield (ModelConfig.yield_scenes; default every scene)")
    ap.add_argument("--tolerance", type=float, default=1e-4, help="max abs PyTorch/ORT difference accepted")
    ap.add_argument("--save-checkpoint", metavar="PT",
                    help="also write the exported weights with the config as exported (decoding options included) as a checkpoint, "
                         "so that a later export of PT alone gives the same model (the release's emoe-full.pt)")
    args = ap.parse_args(argv)
    try:
        contract = load_contract()
        cfg = Config.load(args.config) if args.config else None
        changes: dict[str, Any] = {}
        if args.speed_envelope:
            changes["speed_envelope"] = True
        if args.yield_to_agents:
            changes["yield_to_agents"] = True
        if args.held_heading_parallel:
            changes["held_heading_parallel"] = True
        for name in ("envelope_lat_accel_mps2", "yield_decel_mps2", "yield_horizon_s", "yield_headway_s", "lateral_return_mps", "start_floor_below_mps",
                     "start_floor_accel_mps2", "cruise_floor_accel_mps2", "cruise_floor_speed_factor", "cruise_floor_clear_s",
                     "cruise_floor_margin_m", "cruise_floor_headway_s", "speed_limit_factor"):
            if getattr(args, name) is not None:
                changes[name] = getattr(args, name)
        if args.yield_scenes is not None:
            changes["yield_scenes"] = [x.strip() for x in args.yield_scenes.split(",") if x.strip()]
        if args.lateral_limit is not None:
            changes["lateral_limit_m"] = parse_lateral_limit(args.lateral_limit)
        if args.checkpoint:
            model, cfg = load_checkpoint(args.checkpoint, cfg, contract, args.variant)
            seed = None
            if changes:
                model, cfg = with_decode_options(model, cfg, contract, **changes)
        else:
            cfg = cfg or Config()
            if args.variant:
                cfg = Config(model=cfg.model.with_variant(args.variant), loss=cfg.loss)
            if changes:  # refused by resolved() for a config that does not decode along the line
                cfg = Config(model=dataclasses.replace(cfg.model, **changes), loss=cfg.loss)
            cfg = cfg.resolved(contract)
            model = build_model(cfg.model, seed=args.seed, contract=contract)
            seed = args.seed
        info = export_model(model, args.out, cfg, seed, contract, args.tolerance)
        if args.save_checkpoint:
            save = Path(args.save_checkpoint)
            save.parent.mkdir(parents=True, exist_ok=True)
            tmp = save.with_name(save.name + ".tmp")
            torch.save({"state_dict": model.state_dict(), "config": cfg.to_dict()}, tmp)
            os.replace(tmp, save)
    except (ConfigError, ExportError, ValueError) as e:
        print(f"emoe.export: error: {e}", file=sys.stderr)
        return 2
    m = info["metadata"]
    print(
        f"wrote {info['path']}: {m['emoe.model_version']} (variant {info['variant']}, contract {m['emoe.contract_hash']}, "
        f"opset {info['opset']}, IR {info['ir_version']}, ORT parity max abs {info['parity_max_abs']:.2e})"
    )
    return 0


if __name__ == "__main__":
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    sys.exit(main())
