"""Decoding along the route reference line (``reference_line`` input, ``ModelConfig.reference_decode``).

The tensorizer writes the route's centreline resampled by arc length: ``N_R`` points
``spacing_m`` apart, the ego's projection at ``origin_index`` (contract ``reference_line``), each
point (x, y, cos_d, sin_d) in the ego frame. With ``reference_decode`` the planning head regresses
every mode in the line's Frenet frame: ``u`` metres along the line from the ego's projection,
``w`` metres to its left, and a heading change ``alpha`` since now. :func:`decode` maps them
back to the ego frame, so a mode whose lateral offset stays at 0 follows the lane through every
curve and junction exactly; the network only learns where along it and how far beside it to
drive (PDM-Closed's centreline proposals and PLUTO's reference lines share the idea).

Everything here is differentiable in the regressed values and exports to ONNX with Gather,
Floor and Clip (no atan2: headings are rotated as unit vectors).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from .contract import Contract, load_contract


def reference_geometry(contract: Contract | None = None) -> tuple[float, int]:
    """``(spacing_m, origin_index)`` of the contract's reference line."""
    c = contract or load_contract()
    ref = c.raw["reference_line"]
    return float(ref["spacing_m"]), int(ref["origin_index"])


def origin_frame(ref: Tensor, origin_index: int) -> tuple[Tensor, Tensor, Tensor]:
    """The ego's Frenet start on the line: ``(u0, w0)`` [B] (the ego's offset from the origin
    point along and beside the line) and the line's unit direction there ``t0`` [B, 2]."""
    p = ref[:, origin_index, 0:2]
    t0 = ref[:, origin_index, 2:4]
    t0 = t0 / t0.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    rel = -p  # the ego is at the origin of its frame
    u0 = (rel * t0).sum(-1)
    w0 = t0[:, 0] * rel[:, 1] - t0[:, 1] * rel[:, 0]
    return u0, w0, t0


def rotate(v: Tensor, c: Tensor, s: Tensor) -> Tensor:
    """``v [..., 2]`` rotated by the angle whose cosine and sine are ``c``, ``s`` (broadcast)."""
    return torch.stack([v[..., 0] * c - v[..., 1] * s, v[..., 0] * s + v[..., 1] * c], dim=-1)


def decode(ref: Tensor, u: Tensor, w: Tensor, spacing_m: float, origin_index: int) -> tuple[Tensor, Tensor]:
    """Points ``u`` metres along the line from its origin point and ``w`` to its left, ``u``,
    ``w`` [B, ...]: positions ``[B, ..., 2]`` and the line's unit direction there ``[B, ..., 2]``
    (ego frame). Beyond either end of the line it goes on straight."""
    b, r = ref.shape[0], ref.shape[1]
    shape = u.shape
    pos = origin_index + u.reshape(b, -1) / spacing_m  # [B, N] fractional point index
    posc = pos.clamp(0.0, r - 1 - 1e-4)
    i0 = posc.floor()
    f = (posc - i0).unsqueeze(-1)
    i0 = i0.to(torch.int64)
    idx0 = i0.unsqueeze(-1).expand(-1, -1, 4)
    p0 = torch.gather(ref, 1, idx0)
    p1 = torch.gather(ref, 1, idx0 + 1)
    base = p0[..., 0:2] + f * (p1[..., 0:2] - p0[..., 0:2])
    d = p0[..., 2:4] + f * (p1[..., 2:4] - p0[..., 2:4])
    d = d / d.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    base = base + ((pos - posc) * spacing_m).unsqueeze(-1) * d
    normal = torch.stack([-d[..., 1], d[..., 0]], dim=-1)
    xy = base + w.reshape(b, -1).unsqueeze(-1) * normal
    return xy.reshape(*shape, 2), d.reshape(*shape, 2)


