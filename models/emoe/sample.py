"""Random contract-valid inputs (shapes, dtypes and masks from ``contract.json``), for tests,
parity checks and latency measurement. Padded entries are filled with garbage on purpose, so any
leak of padding into the outputs shows."""

from __future__ import annotations

import numpy as np

from .contract import Contract, load_contract

_NP = {"float32": np.float32, "uint8": np.uint8}


def random_inputs(batch: int = 1, seed: int = 0, contract: Contract | None = None, fill: float = 0.7) -> dict[str, np.ndarray]:
    """A dict name -> array in contract order. About ``fill`` of agents/statics/polylines are
    valid; agents have a valid suffix of history, polylines a valid prefix of points."""
    c = contract or load_contract()
    rng = np.random.default_rng(seed)
    out: dict[str, np.ndarray] = {}
    for spec in c.model_inputs:
        shape = (batch, *spec.shape)
        if spec.name == "reference_line":
            out[spec.name] = np.zeros(shape, dtype=np.float32)  # drawn below on its own stream
        elif spec.dtype == "float32":
            out[spec.name] = (rng.normal(size=shape) * 3.0).astype(np.float32)
        elif spec.dtype == "uint8":
            out[spec.name] = np.zeros(shape, dtype=np.uint8)
        else:
            raise ValueError(f"{c.path}: unsupported dtype {spec.dtype} for input {spec.name}")
    t_h, l_p = c.cap("T_H"), c.cap("L_P")
    n_a, n_s, n_m = c.cap("N_A"), c.cap("N_S"), c.cap("N_M")
    for b in range(batch):
        na = max(1, int(n_a * fill * rng.uniform(0.5, 1.0)))
        for a in range(na):
            start = int(rng.integers(0, t_h))  # valid from start to the current step
            out["agents_mask"][b, a, start:] = 1
        ns = int(n_s * fill * rng.uniform(0.5, 1.0))
        out["static_mask"][b, :ns] = 1
        nm = max(1, int(n_m * fill * rng.uniform(0.5, 1.0)))
        out["map_mask"][b, :nm] = 1
        for m in range(nm):
            out["map_points_mask"][b, m, : int(rng.integers(2, l_p + 1))] = 1
    # the reference line: a gentle arc by arc length through a point near the ego
    if "reference_line" in out:
        spacing, origin = float(c.raw["reference_line"]["spacing_m"]), int(c.raw["reference_line"]["origin_index"])
        n_r = c.cap("N_R")
        rng_ref = np.random.default_rng([seed, 1])  # its own stream: the other inputs stay as they were
        for b in range(batch):
            kappa, h0 = rng_ref.uniform(-0.02, 0.02), rng_ref.uniform(-0.2, 0.2)
            s = (np.arange(n_r) - origin) * spacing
            h = h0 + kappa * s
            # integrate the heading exactly per step (chords of the arc), from the foot point
            x, y = np.zeros(n_r), np.zeros(n_r)
            off = rng_ref.uniform(-2.0, 2.0)
            x[origin], y[origin] = -off * np.sin(h0), off * np.cos(h0)
            for r in range(origin + 1, n_r):
                hm = 0.5 * (h[r - 1] + h[r])
                x[r], y[r] = x[r - 1] + spacing * np.cos(hm), y[r - 1] + spacing * np.sin(hm)
            for r in range(origin - 1, -1, -1):
                hm = 0.5 * (h[r + 1] + h[r])
                x[r], y[r] = x[r + 1] - spacing * np.cos(hm), y[r + 1] - spacing * np.sin(hm)
            out["reference_line"][b] = np.stack([x, y, np.cos(h), np.sin(h)], axis=-1).astype(np.float32)
            out["reference_mask"][b, origin:] = 1
    # headings as unit vectors where a table has cos/sin pairs
    for name, table, cs in (("agents", "agent", ("cos_h", "sin_h")), ("static_objects", "static", ("cos_h", "sin_h")), ("map_points", "map_point", ("cos_d", "sin_d"))):
        ang = rng.uniform(-np.pi, np.pi, size=out[name].shape[:-1]).astype(np.float32)
        out[name][..., c.channel(table, cs[0])] = np.cos(ang)
        out[name][..., c.channel(table, cs[1])] = np.sin(ang)
    return out


def as_torch(inputs: dict[str, np.ndarray]):
    import torch

    return {k: torch.from_numpy(v.copy()) for k, v in inputs.items()}


def random_targets(inputs: dict[str, np.ndarray], seed: int = 0, contract: Contract | None = None) -> dict[str, np.ndarray]:
    """Plausible training targets for ``inputs`` in the dataset's layout (docs/interfaces.md,
    "Training dataset"): the ego drives a gentle arc, each valid agent continues at its current
    velocity, one interaction interval and label per sample."""
    c = contract or load_contract()
    rng = np.random.default_rng(seed)
    b = inputs["ego_state"].shape[0]
    t_f, n_a, dt = c.cap("T_F"), c.cap("N_A"), c.dt_s
    t = np.arange(1, t_f + 1, dtype=np.float32) * dt
    speed = rng.uniform(3.0, 12.0, size=(b, 1)).astype(np.float32)
    yaw_rate = rng.uniform(-0.1, 0.1, size=(b, 1)).astype(np.float32)
    heading = yaw_rate * t
    ego = np.zeros((b, t_f, 4), dtype=np.float32)
    # integrate the arc step by step (exact enough at 0.1 s)
    ego[..., c.channel("traj", "x")] = np.cumsum(speed * np.cos(heading) * dt, axis=1)
    ego[..., c.channel("traj", "y")] = np.cumsum(speed * np.sin(heading) * dt, axis=1)
    ego[..., c.channel("traj", "heading")] = heading
    ego[..., c.channel("traj", "v")] = speed
    agents = inputs["agents"]
    cur = agents[:, :, -1]
    ax, ay = c.channel("agent", "x"), c.channel("agent", "y")
    vx, vy = c.channel("agent", "vx"), c.channel("agent", "vy")
    fut = np.zeros((b, n_a, t_f, 3), dtype=np.float32)
    fut[..., 0] = cur[..., ax, None] + cur[..., vx, None] * t
    fut[..., 1] = cur[..., ay, None] + cur[..., vy, None] * t
    fut[..., 2] = np.arctan2(cur[..., vy], cur[..., vx])[..., None]
    valid_agent = inputs["agents_mask"].any(-1)
    interval = np.zeros((b, 2), dtype=np.int64)
    labels = np.zeros((b, n_a), dtype=np.uint8)
    for i in range(b):
        t_in = int(rng.integers(1, t_f // 2))
        interval[i] = (t_in, t_in + int(rng.integers(5, t_f // 2)))
        idx = np.flatnonzero(valid_agent[i])
        if idx.size:
            labels[i, idx[0]] = 1 + (i % 2)
    return {
        "gt_ego_future": ego,
        "gt_ego_future_mask": np.ones((b, t_f), dtype=np.uint8),
        "gt_agent_future": fut,
        "gt_agent_future_mask": (valid_agent[..., None] & np.ones((1, 1, t_f), dtype=bool)).astype(np.uint8),
        "scene_label": rng.integers(0, c.cap("N_SCENE"), size=b).astype(np.int64),
        "interaction_interval": interval,
        "interaction_labels": labels,
    }
