"""Training losses of the EMoE-Planner (paper section III-E, eqs. 7-12).

``total = w1 L_reg + w2 L_cls + w3 L_col + w4 L_pred + w5 L_router``

Targets are the dataset's tensors (docs/interfaces.md, "Training dataset"): ``gt_ego_future
[B, T_F, 4]`` (x, y, heading, v), ``gt_ego_future_mask [B, T_F]``, ``gt_agent_future
[B, N_A, T_F, 3]`` (x, y, heading), ``gt_agent_future_mask [B, N_A, T_F]``, ``scene_label [B]``,
``interaction_interval [B, 2]`` (t_in, t_out in 1..T_F, (0, 0) where none) and
``interaction_labels [B, N_A]`` (0 none, 1 ego overtakes, 2 ego yields).

Readings of the paper made explicit here:

- Eqs. 7-8, step weights: ``W_t = 1`` for ``t_in <= t <= t_out`` and ``W_t = exp(-k_R t)``
  otherwise, with t the future step index 1..T_F (t = 1 is 0.1 s ahead) and k_R = 0.02. A sample
  without an interval ((0, 0)) has ``W_t = exp(-k_R t)`` everywhere. The ``no_interaction``
  ablation uses uniform weights ``W_t = 1``.
- L_reg: L1 over the trajectory channels (x, y, cos h, sin h, v) of the assigned mode: with
  ``mode_assignment = "nearest"`` the mode nearest the ground truth (smallest mean L2 position
  error over valid steps), with ``"anchor"`` the mode whose anchor is nearest the ground truth's
  endpoint; ``sum_t W_t |.|_1 / sum_t W_t`` over
  valid steps.
- L_cls: cross-entropy of the mode scores towards that assigned mode.
- L_col: every mode's ego footprint (``ego_circles`` circles along the heading, covering the box
  ``ego_rear_overhang_m`` behind the reference point (default: half the ego's length, since
  the feeds' ego reference point is its box centre), sized by the ego's length/width input) against
  each agent's ground-truth future (``agent_circles`` circles from its length/width input):
  ``relu(r_ego + r_agent + margin - d)`` for the closest circle pair, summed over agents, averaged
  over modes and valid steps. Agents with an interaction label weigh ``interaction_agent_weight``.
  Only the ``collision_agents`` agents whose centres come nearest any mode are paired (exact while
  no more agents than that come within reach; 0 pairs every agent).
  Plus ``order_weight`` times the overtake/yield ordering term: inside the interaction interval
  the nearest mode's progress along its path may not lag behind the ground truth's where the ego
  overtakes, nor run ahead of it where the ego yields (one-sided L1 on arc length).
- L_pred: smooth L1 of (x, y, cos h, sin h) on valid agent steps (interacting agents weigh
  ``interaction_agent_weight``).
- L_router (eq. 12): cross-entropy of the router logits towards the scene label.
- L_da (not in the paper; PLUTO's drivable-area auxiliary loss in spirit): see
  :func:`drivable_area_loss`. ``total`` adds ``w6_drivable * L_da``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

from .config import LossConfig
from .contract import Contract, load_contract

TARGET_NAMES = (
    "gt_ego_future",
    "gt_ego_future_mask",
    "gt_agent_future",
    "gt_agent_future_mask",
    "scene_label",
    "interaction_interval",
    "interaction_labels",
)


def step_weights(interval: Tensor, num_steps: int, k_r: float, uniform: bool = False) -> Tensor:
    """``W [B, T]``: 1 inside ``[t_in, t_out]`` (1-based, inclusive), ``exp(-k_r t)`` elsewhere."""
    b = interval.shape[0]
    t = torch.arange(1, num_steps + 1, dtype=torch.float32, device=interval.device)
    if uniform:
        return torch.ones(b, num_steps, device=interval.device)
    t_in, t_out = interval[:, :1], interval[:, 1:]
    inside = (t >= t_in) & (t <= t_out) & (t_in > 0)
    return torch.where(inside, torch.ones_like(t).expand(b, -1), torch.exp(-k_r * t).expand(b, -1))


def heading_to_cos_sin(x: Tensor, heading_index: int) -> Tensor:
    h = x[..., heading_index]
    return torch.cat([x[..., :heading_index], h.cos().unsqueeze(-1), h.sin().unsqueeze(-1), x[..., heading_index + 1 :]], dim=-1)


def nearest_mode(traj_xy: Tensor, gt_xy: Tensor, mask: Tensor) -> Tensor:
    """Index of the mode with the smallest mean L2 position error over valid steps. ``traj_xy
    [B, K, T, 2]``, ``gt_xy [B, T, 2]``, ``mask [B, T]`` bool."""
    d = (traj_xy - gt_xy.unsqueeze(1)).norm(dim=-1)  # [B, K, T]
    m = mask.unsqueeze(1).to(d.dtype)
    return ((d * m).sum(-1) / m.sum(-1).clamp(min=1.0)).argmin(dim=-1)


def nearest_anchor(anchors: Tensor, gt_xy: Tensor, mask: Tensor) -> Tensor:
    """Index of the anchor (``[B, K, 2]``, the routed scene's G) nearest the ground truth's last
    valid position (``gt_xy [B, T, 2]``, ``mask [B, T]``)."""
    t = gt_xy.shape[1]
    last = (mask.to(torch.float32) * torch.arange(1, t + 1, device=gt_xy.device)).argmax(-1)  # [B]
    end = gt_xy[torch.arange(gt_xy.shape[0], device=gt_xy.device), last]  # [B, 2]
    return (anchors.to(end.dtype) - end[:, None]).norm(dim=-1).argmin(dim=-1)


def box_circles(xy: Tensor, cos_h: Tensor, sin_h: Tensor, length: Tensor, width: Tensor, n: int, back: Tensor) -> tuple[Tensor, Tensor]:
    """Centres ``[..., n, 2]`` and radius ``[...]`` of n circles covering a box of ``length`` x
    ``width`` whose rear edge is ``back`` behind ``xy`` along the heading."""
    i = torch.arange(n, dtype=xy.dtype, device=xy.device)
    along = -back.unsqueeze(-1) + (i + 0.5) * (length / n).unsqueeze(-1)  # [..., n]
    centres = xy.unsqueeze(-2) + along.unsqueeze(-1) * torch.stack([cos_h, sin_h], dim=-1).unsqueeze(-2)
    radius = torch.sqrt((length / (2 * n)) ** 2 + (width / 2) ** 2)
    return centres, radius


def arc_length(xy: Tensor) -> Tensor:
    """Cumulative path length from the origin (the ego at t = 0) over steps ``[..., T, 2]``."""
    start = torch.zeros_like(xy[..., :1, :])
    steps = torch.cat([start, xy], dim=-2).diff(dim=-2).norm(dim=-1)
    return steps.cumsum(dim=-1)


def box_corners(xy: Tensor, cos_h: Tensor, sin_h: Tensor, length: Tensor, width: Tensor) -> Tensor:
    """The four corners ``[..., 4, 2]`` of boxes centred on ``xy [..., 2]``."""
    d = torch.stack([cos_h, sin_h], dim=-1)
    n = torch.stack([-sin_h, cos_h], dim=-1)
    hl, hw = (length / 2).unsqueeze(-1), (width / 2).unsqueeze(-1)
    signs = ((1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0))
    return torch.stack([xy + sl * hl * d + sw * hw * n for sl, sw in signs], dim=-2)


def drivable_area_loss(
    xy: Tensor, cos_h: Tensor, sin_h: Tensor, inputs: dict[str, Tensor], cfg: LossConfig, contract: Contract | None = None
) -> tuple[Tensor, Tensor]:
    """How far the ego box leaves the lanes: ``(loss, outside)``.

    ``xy [B, K, T, 2]``, ``cos_h``/``sin_h [B, K, T]``: box centres of K trajectories per sample
    in the ego frame of the map input. The drivable area is the union of the sample's vehicle and
    bus lanes (``map_points`` of polylines with ``is_vehicle_lane`` or ``is_bus_lane``), each lane
    a chain of capsules around its centreline segments whose radius is the boundary offset on the
    side the point lies (``drivable_default_half_width_m`` where the lane has no boundary). For
    each checked step (every ``drivable_step_stride``-th up to ``drivable_horizon_steps``, centre
    within ``drivable_radius_m``) and corner, ``outside`` is ``min over segments of relu(d - r)``
    over the ``drivable_candidates`` segments whose midpoints are nearest the centre. ``loss`` is
    the mean over checked corners; ``outside [B, K, S, 4]`` is 0 where a step is not checked.
    """
    c = contract or load_contract()
    b, k, t = cos_h.shape
    steps = torch.arange(cfg.drivable_step_stride - 1, min(t, cfg.drivable_horizon_steps), cfg.drivable_step_stride, device=xy.device)
    xy, cos_h, sin_h = xy[:, :, steps], cos_h[:, :, steps], sin_h[:, :, steps]
    norm = torch.sqrt(cos_h.pow(2) + sin_h.pow(2)).clamp(min=1e-6)
    cos_h, sin_h = cos_h / norm, sin_h / norm
    s = steps.numel()
    ego = inputs["ego_state"].to(xy.dtype)
    length = ego[:, c.channel("ego", "length")].abs()[:, None, None].expand(b, k, s)
    width = ego[:, c.channel("ego", "width")].abs()[:, None, None].expand(b, k, s)
    corners = box_corners(xy, cos_h, sin_h, length, width)  # [B, K, S, 4, 2]

    mp = inputs["map_points"].to(xy.dtype)  # [B, M, P, C]
    pmask = inputs["map_points_mask"].to(torch.bool)
    attrs = inputs["map_attrs"].to(xy.dtype)
    lane = inputs["map_mask"].to(torch.bool) & (
        (attrs[..., c.channel("map_attr", "is_vehicle_lane")] > 0.5) | (attrs[..., c.channel("map_attr", "is_bus_lane")] > 0.5)
    )
    px, py = c.channel("map_point", "x"), c.channel("map_point", "y")
    pts = mp[..., [px, py]]
    left = mp[..., [c.channel("map_point", "left_dx"), c.channel("map_point", "left_dy")]].norm(dim=-1)
    right = mp[..., [c.channel("map_point", "right_dx"), c.channel("map_point", "right_dy")]].norm(dim=-1)
    fallback = cfg.drivable_default_half_width_m
    left = torch.where(left > 0.1, left, torch.full_like(left, fallback))
    right = torch.where(right > 0.1, right, torch.full_like(right, fallback))
    seg_a, seg_b = pts[:, :, :-1].flatten(1, 2), pts[:, :, 1:].flatten(1, 2)  # [B, G, 2]
    r_left = ((left[:, :, :-1] + left[:, :, 1:]) / 2).flatten(1)
    r_right = ((right[:, :, :-1] + right[:, :, 1:]) / 2).flatten(1)
    seg_ok = (pmask[:, :, :-1] & pmask[:, :, 1:] & lane[:, :, None]).flatten(1)  # [B, G]

    centre = xy.reshape(b, k * s, 2)
    n = min(cfg.drivable_candidates, seg_ok.shape[1])
    with torch.no_grad():
        mid = (seg_a + seg_b) / 2
        d2 = (centre[:, :, None] - mid[:, None]).pow(2).sum(-1)  # [B, KS, G]
        d2 = d2.masked_fill(~seg_ok[:, None], float("inf"))
        cand = d2.topk(n, dim=-1, largest=False).indices  # [B, KS, n]
        cand_ok = torch.gather(seg_ok[:, None].expand(-1, k * s, -1), 2, cand)
    def pick(v: Tensor) -> Tensor:  # [B, G(, 2)] -> [B, KS, n(, 2)]
        if v.ndim == 2:
            return torch.gather(v[:, None].expand(-1, k * s, -1), 2, cand)
        return torch.gather(v[:, None].expand(-1, k * s, -1, -1), 2, cand[..., None].expand(-1, -1, -1, 2))
    a, bb, rl, rr = pick(seg_a), pick(seg_b), pick(r_left), pick(r_right)
    p = corners.reshape(b, k * s, 4, 1, 2)
    a, bb, rl, rr, ok = a[:, :, None], bb[:, :, None], rl[:, :, None], rr[:, :, None], cand_ok[:, :, None]
    ab = bb - a
    ap = p - a
    u = ((ap * ab).sum(-1) / ab.pow(2).sum(-1).clamp(min=1e-6)).clamp(0.0, 1.0)
    d = (ap - u[..., None] * ab).norm(dim=-1)  # [B, KS, 4, n]
    cross = ab[..., 0] * ap[..., 1] - ab[..., 1] * ap[..., 0]
    out = F.relu(d - torch.where(cross > 0, rl, rr)).masked_fill(~ok, float("inf"))
    outside = out.amin(dim=-1)  # [B, KS, 4]
    checked = torch.isfinite(outside) & (centre.norm(dim=-1) <= cfg.drivable_radius_m)[..., None]
    outside = torch.where(checked, outside, torch.zeros_like(outside))
    loss = outside.sum() / checked.sum().clamp(min=1)
    return loss, outside.reshape(b, k, s, 4)


def compute_losses(
    out: dict[str, Tensor],
    inputs: dict[str, Tensor],
    targets: dict[str, Tensor],
    cfg: LossConfig,
    use_interaction: bool = True,
    contract: Contract | None = None,
) -> dict[str, Tensor]:
    """The weighted total and each term (all scalars). ``out`` is :class:`EMoEPlanner`'s dict."""
    c = contract or load_contract()
    missing = [n for n in TARGET_NAMES if n not in targets]
    if missing:
        raise KeyError(f"targets lack {missing}")
    hi = c.channel("traj", "heading")
    expanded = c.channel_names("traj")[:hi] + ["cos_h", "sin_h"] + c.channel_names("traj")[hi + 1 :]
    if expanded != c.channel_names("model_traj"):
        raise ValueError(f"{c.path}: traj channels {c.channel_names('traj')} with heading as cos/sin are not model_traj {c.channel_names('model_traj')}")
    traj, mode_logits, scene_logits, pred = out["trajectories"], out["mode_logits"], out["scene_logits"], out["predictions"]
    b, k, t_f, _ = traj.shape
    ego_mask = targets["gt_ego_future_mask"].to(torch.bool)
    gt_ego = heading_to_cos_sin(targets["gt_ego_future"].to(traj.dtype), c.channel("traj", "heading"))  # x y cos sin v
    w_t = step_weights(targets["interaction_interval"], t_f, cfg.k_r, uniform=not use_interaction)
    w_valid = w_t * ego_mask.to(w_t.dtype)

    ix = c.channel("model_traj", "x")
    if cfg.mode_assignment == "anchor":
        best = nearest_anchor(out["mode_anchors"], gt_ego[..., ix : ix + 2], ego_mask)
    else:
        best = nearest_mode(traj[..., ix : ix + 2], gt_ego[..., ix : ix + 2], ego_mask)
    best_traj = traj[torch.arange(b, device=traj.device), best]  # [B, T, 5]
    l1 = (best_traj - gt_ego).abs().sum(-1)  # [B, T]
    reg = ((l1 * w_valid).sum(-1) / w_valid.sum(-1).clamp(min=1e-6)).mean()
    cls = F.cross_entropy(mode_logits, best)

    # per-agent weights from the interaction labels
    labels = targets["interaction_labels"].to(torch.long)
    if use_interaction:
        agent_w = torch.where(labels > 0, torch.full_like(labels, 1, dtype=traj.dtype) * cfg.interaction_agent_weight, torch.ones_like(labels, dtype=traj.dtype))
    else:
        agent_w = torch.ones_like(labels, dtype=traj.dtype)

    # collision of every mode's ego footprint with the agents' ground-truth futures
    ego = inputs["ego_state"].to(traj.dtype)
    e_len, e_wid = ego[:, c.channel("ego", "length")], ego[:, c.channel("ego", "width")]
    ic, isn = c.channel("model_traj", "cos_h"), c.channel("model_traj", "sin_h")
    shape_bkt = (b, k, t_f)
    e_c, e_r = box_circles(
        traj[..., ix : ix + 2], traj[..., ic], traj[..., isn],
        e_len[:, None, None].expand(shape_bkt), e_wid[:, None, None].expand(shape_bkt), cfg.ego_circles,
        (e_len[:, None, None] / 2).expand(shape_bkt)
        if cfg.ego_rear_overhang_m is None
        else torch.full(shape_bkt, cfg.ego_rear_overhang_m, dtype=traj.dtype, device=traj.device),
    )  # [B, K, T, n, 2], [B, K, T]
    agents = inputs["agents"].to(traj.dtype)
    a_mask = inputs["agents_mask"].to(torch.bool)
    last = (a_mask.to(torch.float32) * torch.arange(1, a_mask.shape[-1] + 1, device=a_mask.device)).argmax(-1)
    current = torch.gather(agents, 2, last[..., None, None].expand(-1, -1, 1, agents.shape[-1])).squeeze(2)  # [B, N, C]
    a_len = current[..., c.channel("agent", "length")].abs()
    a_wid = current[..., c.channel("agent", "width")].abs()
    gt_a = targets["gt_agent_future"].to(traj.dtype)  # x y heading
    a_fut_mask = targets["gt_agent_future_mask"].to(torch.bool) & a_mask.any(-1, keepdim=True)
    a_head = gt_a[..., 2]
    shape_nt = a_head.shape  # [B, N, T]
    a_c, a_r = box_circles(
        gt_a[..., :2], a_head.cos(), a_head.sin(),
        a_len.unsqueeze(-1).expand(shape_nt), a_wid.unsqueeze(-1).expand(shape_nt), cfg.agent_circles,
        (a_len / 2).unsqueeze(-1).expand(shape_nt),
    )  # [B, N, T, m, 2], [B, N, T]
    pair_w = a_fut_mask.to(traj.dtype) * agent_w.unsqueeze(-1)  # [B, N, T]
    if cfg.collision_agents and cfg.collision_agents < a_c.shape[1]:
        # Only the agents that come closest to any mode can be reached: the penalty is zero at a
        # centre distance beyond both half-lengths plus both radii plus the margin, so keeping the
        # collision_agents nearest (by their closest valid centre distance to any mode at the
        # same step, no gradient) is exact whenever no more agents than that come within reach.
        with torch.no_grad():
            centre = (traj[..., ix : ix + 2].detach()[:, :, None] - gt_a[:, None, :, :, :2]).norm(dim=-1)  # [B, K, N, T]
            centre = centre.masked_fill(~a_fut_mask[:, None], float("inf"))
            keep = centre.amin(dim=(1, 3)).topk(cfg.collision_agents, dim=-1, largest=False).indices  # [B, M]
        a_c = torch.gather(a_c, 1, keep[:, :, None, None, None].expand(-1, -1, *a_c.shape[2:]))
        a_r = torch.gather(a_r, 1, keep[:, :, None].expand(-1, -1, a_r.shape[2]))
        pair_w = torch.gather(pair_w, 1, keep[:, :, None].expand(-1, -1, pair_w.shape[2]))
    # closest circle pair, one pair at a time: [B, K, N, T] tensors, never [B, K, N, T, n, m, 2]
    dist = None
    for i in range(e_c.shape[-2]):
        for j in range(a_c.shape[-2]):
            d = (e_c[:, :, None, :, i] - a_c[:, None, :, :, j]).norm(dim=-1)
            dist = d if dist is None else torch.minimum(dist, d)
    reach = e_r[:, :, None, :] + a_r[:, None, :, :] + cfg.collision_margin_m
    pen = F.relu(reach - dist) * pair_w[:, None]
    step_valid = ego_mask.to(traj.dtype)
    col = ((pen.sum(2) * step_valid[:, None]).sum(-1) / step_valid.sum(-1, keepdim=True).clamp(min=1.0)).mean()

    # overtake / yield ordering inside the interaction interval
    order = traj.new_zeros(())
    if use_interaction and cfg.order_weight > 0:
        t = torch.arange(1, t_f + 1, device=traj.device)
        iv = targets["interaction_interval"]
        inside = ((t >= iv[:, :1]) & (t <= iv[:, 1:]) & (iv[:, :1] > 0) & ego_mask).to(traj.dtype)
        s_pred = arc_length(best_traj[..., ix : ix + 2])
        s_gt = arc_length(gt_ego[..., ix : ix + 2])
        overtake = (labels == 1).any(-1, keepdim=True).to(traj.dtype)
        yields = (labels == 2).any(-1, keepdim=True).to(traj.dtype)
        o = overtake * F.relu(s_gt - s_pred) + yields * F.relu(s_pred - s_gt)
        order = ((o * inside).sum(-1) / inside.sum(-1).clamp(min=1.0)).mean()
    col_total = col + cfg.order_weight * order

    # prediction
    pc = c.channel("prediction", "cos_h")
    gt_pred = heading_to_cos_sin(gt_a, pc)  # x y cos sin
    sl1 = F.smooth_l1_loss(pred, gt_pred, reduction="none").sum(-1)  # [B, N, T]
    pw = a_fut_mask.to(traj.dtype) * agent_w.unsqueeze(-1)
    pred_loss = (sl1 * pw).sum() / pw.sum().clamp(min=1.0)

    router = F.cross_entropy(scene_logits, targets["scene_label"].to(torch.long))
    drivable = traj.new_zeros(())
    if cfg.w6_drivable > 0:
        drivable, _ = drivable_area_loss(traj[..., ix : ix + 2], traj[..., ic], traj[..., isn], inputs, cfg, c)
    total = (
        cfg.w1_regression * reg
        + cfg.w2_classification * cls
        + cfg.w3_collision * col_total
        + cfg.w4_prediction * pred_loss
        + cfg.w5_router * router
        + cfg.w6_drivable * drivable
    )
    return {
        "total": total,
        "regression": reg,
        "classification": cls,
        "collision": col,
        "order": order,
        "prediction": pred_loss,
        "router": router,
        "drivable": drivable,
        "best_mode": best,
    }