def to_frenet(ref: Tensor, pts: Tensor, spacing_m: float, origin_index: int) -> Tensor:
    """``pts [B, N, 2]`` (ego frame) as ``(u, w)`` [B, N, 2] on the line: the nearest segment's
    foot point's arc position from the origin point, and the signed distance to the left."""
    a, bb = ref[:, :-1, 0:2], ref[:, 1:, 0:2]  # [B, R-1, 2]
    d = bb - a
    len2 = (d * d).sum(-1).clamp(min=1e-9)  # [B, R-1]
    rel = pts.unsqueeze(2) - a.unsqueeze(1)  # [B, N, R-1, 2]
    t = ((rel * d.unsqueeze(1)).sum(-1) / len2.unsqueeze(1)).clamp(0.0, 1.0)
    foot = a.unsqueeze(1) + t.unsqueeze(-1) * d.unsqueeze(1)
    dist2 = ((pts.unsqueeze(2) - foot) ** 2).sum(-1)
    j = dist2.argmin(-1)  # [B, N]
    tj = torch.gather(t, 2, j.unsqueeze(-1)).squeeze(-1)
    dj = torch.gather(d, 1, j.unsqueeze(-1).expand(-1, -1, 2))
    fj = torch.gather(foot, 2, j[..., None, None].expand(-1, -1, 1, 2)).squeeze(2)
    dj = dj / dj.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    off = pts - fj
    w = dj[..., 0] * off[..., 1] - dj[..., 1] * off[..., 0]
    u = (j.to(pts.dtype) + tj - origin_index) * spacing_m
    return torch.stack([u, w], dim=-1)


def to_frenet_np(ref: np.ndarray, pts: np.ndarray, spacing_m: float, origin_index: int, chunk: int = 4096) -> np.ndarray:
    """:func:`to_frenet` for numpy arrays ``ref [S, R, 4]``, ``pts [S, 2]`` -> ``[S, 2]``, in chunks."""
    out = np.zeros((len(pts), 2), dtype=np.float64)
    for s in range(0, len(pts), chunk):
        r = torch.from_numpy(np.ascontiguousarray(ref[s : s + chunk], dtype=np.float32))
        p = torch.from_numpy(np.ascontiguousarray(pts[s : s + chunk], dtype=np.float32)).unsqueeze(1)
        out[s : s + chunk] = to_frenet(r, p, spacing_m, origin_index)[:, 0].double().numpy()
    return out


def route_end_progress(mask: Tensor, spacing_m: float, origin_index: int, margin_m: float) -> Tensor:
    """Where a plan along the line must stop ``[B]``: ``margin_m`` before the last point on a
    lane (``reference_mask`` 1) when the line runs on beyond it (the route and the map end
    ahead), measured like ``decode``'s ``u`` from the origin point. Without such an end in the
    line (lanes to its last point, or no lane at all) it is far beyond the line's reach."""
    r = mask.shape[1]
    m = (mask > 0).to(torch.float32)
    idx = torch.arange(r, dtype=torch.float32, device=mask.device)
    last = (m * idx).amax(dim=1)  # index of the last lane point (0 when none)
    has_end = (m.amax(dim=1) > 0) & (last < r - 1)
    end = (last - origin_index) * spacing_m - margin_m
    far = torch.full_like(end, 1.0e4)
    return torch.where(has_end, end, far)


def route_end_envelope(u: Tensor, speed: Tensor, u_start: Tensor, u_stop: Tensor, dt_s: float,
                       decel_mps2: float) -> tuple[Tensor, Tensor]:
    """Progress ``u [B, K, T]`` and speed ``speed [B, K, T]`` held inside a comfortable stop at
    ``u_stop [B]``: each step may advance at most ``sqrt(2 a d) * dt`` where ``d`` is the room left,
    so a plan that would run past the end of the route brakes at ``decel_mps2`` to stand there
    (``u_start [B]``: the ego's own progress now). A plan that stops short is unchanged; a plan
    already past the end stands still. Differentiable; unrolled over T in the ONNX graph."""
    stop = u_stop[:, None]
    prev = u_start[:, None].expand_as(u[..., 0])
    out = []
    for t in range(u.shape[-1]):
        room = (stop - prev).clamp(min=0.0)
        cap = prev + torch.sqrt(2.0 * decel_mps2 * room + 1e-4) * dt_s
        cap = torch.minimum(cap, torch.maximum(stop, prev))  # the root's epsilon never creeps past
        cur = torch.minimum(u[..., t], cap)
        out.append(cur)
        prev = cur
    held = torch.stack(out, dim=-1)
    room = (stop[..., None] - held).clamp(min=0.0)
    v_cap = torch.sqrt(2.0 * decel_mps2 * room + 1e-4)
    return held, torch.minimum(speed, v_cap)
