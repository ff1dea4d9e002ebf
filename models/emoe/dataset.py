"""Training samples from the dataset builder's shards (docs/interfaces.md, "Training dataset").

The Rust builder (``services/tensorizer``'s ``build-dataset``) writes the nine model inputs
exactly as the running tensorizer produces them, plus ground truth, into safetensors shards with a
``manifest.json`` (``dataset::sample_tensor_specs``). This module reads them, checks them against the contract (names,
dtypes, shapes, contract hash) and serves batches as torch tensors. It never recomputes a feature:
training and serving share the one tensorizer.

Also here: the per-scene k-means of ground-truth endpoints that fills the anchor buffer G
(paper section III-D) and an SVG plot of the anchors.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open

from .contract import Contract, load_contract

TARGETS = {
    # the loss's target name: (dtype, per-sample shape given the contract's capacities)
    "gt_ego_future": ("float32", lambda c: (c.cap("T_F"), 4)),
    "gt_ego_future_mask": ("uint8", lambda c: (c.cap("T_F"),)),
    "gt_agent_future": ("float32", lambda c: (c.cap("N_A"), c.cap("T_F"), 3)),
    "gt_agent_future_mask": ("uint8", lambda c: (c.cap("N_A"), c.cap("T_F"))),
    "scene_label": ("int64", lambda c: ()),
    "interaction_interval": ("int64", lambda c: (2,)),
    "interaction_labels": ("uint8", lambda c: (c.cap("N_A"),)),
}
# what the builder stores (dataset::sample_tensor_specs) besides the model inputs
STORED = {
    "ego_future": ("float32", lambda c: (c.cap("T_F"), 4)),
    "ego_future_mask": ("uint8", lambda c: (c.cap("T_F"),)),
    "agent_futures": ("float32", lambda c: (c.cap("N_A"), c.cap("T_F"), 4)),
    "agent_futures_mask": ("uint8", lambda c: (c.cap("N_A"), c.cap("T_F"))),
    "scene_label": ("int64", lambda c: ()),
    "interaction_steps": ("int32", lambda c: (c.cap("N_A"), 4)),
    "interaction_kind": ("uint8", lambda c: (c.cap("N_A"),)),
}
SPLITS = ("train", "val", "test")


class DatasetError(RuntimeError):
    """A dataset folder, manifest or shard is missing, malformed or built for another contract."""


@dataclass
class Shard:
    path: Path
    count: int


def targets_from_stored(stored: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The loss's targets from the builder's tensors (all of them in memory)."""
    out = _targets_from_small(stored)
    out["gt_agent_future"] = np.ascontiguousarray(stored["agent_futures"][..., :3])
    out["gt_agent_future_mask"] = stored["agent_futures_mask"]
    return out


# per-sample tensors at most this many bytes are read into memory; larger ones stay
# memory-mapped in their shard files (a 100k-sample set is ~17 GB, more than the machine's RAM)
IN_MEMORY_MAX_BYTES = 8192
_ST_DTYPES = {"F32": "float32", "F64": "float64", "U8": "uint8", "I32": "int32", "I64": "int64", "U64": "uint64", "U32": "uint32", "BOOL": "bool"}


