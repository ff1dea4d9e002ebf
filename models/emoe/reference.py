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
    return torch.stack(rotate_channels(v[..., 0], v[..., 1], c, s), dim=-1)


def rotate_channels(x: Tensor, y: Tensor, c: Tensor, s: Tensor) -> tuple[Tensor, Tensor]:
    """:func:`rotate` of the vector ``(x, y)`` given as two tensors."""
    return x * c - y * s, x * s + y * c


def _line_index(u: Tensor, r: int, spacing_m: float, origin_index: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Progress ``u [B, N]`` as a place on a line of ``r`` points: the fractional point index,
    the same held inside the line, the index of the point before it and the fraction past it."""
    pos = origin_index + u / spacing_m
    posc = pos.clamp(0.0, r - 1 - 1e-4)
    i0 = posc.floor()
    return pos, posc, i0.to(torch.int64), posc - i0


def _channel_rows(table: Tensor) -> Tensor:
    """``table [B, R, C]`` as ``[B * R, C]``: one row per entry, for :func:`_pick`."""
    b, r, c = table.shape
    return table.reshape(b * r, c)


def _pick(rows: Tensor, index: Tensor, per_batch: int) -> list[Tensor]:
    """The rows ``index [B, ...]`` (into each batch's ``per_batch`` rows) of ``rows [B *
    per_batch, C]`` (:func:`_channel_rows`), as one tensor shaped like ``index`` per channel:
    one row gather, then the channels laid side by side (a transpose). ONNX Runtime's
    element-wise ops run slowly on a broadcast over a last axis of 2 to 8 channels (one call per
    row), and a gather along the second axis copies element by element, so the decoding gathers
    rows and then works on channels side by side."""
    b = index.shape[0]
    offset = (torch.arange(b, device=index.device) * per_batch).reshape(b, *([1] * (index.dim() - 1)))
    got = rows[(index + offset).reshape(-1)].transpose(0, 1)  # [C, B * ...]
    return [g.reshape(index.shape) for g in got.unbind(0)]


def decode_channels(ref: Tensor, u: Tensor, w: Tensor, spacing_m: float, origin_index: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """:func:`decode` as four tensors shaped like ``u``: x, y and the unit direction's two
    components."""
    b, r = ref.shape[0], ref.shape[1]
    shape = u.shape
    pos, posc, i0, f = _line_index(u.reshape(b, -1), r, spacing_m, origin_index)
    # each segment's two end points (i0 <= R - 2), every channel in one gather
    seg = _channel_rows(torch.cat([ref[:, :-1], ref[:, 1:]], dim=-1))
    x0, y0, dx0, dy0, x1, y1, dx1, dy1 = _pick(seg, i0, r - 1)
    bx = x0 + f * (x1 - x0)
    by = y0 + f * (y1 - y0)
    dx = dx0 + f * (dx1 - dx0)
    dy = dy0 + f * (dy1 - dy0)
    n = torch.sqrt(dx * dx + dy * dy).clamp(min=1e-6)
    dx, dy = dx / n, dy / n
    beyond = (pos - posc) * spacing_m
    bx, by = bx + beyond * dx, by + beyond * dy
    ww = w.reshape(b, -1)
    x = bx + ww * -dy
    y = by + ww * dx
    return x.reshape(shape), y.reshape(shape), dx.reshape(shape), dy.reshape(shape)


def decode(ref: Tensor, u: Tensor, w: Tensor, spacing_m: float, origin_index: int) -> tuple[Tensor, Tensor]:
    """Points ``u`` metres along the line from its origin point and ``w`` to its left, ``u``,
    ``w`` [B, ...]: positions ``[B, ..., 2]`` and the line's unit direction there ``[B, ..., 2]``
    (ego frame). Beyond either end of the line it goes on straight."""
    x, y, dx, dy = decode_channels(ref, u, w, spacing_m, origin_index)
    return torch.stack([x, y], dim=-1), torch.stack([dx, dy], dim=-1)


def to_frenet(ref: Tensor, pts: Tensor, spacing_m: float, origin_index: int) -> Tensor:
    """``pts [B, N, 2]`` (ego frame) as ``(u, w)`` [B, N, 2] on the line: the nearest segment's
    foot point's arc position from the origin point, and the signed distance to the left."""
    return to_frenet_with_direction(ref, pts, spacing_m, origin_index)[0]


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


def line_curvature(ref: Tensor, spacing_m: float, half_window: int) -> Tensor:
    """``|kappa| [B, R]`` of the line: the heading change between the points ``half_window``
    before and after each point over the arc between them (the chord of their unit directions,
    ``2 asin(|d1 - d0| / 2)``, so no atan2), ends replicated."""
    d = ref[..., 2:4]
    d = d / d.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    r = ref.shape[1]
    h = half_window
    first = d[:, :1].expand(-1, h, -1)
    last = d[:, -1:].expand(-1, h, -1)
    padded = torch.cat([first, d, last], dim=1)
    ahead, behind = padded[:, 2 * h :], padded[:, : r]
    chord = (ahead - behind).norm(dim=-1)
    turn = 2.0 * torch.asin((0.5 * chord).clamp(0.0, 1.0))
    return turn / (2.0 * h * spacing_m)


def speed_envelope(ref: Tensor, mask: Tensor, spacing_m: float, origin_index: int, lat_accel_mps2: float,
                   decel_mps2: float, margin_m: float, half_window: int = 3) -> tuple[Tensor, Tensor]:
    """The highest speed a plan may have at each point of the line ``[B, R]`` and where it must
    stand ``u_stop [B]``: the curve's ``sqrt(a_lat / |kappa|)``, reached from further along
    braking at ``decel_mps2`` (a backward pass), and a comfortable stop ``margin_m`` before the
    route's end (:func:`route_end_progress`). Unrolled over the line's points in ONNX."""
    kappa = line_curvature(ref, spacing_m, half_window)
    v2 = lat_accel_mps2 / kappa.clamp(min=1e-4)  # the curve's limit, squared
    r = ref.shape[1]
    # reached braking from further along: v_i^2 <= min over j >= i of v_j^2 + 2 a (s_j - s_i), as
    # one [R, R] minimum (the backward pass in closed form: a few ops instead of R steps)
    idx = torch.arange(r, dtype=ref.dtype, device=ref.device)
    gap = (idx[None, :] - idx[:, None]) * spacing_m  # [i, j] = s_j - s_i
    reach = v2[:, None, :] + 2.0 * decel_mps2 * gap[None]
    reach = torch.where(gap[None] >= 0.0, reach, torch.full_like(reach, 1.0e9))
    v = torch.sqrt(reach.amin(dim=-1))
    u_stop = route_end_progress(mask, spacing_m, origin_index, margin_m)
    return torch.minimum(v, stop_speed(u_stop, r, spacing_m, origin_index, decel_mps2)), u_stop


def stop_speed(u_stop: Tensor, r: int, spacing_m: float, origin_index: int, decel_mps2: float) -> Tensor:
    """``[..., R]``: the highest speed at each point of the line from which a stop at ``u_stop
    [...]`` is reached braking at ``decel_mps2`` (0 at and past it, up to a root's epsilon)."""
    u_pts = (torch.arange(r, dtype=u_stop.dtype, device=u_stop.device) - origin_index) * spacing_m
    return torch.sqrt(2.0 * decel_mps2 * (u_stop.unsqueeze(-1) - u_pts).clamp(min=0.0) + 1e-4)


def to_frenet_with_direction(ref: Tensor, pts: Tensor, spacing_m: float, origin_index: int) -> tuple[Tensor, Tensor]:
    """:func:`to_frenet` and the line's unit direction at each foot point ``[B, N, 2]``
    (:func:`frenet_channels`, stacked)."""
    u, w, dx, dy = frenet_channels(ref, pts, spacing_m, origin_index)
    return torch.stack([u, w], dim=-1), torch.stack([dx, dy], dim=-1)


def frenet_channels(ref: Tensor, pts: Tensor, spacing_m: float, origin_index: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``pts [B, N, 2]`` on the line as four ``[B, N]`` tensors: ``u``, ``w`` (:func:`to_frenet`)
    and the line's unit direction at the foot point.

    The nearest segment is chosen on ``[B, N, R-1]`` distances written out from two matrix
    products (``|p - a - t d|^2 = |p - a|^2 - 2 t (p - a).d + t^2 |d|^2`` with ``(p - a).d =
    p.d - a.d``), not on ``[B, N, R-1, 2]`` differences: a broadcast over the point pairs'
    coordinates is the slow part of the graph in ONNX Runtime. The choice is then made again
    with the differences written out among its neighbours (the products round where ``p`` is
    far from the ego and near the line), and the foot point, ``u`` and ``w`` are computed on
    the chosen segment alone, channel by channel (:func:`_pick`)."""
    a, bb = ref[:, :-1, 0:2], ref[:, 1:, 0:2]
    d = bb - a
    len2 = (d * d).sum(-1).clamp(min=1e-9)  # [B, R-1]
    pa = torch.matmul(pts, a.transpose(1, 2))  # [B, N, R-1]: p.a
    pd = torch.matmul(pts, d.transpose(1, 2))  # p.d
    ad = (a * d).sum(-1)  # [B, R-1]
    aa = (a * a).sum(-1)
    pp = (pts * pts).sum(-1, keepdim=True)  # [B, N, 1]
    rel_d = pd - ad.unsqueeze(1)  # (p - a).d
    t = (rel_d / len2.unsqueeze(1)).clamp(0.0, 1.0)
    dist2 = pp - 2.0 * pa + aa.unsqueeze(1) - t * (2.0 * rel_d - t * len2.unsqueeze(1))
    # the products' rounding (|p|^2 and p.a are large where |p - a|^2 is small) is repaired by
    # choosing again, with the differences written out, among the chosen segment's neighbours
    offs = torch.arange(-2, 3, device=pts.device)
    jw = (dist2.argmin(-1).unsqueeze(1) + offs[None, :, None]).clamp(0, a.shape[1] - 1)  # [B, 5, N]
    ax, ay, dx, dy, lw = _pick(_channel_rows(torch.cat([a, d, len2.unsqueeze(-1)], dim=-1)), jw, a.shape[1])
    px, py = pts[..., 0].unsqueeze(1), pts[..., 1].unsqueeze(1)  # [B, 1, N]
    rx, ry = px - ax, py - ay
    tw = ((rx * dx + ry * dy) / lw).clamp(0.0, 1.0)
    ex, ey = rx - tw * dx, ry - tw * dy
    pick = (ex * ex + ey * ey).argmin(1, keepdim=True)  # [B, 1, N]
    j = torch.gather(jw, 1, pick).squeeze(1)
    tj, djx, djy, ajx, ajy = torch.gather(torch.stack([tw, dx, dy, ax, ay], dim=0), 2,
                                          pick.unsqueeze(0).expand(5, -1, -1, -1)).squeeze(2).unbind(0)
    fx, fy = ajx + tj * djx, ajy + tj * djy
    n = torch.sqrt(djx * djx + djy * djy).clamp(min=1e-6)
    djx, djy = djx / n, djy / n
    offx, offy = px[:, 0] - fx, py[:, 0] - fy
    w = djx * offy - djy * offx
    u = (j.to(pts.dtype) + tj - origin_index) * spacing_m
    return u, w, djx, djy


def yield_stop(ref: Tensor, knots: Tensor, w_plan: Tensor, u_start: Tensor, boxes: Tensor, velocity: Tensor, valid: Tensor,
               ego_size: Tensor, ego_speed: Tensor, spacing_m: float, origin_index: int, dt_s: float, horizon_s: float,
               gap_m: float, headway_s: float, lateral_margin_m: float, every: int = 5,
               yaw_rate: Tensor | None = None) -> Tensor:
    """Per mode ``[B, K]``: where along the line the mode must stand so as not to meet another
    road user on its path, else far beyond the line (PDM-Closed's leading-agent rule, for
    crossing, oncoming and leading agents alike).

    ``boxes [B, M, 6]`` (x, y, cos h, sin h, length, width; ego frame, box centres) and
    ``velocity [B, M, 2]`` are the others now, moved on at constant velocity and looked at
    every ``every`` steps up to ``horizon_s``, each projected onto the line with its extent
    beside and along it. A mode meets one at such a time when the mode's own (monotone,
    un-enveloped) progress ``knots [B, K, T]`` and offset ``w_plan [B, K, T]`` put the ego's box
    (``ego_size [B, 2]`` length, width) within ``lateral_margin_m`` beside it and within
    ``gap_m + headway_s * ego_speed`` behind it, up to its far end, the other being ahead of the
    ego's front now (``u_start [B]``). The stop is that gap short of the first such meeting.

    ``yaw_rate [B, M]`` (rad/s): the others move on along arcs at their turn rate now and their
    speed (constant turn rate), their boxes turning with them, instead of straight on; a car
    circling a roundabout or turning across a junction is then met where it will be.

    The tensors are laid out time first, the others last (``[B, S, K, M]``), so that no
    element-wise op broadcasts over a short last axis (slow in ONNX Runtime)."""
    b, k, t = knots.shape
    steps = [i for i in range(every - 1, t, every) if (i + 1) * dt_s <= horizon_s + 1e-6]
    n_t = len(steps)
    m = boxes.shape[1]
    # the others now (time 0, for "ahead") and at the sample times, projected in one call
    times = torch.tensor([0.0] + [(i + 1) * dt_s for i in steps], dtype=boxes.dtype, device=boxes.device)
    hc, hs = boxes[:, None, :, 2], boxes[:, None, :, 3]  # [B, 1, M]
    if yaw_rate is None:
        pts = boxes[:, None, :, 0:2] + velocity[:, None, :, :] * times[None, :, None, None]  # [B, 1 + S, M, 2]
    else:
        # p(t) = p0 + [[S, -C], [C, S]] v0 with S = sin(wt)/w, C = (1 - cos wt)/w (t and w t^2/2
        # as w -> 0); the heading turns by w t
        wt = yaw_rate[:, None, :] * times[None, :, None]  # [B, 1 + S, M]
        small = yaw_rate.abs()[:, None, :] < 1.0e-3
        w_safe = torch.where(small, torch.ones_like(wt), yaw_rate[:, None, :].expand_as(wt))
        tt = times[None, :, None].expand_as(wt)
        sn = torch.where(small, tt, torch.sin(wt) / w_safe)
        cs = torch.where(small, 0.5 * wt * tt, (1.0 - torch.cos(wt)) / w_safe)
        vx, vy = velocity[:, None, :, 0], velocity[:, None, :, 1]
        pts = boxes[:, None, :, 0:2] + torch.stack([sn * vx - cs * vy, cs * vx + sn * vy], dim=-1)
        cw, sw = torch.cos(wt), torch.sin(wt)
        hc, hs = hc * cw - hs * sw, hs * cw + hc * sw  # [B, 1 + S, M]
    uu, ww, dx, dy = frenet_channels(ref, pts.reshape(b, (n_t + 1) * m, 2), spacing_m, origin_index)
    uu, ww = uu.reshape(b, n_t + 1, m), ww.reshape(b, n_t + 1, m)
    dx, dy = dx.reshape(b, n_t + 1, m), dy.reshape(b, n_t + 1, m)
    cos_rel = (hc * dx + hs * dy).abs()
    sin_rel = (dx * hs - dy * hc).abs()
    length, width = boxes[:, None, :, 4], boxes[:, None, :, 5]
    along_all = 0.5 * (cos_rel * length + sin_rel * width)  # [B, 1 + S, M]
    beside = 0.5 * (sin_rel * length + cos_rel * width)[:, 1:]
    near_now = uu[:, 0] - along_all[:, 0]  # [B, M]: the other's near end now
    ua, wa, along = uu[:, 1:], ww[:, 1:], along_all[:, 1:]  # [B, S, M]
    half_len = 0.5 * ego_size[:, 0][:, None, None, None]
    half_wid = 0.5 * ego_size[:, 1][:, None, None, None]
    gap = gap_m + headway_s * ego_speed.clamp(min=0.0)[:, None, None, None]
    x = knots[..., steps].transpose(1, 2).unsqueeze(-1)  # [B, S, K, 1]
    wm = w_plan[..., steps].transpose(1, 2).unsqueeze(-1)
    ua_, wa_, along_, beside_ = ua.unsqueeze(2), wa.unsqueeze(2), along.unsqueeze(2), beside.unsqueeze(2)  # [B, S, 1, M]
    lateral = (wm - wa_).abs() < half_wid + beside_ + lateral_margin_m
    reaches = x + half_len + gap > ua_ - along_
    not_past = x - half_len < ua_ + along_
    # ahead of the ego's front *now*: a faster follower that constant velocity carries through
    # the ego and past it is not a road user to stand short of (it would be met from behind)
    ahead = near_now[:, None, None, :] > u_start[:, None, None, None] + half_len
    meet = lateral & reaches & not_past & ahead & valid[:, None, None, :]
    stop = ua_ - along_ - half_len - gap  # [B, S, 1, M] -> [B, S, K, M]
    big = torch.full_like(stop.expand_as(meet), 1.0e4)
    return torch.where(meet, stop.expand_as(meet), big).amin(dim=-1).amin(dim=1)


def _at(values: Tensor, u: Tensor, spacing_m: float, origin_index: int) -> Tensor:
    """``values [B, R]`` linearly interpolated at progress ``u [B, K]`` (ends held)."""
    _, _, i0, f = _line_index(u, values.shape[1], spacing_m, origin_index)
    v0 = torch.gather(values, 1, i0)
    v1 = torch.gather(values, 1, i0 + 1)
    return v0 + f * (v1 - v0)


def envelope_time(v_allowed: Tensor, spacing_m: float) -> Tensor:
    """``tau [B, R]``: seconds from the line's first point to each point driving at the allowed
    speed (:func:`speed_envelope`), with the speed's square linear between points (a constant
    acceleration per segment, the braking reach's own shape): ``2 spacing / (v_j + v_j+1)`` per
    segment, summed."""
    v = v_allowed.clamp(min=1.0e-3)
    seg = 2.0 * spacing_m / (v[:, 1:] + v[:, :-1])
    return torch.cat([torch.zeros_like(v[:, :1]), torch.cumsum(seg, dim=1)], dim=1)


def _time_at(tau: Tensor, v_allowed: Tensor, u: Tensor, spacing_m: float, origin_index: int) -> Tensor:
    """``tau`` at progress ``u [B, N]``: inside a segment the time at its constant acceleration
    (``2 d / (v_j + v(d))``); beyond the line's ends on at the end point's speed."""
    r = tau.shape[1]
    v = v_allowed.clamp(min=1.0e-3)
    pos, posc, i0, f = _line_index(u, r, spacing_m, origin_index)
    v0 = torch.gather(v, 1, i0)
    v1 = torch.gather(v, 1, i0 + 1)
    vd = torch.sqrt(v0 * v0 + f * (v1 * v1 - v0 * v0))
    inside = 2.0 * f * spacing_m / (v0 + vd)
    return torch.gather(tau, 1, i0) + inside + (pos - posc) * spacing_m / vd


def _progress_at_time(tau: Tensor, v_allowed: Tensor, y: Tensor, spacing_m: float, origin_index: int) -> Tensor:
    """The inverse of :func:`_time_at`: the progress ``[B, N]`` whose time is ``y [B, N]``."""
    r = tau.shape[1]
    v = v_allowed.clamp(min=1.0e-3)
    below = (tau.unsqueeze(1) <= y.unsqueeze(-1)).to(y.dtype).sum(-1)  # [B, N] points reached by then
    j = (below - 1.0).clamp(0.0, float(r - 2))
    ji = j.to(torch.int64)
    t0 = torch.gather(tau, 1, ji)
    span = torch.gather(tau, 1, ji + 1) - t0
    v0 = torch.gather(v, 1, ji)
    v1 = torch.gather(v, 1, ji + 1)
    e = (y - t0).clamp(min=0.0)
    e_in = torch.minimum(e, span)
    acc = (v1 - v0) / span.clamp(min=1.0e-9)
    d = v0 * e_in + 0.5 * acc * e_in * e_in + v1 * (e - e_in)  # past the last point: on at its speed
    return j * spacing_m + d - origin_index * spacing_m


def _scan(x: Tensor, op, fill: float, exclusive: bool = False) -> Tensor:
    """Running ``op`` (``torch.maximum`` or ``torch.minimum``) of ``x [..., T]`` along the last
    axis, in log2(T) shift-and-combine steps (Hillis-Steele), so the ONNX graph holds a few ops
    on [..., T] instead of a [..., T, T] triangle; ``exclusive``: of the entries before each."""
    t = x.shape[-1]
    pad = torch.full_like(x[..., :1], fill)
    if exclusive:
        x = torch.cat([pad, x[..., :-1]], dim=-1)
    shift = 1
    while shift < t:
        x = op(x, torch.cat([pad.expand(*x.shape[:-1], shift), x[..., :-shift]], dim=-1))
        shift *= 2
    return x


def monotone_progress(u: Tensor, u_start: Tensor) -> Tensor:
    """A plan's progress ``u [B, K, T]`` made monotone from the ego's own ``u_start [B]``: its
    running maximum."""
    return torch.maximum(_scan(u, torch.maximum, -1.0e9), u_start[:, None, None])


def envelope_progress(u: Tensor, speed: Tensor, u_start: Tensor, v_allowed: Tensor, u_stop: Tensor, dt_s: float,
                      spacing_m: float, origin_index: int, knots: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """Progress ``u [B, K, T]`` and speed ``speed [B, K, T]`` held inside the envelope: never
    faster along the line than the allowed speed (:func:`speed_envelope`), never backwards and
    never past ``u_stop`` (``u_start [B]``: the ego's own progress now). Returns the plan's own
    progress made monotone (the knots :func:`along_path` looks the path up by), the held
    progress and the held speed; a plan inside the envelope comes back unchanged, bit for bit.

    In closed form, without a recursion over the steps: with ``tau`` the time to each point at
    the allowed speed (:func:`envelope_time`) and ``a`` the monotone plan under the stop, the
    held progress at step ``i`` has the time ``min(tau(a_i), i dt + min(tau(x_0), min_(s < i)
    tau(a_s) - s dt))``: the plan's own place, or the farthest the envelope lets it get from any
    earlier place of the plan (a running minimum, then the inverse of ``tau``). ``knots``:
    ``monotone_progress(u, u_start)`` where the caller has it already."""
    b, k, t = u.shape
    big = 1.0e9
    steps = torch.arange(t, device=u.device)
    start = u_start[:, None, None]
    if knots is None:
        knots = monotone_progress(u, u_start)
    a = torch.minimum(knots, torch.maximum(u_stop[:, None, None], start))
    tau = envelope_time(v_allowed, spacing_m)
    ta = _time_at(tau, v_allowed, a.reshape(b, k * t), spacing_m, origin_index).reshape(b, k, t)
    t_start = _time_at(tau, v_allowed, u_start[:, None], spacing_m, origin_index)[:, :, None]  # [B, 1, 1]
    clock = (steps.to(u.dtype) + 1.0) * dt_s  # the time of step i
    earlier = _scan(ta - clock, torch.minimum, big, exclusive=True)  # min over s < i
    reach = clock + torch.minimum(t_start, earlier)
    capped = reach < ta
    reached = _progress_at_time(tau, v_allowed, reach.reshape(b, k * t), spacing_m, origin_index).reshape(b, k, t)
    held = torch.where(capped, torch.minimum(reached, a), a)
    v_cap = _at(v_allowed, held.reshape(b, k * t), spacing_m, origin_index).reshape(b, k, t)
    return knots, held, torch.minimum(speed, v_cap)


def along_path(knots: Tensor, values: Tensor, at: Tensor, u_start: Tensor, v_start: Tensor) -> Tensor:
    """A mode's ``values [B, K, T]`` or ``[B, K, T, C]`` (its offset, its heading change) looked
    up by progress: the value the mode had where its own progress ``knots [B, K, T]``
    (monotone) reached ``at [B, K, T]``, linearly between its steps, from ``(u_start [B],
    v_start [B] or [B, C])`` now; one search for every channel. So a re-timed plan keeps the
    path the network drew."""
    single = values.dim() == 3
    if single:
        values, v_start = values.unsqueeze(-1), v_start.unsqueeze(-1)
    b, k, t, c = values.shape
    x = torch.cat([u_start[:, None, None].expand(b, k, 1), knots], dim=-1)  # [B, K, T+1]
    y = torch.cat([v_start[:, None, None, :].expand(b, k, 1, c), values], dim=2)  # [B, K, T+1, C]
    below = (x.unsqueeze(-2) <= at.unsqueeze(-1)).to(at.dtype).sum(-1)  # [B, K, T] knots at or below
    i0 = (below - 1.0).clamp(0.0, float(t - 1)).to(torch.int64)
    # each step's interval (both knots, both values) as one row [B * K * T, 2 + 2C]: one row
    # gather instead of element gathers over an index expanded to the channels
    seg = torch.cat([x[..., :-1, None], x[..., 1:, None], y[:, :, :-1], y[:, :, 1:]], dim=-1).reshape(b * k * t, 2 + 2 * c)
    row = i0 + (torch.arange(b * k, device=i0.device) * t).reshape(b, k, 1)
    g = seg[row]  # [B, K, T, 2 + 2C]
    x0, x1, y0, y1 = g[..., 0], g[..., 1], g[..., 2 : 2 + c], g[..., 2 + c :]
    f = ((at - x0) / (x1 - x0).clamp(min=1e-6)).clamp(0.0, 1.0).unsqueeze(-1)
    out = y0 + f * (y1 - y0)
    return out[..., 0] if single else out