def _shard_arrays(path: Path) -> tuple[dict[str, str], dict[str, np.ndarray]]:
    """(metadata, name -> read-only memory-mapped array) of one safetensors file, parsed from
    its header (8-byte little-endian length, JSON, then the data; tensors are contiguous)."""
    with open(path, "rb") as f:
        head = f.read(8)
        if len(head) != 8:
            raise DatasetError(f"{path}: not a safetensors file (shorter than its header length)")
        n = int.from_bytes(head, "little")
        if n <= 0 or n > 100_000_000:
            raise DatasetError(f"{path}: not a safetensors file (header length {n})")
        try:
            header = json.loads(f.read(n))
        except json.JSONDecodeError as e:
            raise DatasetError(f"{path}: safetensors header is not JSON: {e}") from e
    size = path.stat().st_size
    meta = header.pop("__metadata__", None) or {}
    arrays: dict[str, np.ndarray] = {}
    for name, spec in header.items():
        try:
            dtype = np.dtype(_ST_DTYPES[spec["dtype"]])
            shape = tuple(int(x) for x in spec["shape"])
            lo, hi = (int(x) for x in spec["data_offsets"])
        except (KeyError, TypeError, ValueError) as e:
            raise DatasetError(f"{path}: bad header entry for {name!r}: {e}") from e
        count = int(np.prod(shape)) if shape else 1
        if hi - lo != count * dtype.itemsize or 8 + n + hi > size:
            raise DatasetError(f"{path}: tensor {name!r} has {hi - lo} bytes for shape {list(shape)} {dtype} (or runs past the file's end)")
        if count == 0:
            arrays[name] = np.zeros(shape, dtype=dtype)
        else:
            arrays[name] = np.memmap(path, dtype=dtype, mode="r", offset=8 + n + lo, shape=shape)
    return meta, arrays


class ShardDataset:
    """All samples of one split from the builder's safetensors shards: the small per-sample
    tensors in memory, the large ones (agents, map points, agent futures) memory-mapped and
    gathered per batch, so a dataset larger than the machine's memory trains. Several dataset
    folders (a list of roots: the main set and a DAgger round's visited states, say) are read as
    one, in the order given."""

    def __init__(self, root: str | Path | list[str | Path] | tuple[str | Path, ...], split: str, contract: Contract | None = None):
        self.contract = c = contract or load_contract()
        roots = [Path(r) for r in root] if isinstance(root, (list, tuple)) else [Path(root)]
        if not roots:
            raise DatasetError("no dataset folder given")
        if split not in SPLITS:
            raise DatasetError(f"unknown split {split!r}; one of {SPLITS}")
        self.root = roots[0]
        self.roots = roots
        self.manifests = []
        files: list[Path] = []
        for r in roots:
            manifest_path = r / "manifest.json"
            try:
                manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
            except FileNotFoundError as e:
                raise DatasetError(f"{manifest_path} not found: build the dataset first (build-dataset)") from e
            except json.JSONDecodeError as e:
                raise DatasetError(f"{manifest_path} is not JSON: {e}") from e
            found = manifest.get("contract_hash")
            if found != c.contract_hash:
                raise DatasetError(f"{manifest_path}: built for contract {found}, this model is contract {c.contract_hash}: rebuild the dataset")
            try:
                entry = manifest["splits"].get(split, {"shards": []})
                files += [r / s["file"] for s in entry["shards"]]
            except (KeyError, TypeError, AttributeError) as e:
                raise DatasetError(f"{manifest_path}: no splits.{split}.shards list of {{file, samples}}") from e
            self.manifests.append(manifest)
        self.manifest = self.manifests[0]
        manifest_path = roots[0] / "manifest.json"
        self.split = split
        expect = {s.name: (s.dtype, tuple(s.shape)) for s in c.model_inputs}
        expect.update({k: (d, f(c)) for k, (d, f) in STORED.items()})
        self._big = {n for n, (d, shape) in expect.items() if np.dtype(d).itemsize * int(np.prod(shape)) > IN_MEMORY_MAX_BYTES}
        small_parts: dict[str, list[np.ndarray]] = {n: [] for n in expect if n not in self._big}
        self._mapped: list[dict[str, np.ndarray]] = []
        kinds: list[np.ndarray] = []
        self.shards: list[Shard] = []
        for path in files:
            if not path.is_file():
                raise DatasetError(f"{manifest_path}: shard {path} is missing")
            meta, arrays = _shard_arrays(path)
            if meta.get("contract_hash") != c.contract_hash:
                raise DatasetError(f"{path}: contract_hash {meta.get('contract_hash')} != {c.contract_hash}")
            count = None
            for n, (dtype, shape) in expect.items():
                if n not in arrays:
                    raise DatasetError(f"{path}: tensor {n!r} missing")
                arr = arrays[n]
                if str(arr.dtype) != dtype or tuple(arr.shape[1:]) != shape:
                    raise DatasetError(f"{path}: {n} is {arr.dtype}{list(arr.shape)}, expected {dtype}[S, {', '.join(map(str, shape))}]")
                if count is None:
                    count = arr.shape[0]
                elif arr.shape[0] != count:
                    raise DatasetError(f"{path}: {n} has {arr.shape[0]} samples, other tensors {count}")
                if n in small_parts:
                    small_parts[n].append(np.array(arr))
            # what each sample is (dataset::sample_kind bits); older sets have none
            kinds.append(np.array(arrays["sample_kind"]) if "sample_kind" in arrays else np.zeros(int(count or 0), np.uint8))
            self._mapped.append({n: arrays[n] for n in self._big})
            self.shards.append(Shard(path, int(count or 0)))
        self._starts = np.cumsum([0] + [s.count for s in self.shards])
        small = {n: (np.concatenate(v) if v else np.zeros((0, *expect[n][1]), dtype=expect[n][0])) for n, v in small_parts.items()}
        # the small stored tensors and the targets derived from them, in memory
        self.data = {n: small[n] for n in small if n in {s.name for s in c.model_inputs}}
        self.data.update(_targets_from_small(small))
        self._small = small
        self.sample_kind = np.concatenate(kinds) if kinds else np.zeros(0, np.uint8)
        labels = self.data["scene_label"]
        if len(labels) and (labels.min() < 0 or labels.max() >= c.cap("N_SCENE")):
            raise DatasetError(f"{self.root} {split}: scene_label outside 0..{c.cap('N_SCENE') - 1}")

    def __len__(self) -> int:
        return int(self.data["scene_label"].shape[0])

    def _gather(self, name: str, index: np.ndarray) -> np.ndarray:
        """Rows `index` of a memory-mapped tensor, read shard by shard."""
        index = np.asarray(index, dtype=np.int64)
        shard = np.searchsorted(self._starts, index, side="right") - 1
        first = self._mapped[0][name] if self._mapped else None
        out = np.empty((len(index), *first.shape[1:]), dtype=first.dtype) if first is not None else np.zeros((0,))
        for k in np.unique(shard):
            rows = np.nonzero(shard == k)[0]
            local = index[rows] - self._starts[k]
            order = np.argsort(local, kind="stable")
            out[rows[order]] = self._mapped[k][name][local[order]]
        return out

    def column(self, name: str, index: np.ndarray) -> np.ndarray:
        """One stored tensor or target for the given sample indices (numpy)."""
        if name in self.data:
            return self.data[name][index]
        if name == "gt_agent_future":
            return np.ascontiguousarray(self._gather("agent_futures", index)[..., :3])
        stored = {"gt_agent_future_mask": "agent_futures_mask"}.get(name, name)
        if stored in self._small:
            return self._small[stored][index]
        return self._gather(stored, index)

    def batch(self, index: np.ndarray, device: torch.device | str = "cpu") -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """(inputs, targets) for the given sample indices, as torch tensors on ``device``."""
        inputs = {s.name: torch.from_numpy(np.ascontiguousarray(self.column(s.name, index))).to(device) for s in self.contract.model_inputs}
        targets = {n: torch.from_numpy(np.ascontiguousarray(self.column(n, index))).to(device) for n in TARGETS}
        return inputs, targets

    def scene_counts(self) -> list[int]:
        return np.bincount(self.data["scene_label"], minlength=self.contract.cap("N_SCENE")).tolist()


def _targets_from_small(small: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The targets that come from small tensors (the agent futures are gathered per batch).
    The sample's interaction interval (eqs. 8-9) is the union of the interacting agents'
    intervals: (min t_in, max t_out) over agents with an overtake/yield label, in future steps
    1..T_F; (0, 0) where none."""
    steps, kind = small["interaction_steps"], small["interaction_kind"]
    inter = kind > 0
    big = np.iinfo(np.int32).max
    t_in = np.where(inter, steps[..., 0], big).min(axis=-1)
    t_out = np.where(inter, steps[..., 1], 0).max(axis=-1)
    none = ~inter.any(axis=-1)
    return {
        "gt_ego_future": small["ego_future"],
        "gt_ego_future_mask": small["ego_future_mask"],
        "scene_label": small["scene_label"],
        "interaction_interval": np.stack([np.where(none, 0, t_in), np.where(none, 0, t_out)], axis=-1).astype(np.int64),
        "interaction_labels": kind,
    }


def kmeans_anchors(ds: ShardDataset, k: int | None = None, iters: int = 50, seed: int = 0, frenet: bool = False) -> np.ndarray:
    """G [N_SCENE, K_A, 2]: per scene type, k-means of the ground-truth ego endpoints (the last
    valid future step) over the split (paper section III-D). A scene with fewer samples than K_A
    keeps its points plus a deterministic spread around their mean; a scene with none gets a
    straight-ahead fan so the buffer is always finite. With ``frenet`` the endpoints are taken
    as (progress along, offset beside) each sample's reference line (``reference_decode``)."""
    c = ds.contract
    n_scene, k = c.cap("N_SCENE"), k or c.cap("K_A")
    rng = np.random.default_rng(seed)
    fut, mask, labels = ds.data["gt_ego_future"], ds.data["gt_ego_future_mask"].astype(bool), ds.data["scene_label"]
    ends = np.zeros((len(ds), 2), dtype=np.float64)
    has = mask.any(axis=1)
    last = np.where(has, mask.shape[1] - 1 - np.argmax(mask[:, ::-1], axis=1), 0)
    ends[:] = fut[np.arange(len(ds)), last, :2]
    if frenet:
        from .reference import reference_geometry, to_frenet_np

        spacing, origin = reference_geometry(c)
        ends[:] = to_frenet_np(ds.data["reference_line"], ends, spacing, origin)
    out = np.zeros((n_scene, k, 2), dtype=np.float32)
    fan = np.stack([np.linspace(5, 60, k), np.zeros(k)], axis=1)
    for s in range(n_scene):
        pts = ends[(labels == s) & has]
        if len(pts) == 0:
            out[s] = fan
            continue
        if len(pts) <= k:
            extra = pts.mean(0) + rng.normal(scale=2.0, size=(k - len(pts), 2))
            out[s] = np.concatenate([pts, extra])
            continue
        centres = pts[rng.choice(len(pts), size=k, replace=False)]
        for _ in range(iters):
            d = ((pts[:, None, :] - centres[None]) ** 2).sum(-1)
            assign = d.argmin(1)
            new = np.array([pts[assign == j].mean(0) if (assign == j).any() else centres[j] for j in range(k)])
            if np.allclose(new, centres):
                break
            centres = new
        out[s] = centres
    return out


def anchors_svg(anchors: np.ndarray, scenes: list[str], path: str | Path) -> None:
    """One small panel per scene type: the K_A anchor endpoints in the ego frame (x forward,
    drawn upwards; y left, drawn leftwards)."""
    w, h, pad = 180, 220, 10
    span = max(10.0, float(np.abs(anchors).max()) * 1.05)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w * len(scenes)}" height="{h + 30}" font-family="sans-serif" font-size="11">']
    for i, name in enumerate(scenes):
        ox = i * w
        parts.append(f'<rect x="{ox + pad}" y="{pad}" width="{w - 2 * pad}" height="{h - 2 * pad}" fill="none" stroke="#999"/>')
        cx, cy = ox + w / 2, h - pad - 10
        sx = (w / 2 - pad) / span
        sy = (h - 2 * pad - 10) / span
        parts.append(f'<circle cx="{cx}" cy="{cy}" r="3" fill="black"/>')
        for x, y in anchors[i]:
            parts.append(f'<circle cx="{cx - y * sx:.1f}" cy="{cy - x * sy:.1f}" r="2.5" fill="#d62728"/>')
        parts.append(f'<text x="{ox + pad}" y="{h + 15}">{name}</text>')
    parts.append(f'<text x="5" y="{h + 28}" fill="#555">ego at the black dot, x forward (up), y left; scale +/-{span:.0f} m</text></svg>')
    Path(path).write_text("\n".join(parts), encoding="utf-8")
