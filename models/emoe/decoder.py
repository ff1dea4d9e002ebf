"""The EMoE decoder (paper section III-C/D): scene-specific mode queries (eq. 6), L_d decoder
layers whose feed-forward block is an explicit mixture of experts, the trajectory and score
heads, and the interaction-aware prediction decoder (section III-E).

- Explicit MoE: the experts' weights of a layer are stacked ``[E, ...]`` and the routed scene's
  slice is taken with ``index_select`` (an ONNX Gather): each sample runs exactly one expert's
  weights, expert k of every layer serves scene k; no weighted sum over experts.
- Eq. 6: ``Q_mode = Q_learnable[K_a, D] + FoPE(G[scene])`` with the anchor buffer
  ``G[N_scene, K_a, 2]`` (ego-frame endpoints, m). Until training fills G with the k-means of
  ground-truth endpoints per scene, it holds :func:`placeholder_anchors`, a deterministic grid.
- Time parameterisation (``trajectory_basis_degree``): 0 regresses every future step on its own
  (the paper's MLP head); n > 0 regresses the control points of a degree-n Bezier curve per
  channel (:func:`bezier_basis`), positions starting at the current position, and the ego speed
  is the curve's analytic speed: independent per-step outputs jitter from step to step (apparent
  speeds between consecutive points swing by metres per second), a low-degree curve cannot.
- Prediction decoder ("planning-first"): agent tokens cross-attend to the final ego mode queries
  before regressing each agent's future; the ``use_interaction = False`` ablation drops that
  cross-attention.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from . import reference as refline
from .config import ModelConfig
from .contract import Contract
from .layers import FourierEmbedding, Mlp, MultiHeadAttention

# turn of each scene's typical path (rad, counter-clockwise) for the placeholder anchors
_PLACEHOLDER_TURN = {
    "left_turn_junction": math.pi / 2,
    "straight_junction": 0.0,
    "right_turn_junction": -math.pi / 2,
    "straight": 0.0,
    "roundabout": math.pi / 4,
    "u_turn": math.pi,
    "other": 0.0,
}


def placeholder_anchors(scenes: list[str], num_anchors: int) -> Tensor:
    """Deterministic placeholder for G: per scene, endpoints of circular arcs of lengths 10..80 m
    turning by the scene's typical angle, each shifted laterally by -3, -1, 1, 3 m."""
    offsets = [-3.0, -1.0, 1.0, 3.0]
    rows = math.ceil(num_anchors / len(offsets))
    lengths = [10.0 + 70.0 * i / max(rows - 1, 1) for i in range(rows)]
    g = torch.zeros(len(scenes), num_anchors, 2)
    for s, name in enumerate(scenes):
        turn = _PLACEHOLDER_TURN.get(name, 0.0)
        for k in range(num_anchors):
            length, off = lengths[k // len(offsets)], offsets[k % len(offsets)]
            chord = length if turn == 0.0 else 2.0 * length * math.sin(turn / 2) / turn
            x, y = chord * math.cos(turn / 2), chord * math.sin(turn / 2)
            g[s, k, 0] = x - off * math.sin(turn)
            g[s, k, 1] = y + off * math.cos(turn)
    return g


def bezier_basis(num_steps: int, degree: int, dt_s: float) -> tuple[Tensor, Tensor]:
    """Bernstein basis of a degree-n Bezier curve sampled at the future steps t = 1..T
    (``tau = t / T``): ``B [T, n+1]`` and its time derivative ``dB [T, n+1]`` in 1/s, so that
    ``B @ c`` is the curve and ``dB @ c`` its velocity for control points ``c [n+1, C]``. At
    ``tau = 0`` (now) the curve is at ``c[0]``."""
    n = degree
    tau = torch.arange(1, num_steps + 1, dtype=torch.float64) / num_steps

    def bern(j: int, m: int) -> Tensor:
        if j < 0 or j > m:
            return torch.zeros_like(tau)
        return math.comb(m, j) * tau**j * (1 - tau) ** (m - j)

    b = torch.stack([bern(j, n) for j in range(n + 1)], dim=1)
    db = torch.stack([n * (bern(j - 1, n - 1) - bern(j, n - 1)) for j in range(n + 1)], dim=1)
    return b.float(), (db / (num_steps * dt_s)).float()


class CurveHead(nn.Module):
    """Control points of a Bezier curve per output channel, from a token ``[..., D]``.

    ``channels`` raw channels (positions and speeds in units of ``scale``, the angle at
    ``angle_index`` in radians). The position channels ``xy_index, xy_index + 1`` start at 0 (the
    current position); with ``zero_start_angle`` the angle starts at 0 too (the ego frame's
    heading). Given ``start_velocity [..., 2]`` (m/s), the curve leaves with exactly that
    velocity (``c1 = c0 + v0 T dt / n``) and the head regresses the second differences of the
    control polygon, so that zero outputs drive on at constant velocity: the plan continues the
    vehicle's current motion instead of guessing it (the state dropout hides the speed from the
    encoder in most training samples, not from this kinematic start). ``forward`` returns
    ``(values [..., T, channels], xy_velocity [..., T, 2])`` with velocities in m/s."""

    def __init__(self, d_model: int, hidden: int, num_steps: int, degree: int, dt_s: float,
                 channels: int, angle_index: int, xy_index: int, scale: float, zero_start_angle: bool = False):
        super().__init__()
        self.channels = channels
        self.xy_index = xy_index
        self.degree = degree
        self.horizon_s = num_steps * dt_s
        self.mlp = Mlp(d_model, hidden, (degree + 1) * channels)
        b, db = bezier_basis(num_steps, degree, dt_s)
        self.register_buffer("basis", b, persistent=False)
        self.register_buffer("basis_dt", db[:, 1:], persistent=False)
        coef_scale = _head_scale(channels, angle_index, scale).expand(degree + 1, -1).clone()
        coef_scale[0, xy_index : xy_index + 2] = 0.0  # positions start where the agent is now
        if zero_start_angle:
            coef_scale[0, angle_index] = 0.0
        self.register_buffer("coef_scale", coef_scale, persistent=False)

    def forward(self, x: Tensor, start_velocity: Tensor | None = None) -> tuple[Tensor, Tensor]:
        coef = self.mlp(x).reshape(*x.shape[:-1], self.basis.shape[1], self.channels) * self.coef_scale
        i = self.xy_index
        if start_velocity is not None:
            # The control polygon of the positions from its second differences: the head's
            # outputs at rows 2..n are the changes of the polygon's step (an output of 0 keeps
            # the velocity), the first step is the current velocity, B'(0) = n (c1 - c0) / horizon.
            d1 = (start_velocity * (self.horizon_s / self.degree)).unsqueeze(-2)  # [..., 1, 2]
            d1 = d1.expand(*coef.shape[:-2], 1, 2)
            steps = torch.cat([d1, d1 + torch.cumsum(coef[..., 2:, i : i + 2], dim=-2)], dim=-2)  # [..., n, 2]
            xy = torch.cat([torch.zeros_like(d1), torch.cumsum(steps, dim=-2)], dim=-2)  # [..., n+1, 2]
            coef = torch.cat([coef[..., :i], xy, coef[..., i + 2 :]], dim=-1)
        values = torch.matmul(self.basis, coef)  # [..., T, C]
        velocity = torch.matmul(self.basis_dt, coef[..., 1:, i : i + 2])  # c[0] of positions is 0
        return values, velocity


class ExpertFFN(nn.Module):
    """Stacked experts ``W1[E, D, H]``, ``W2[E, H, D]``; ``forward(x, scene)`` uses only expert
    ``scene[b]`` for sample b."""

    def __init__(self, num_experts: int, d_model: int, hidden: int, dropout: float):
        super().__init__()
        bound1, bound2 = 1.0 / math.sqrt(d_model), 1.0 / math.sqrt(hidden)
        self.w1 = nn.Parameter(torch.empty(num_experts, d_model, hidden).uniform_(-bound1, bound1))
        self.b1 = nn.Parameter(torch.empty(num_experts, hidden).uniform_(-bound1, bound1))
        self.w2 = nn.Parameter(torch.empty(num_experts, hidden, d_model).uniform_(-bound2, bound2))
        self.b2 = nn.Parameter(torch.empty(num_experts, d_model).uniform_(-bound2, bound2))
        self.act = nn.GELU()
        self.drop = nn.Dropout(dropout)

    def forward(self, x: Tensor, scene: Tensor) -> Tensor:
        w1 = self.w1.index_select(0, scene)  # [B, D, H]: one expert per sample
        b1 = self.b1.index_select(0, scene).unsqueeze(1)
        w2 = self.w2.index_select(0, scene)
        b2 = self.b2.index_select(0, scene).unsqueeze(1)
        h = self.drop(self.act(torch.matmul(x, w1) + b1))
        return torch.matmul(h, w2) + b2


class SharedFFN(nn.Module):
    """The ``use_emoe = False`` ablation: one FFN for every scene."""

    def __init__(self, d_model: int, hidden: int, dropout: float):
        super().__init__()
        self.mlp = Mlp(d_model, hidden, d_model, dropout)

    def forward(self, x: Tensor, scene: Tensor) -> Tensor:
        return self.mlp(x)


class DecoderLayer(nn.Module):
    """Pre-norm: self-attention among modes, cross-attention to the scene encoding, (E)MoE FFN."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.self_attn = MultiHeadAttention(d, cfg.num_heads, cfg.dropout)
        self.cross_attn = MultiHeadAttention(d, cfg.num_heads, cfg.dropout)
        if cfg.use_emoe:
            self.ffn: nn.Module = ExpertFFN(cfg.num_experts, d, cfg.expert_hidden, cfg.dropout)
        else:
            self.ffn = SharedFFN(d, cfg.expert_hidden, cfg.dropout)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, q: Tensor, memory: Tensor, memory_mask: Tensor, scene: Tensor) -> Tensor:
        h = self.norm1(q)
        q = q + self.drop(self.self_attn(h, h))
        q = q + self.drop(self.cross_attn(self.norm2(q), memory, memory_mask))
        return q + self.drop(self.ffn(self.norm3(q), scene))


def _head_scale(channels: int, angle_index: int, scale: float) -> Tensor:
    """Per-channel factor of a head's raw output: ``scale`` for positions and speeds, 1 for the
    heading angle (radians)."""
    s = torch.full((channels,), float(scale))
    s[angle_index] = 1.0
    return s


def _heading_from_angle(x: Tensor, cos_index: int) -> Tensor:
    """The head regresses a heading angle at ``cos_index``; expand it to (cos, sin) there.

    An angle keeps the output's cos/sin exactly unit and well conditioned (normalising a
    regressed (cos, sin) pair amplifies rounding wherever the pair is short)."""
    a = x[..., cos_index]
    return torch.cat([x[..., :cos_index], a.cos().unsqueeze(-1), a.sin().unsqueeze(-1), x[..., cos_index + 1 :]], dim=-1)


class PlanningDecoder(nn.Module):
    """Scene-specific queries (eq. 6) through L_d EMoE layers; per mode a trajectory of T_F steps
    of (x, y, cos h, sin h, v) (the contract's ``model_traj`` table) and a score."""

    def __init__(self, cfg: ModelConfig, scenes: list[str], traj_channels: int, cos_index: int,
                 xy_index: int = 0, v_index: int | None = None, dt_s: float = 0.1, contract: Contract | None = None):
        super().__init__()
        self.cfg = cfg
        self.reference_decode = bool(cfg.reference_decode)
        self.dt_s = dt_s
        self.ref_spacing_m, self.ref_origin = refline.reference_geometry(contract) if self.reference_decode else (2.0, 0)
        d = cfg.d_model
        self.traj_channels = traj_channels
        self.cos_index = cos_index
        self.xy_index = xy_index
        self.v_index = traj_channels - 1 if v_index is None else v_index
        self.query = nn.Parameter(torch.randn(cfg.num_anchors, d) * 0.02)
        self.register_buffer("anchors", placeholder_anchors(scenes, cfg.num_anchors))
        self.anchor_embed = FourierEmbedding(2, d, cfg.fourier_bands) if cfg.use_scene_query else None
        self.layers = nn.ModuleList([DecoderLayer(cfg) for _ in range(cfg.decoder_layers)])
        self.norm = nn.LayerNorm(d)
        if cfg.trajectory_basis_degree:
            # curves of (x, y, angle); the speed is the curve's own (the raw v index drops out)
            self.curve: CurveHead | None = CurveHead(
                d, 2 * d, cfg.future_steps, cfg.trajectory_basis_degree, dt_s, 3, 2, 0, cfg.output_scale,
                zero_start_angle=True,
            )
        else:
            self.curve = None
            self.traj_head = Mlp(d, 2 * d, cfg.future_steps * (traj_channels - 1))  # (cos, sin) from one angle
            self.register_buffer("traj_scale", _head_scale(traj_channels - 1, cos_index, cfg.output_scale), persistent=False)
        # the trajectory features: every 10th step (1 s apart), (x, y, cos h, sin h, v)
        self.score_steps = list(range(9, cfg.future_steps, 10)) if cfg.score_trajectory_features else []
        feat = len(self.score_steps) * traj_channels
        self.score_head = Mlp(d + feat, d, 1)
        # per scene: the largest offset beside the line a mode may take (no weights; 1e4 = none)
        lim = [float(cfg.lateral_limit_m.get(name, 1.0e4)) for name in scenes]
        self.lateral_limited = bool(cfg.lateral_limit_m)
        self.register_buffer("lateral_limit", torch.tensor(lim, dtype=torch.float32), persistent=False)
        # per scene: whether the modes yield there (yield_scenes; none named: every scene)
        on = [1.0 if not cfg.yield_scenes or name in cfg.yield_scenes else 0.0 for name in scenes]
        self.yield_everywhere = all(on)
        self.register_buffer("yield_on", torch.tensor(on, dtype=torch.float32), persistent=False)
        if feat:
            unit = torch.ones(traj_channels)
            unit[[xy_index, xy_index + 1, self.v_index]] = 1.0 / cfg.output_scale  # metres, m/s in the heads' unit
            self.register_buffer("score_feature_scale", unit, persistent=False)

    def mode_queries(self, scene: Tensor) -> Tensor:
        b = scene.shape[0]
        q = self.query.unsqueeze(0).expand(b, -1, -1)
        if self.anchor_embed is not None:
            q = q + self.anchor_embed(self.anchors.index_select(0, scene))
        return q

    def _along_line(self, reference: Tensor, u: Tensor, w: Tensor, a: Tensor, speed: Tensor, c0: Tensor, s0: Tensor) -> Tensor:
        """The trajectory [B, K, T, C] of modes given along the line: progress ``u``, offset ``w``,
        heading change ``a`` since now, ``speed [B, K, T, 1]``; ``(c0, s0)`` the line's direction
        at the ego."""
        x, y, dx, dy = refline.decode_channels(reference, u, w, self.ref_spacing_m, self.ref_origin)
        # heading = change since now + (line direction there - line direction at the ego)
        rx, ry = refline.rotate_channels(dx, dy, c0[:, None, None], -s0[:, None, None])  # [B, K, T] each
        ca, sa = a.cos(), a.sin()
        cos_h = ca * rx - sa * ry
        sin_h = sa * rx + ca * ry
        ch = {self.xy_index: x.unsqueeze(-1), self.xy_index + 1: y.unsqueeze(-1), self.cos_index: cos_h.unsqueeze(-1),
              self.cos_index + 1: sin_h.unsqueeze(-1), self.v_index: speed}
        return torch.cat([ch[i] for i in range(self.traj_channels)], dim=-1)

    def forward(self, memory: Tensor, memory_mask: Tensor, scene: Tensor, start_velocity: Tensor | None = None,
                reference: Tensor | None = None, reference_mask: Tensor | None = None,
                others: tuple[Tensor, ...] | None = None,
                speed_cap: Tensor | None = None, lane_limit: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """``start_velocity [B, 2]``: the ego's current (vx, vy) in its frame, m/s; the curve head
        (``trajectory_basis_degree > 0``) starts every mode with it; the per-step head ignores it.
        ``reference [B, N_R, 4]``: the route reference line; given (with ``reference_decode``),
        the curves are regressed in its Frenet frame and mapped back (``reference.py``).
        ``reference_mask [B, N_R]`` (with ``speed_envelope``): every mode is held inside a
        speed envelope (curves, the route's end). ``others`` (with ``yield_to_agents``): the other
        road users now, ``(boxes [B, M, 6], velocity [B, M, 2], valid [B, M], ego size [B, 2])``
        (``reference.yield_stop``): every mode also stands short of the first it would meet; with
        the cruise floor a fifth entry, their turn rates ``[B, M]``, for the floor's look ahead.
        ``speed_cap [B]`` (with ``speed_envelope``): no mode faster along the line, m/s.
        ``lane_limit [B]``: the speed limit of the ego's route lane (a large number where none is
        known), the cruise floor's target."""
        q = self.mode_queries(scene)
        for layer in self.layers:
            q = layer(q, memory, memory_mask, scene)
        q = self.norm(q)
        b, k, _ = q.shape
        score_points: Tensor | None = None  # what the score head reads (its steps), when not the output's own
        if self.curve is not None and reference is not None:
            u0, w0, t0 = refline.origin_frame(reference, self.ref_origin)
            c0, s0 = t0[:, 0], t0[:, 1]
            v0 = None
            if start_velocity is not None:
                # the current velocity in the line's frame at the ego: rotated by minus its direction
                v_line = refline.rotate(start_velocity, c0, -s0)
                v0 = v_line.unsqueeze(1).expand(b, k, 2)
            uwa, vel = self.curve(q, v0)  # [B, K, T, 3] (u, w, heading change), [B, K, T, 2]
            u = uwa[..., 0] + u0[:, None, None]
            w = uwa[..., 1] + w0[:, None, None]
            a = uwa[..., 2]
            speed = torch.sqrt((vel * vel).sum(-1, keepdim=True) + 1e-6)
            enveloped = reference_mask is not None and self.cfg.speed_envelope
            if self.lateral_limited or enveloped:
                # the options below replace the modes as regressed; only the score head reads
                # those, at its own steps (the same points as decoding all steps, fewer ops)
                if self.score_steps:
                    at = self.score_steps
                    score_points = self._along_line(reference, u[..., at], w[..., at], a[..., at], speed[..., at, :], c0, s0)
            else:
                traj = self._along_line(reference, u, w, a, speed, c0, s0)
            if self.lateral_limited:
                # held within the scene's bound beside the line (or the ego's own offset now),
                # parallel to the line where held; the score head reads the mode as regressed
                limit = self.lateral_limit.index_select(0, scene)[:, None, None]
                if self.cfg.lateral_return_mps > 0.0:
                    # the offset now, where beyond the bound, shrinking back to it over the horizon
                    t_s = torch.arange(1, w.shape[-1] + 1, dtype=w.dtype, device=w.device) * self.dt_s
                    own = (w0.abs()[:, None, None] - self.cfg.lateral_return_mps * t_s[None, None, :])
                    bound = torch.maximum(limit, own)
                else:
                    bound = torch.maximum(limit, w0.abs()[:, None, None])
                inside = w.abs() <= bound
                w = torch.minimum(torch.maximum(w, -bound), bound)
                # parallel to the line: the heading change that turns the ego's heading into the
                # line's direction at the ego (``a`` is a change since now; the line's own turning
                # is added in _along_line), not 0, which would keep the ego's heading now and
                # drive a held mode off at the angle the ego has to the line
                a_par = torch.where(c0 >= 0.0, torch.asin(s0.clamp(-1.0, 1.0)),
                                    torch.sign(s0) * math.pi - torch.asin(s0.clamp(-1.0, 1.0)))
                if self.cfg.held_heading_parallel:
                    # every point of a bounded mode parallel to the line, inside the bound too: a
                    # mode within 5 cm of the line kept the network's heading change, up to
                    # 0.1 rad off the line in turns, and the tracker's rear-axle point (the box
                    # centre moved back along that heading) then lay 0.15 m beside the line
                    a = a_par[:, None, None].expand_as(a)
                else:
                    a = torch.where(inside, a, a_par[:, None, None].expand_as(a))
                if not enveloped:
                    traj = self._along_line(reference, u, w, a, speed, c0, s0)
            if enveloped:
                # the same path, re-timed inside the envelope; the score head reads the mode as
                # regressed (it was trained on those), so the envelope changes no mode's score
                c = self.cfg
                if c.start_floor_below_mps > 0.0:
                    # a slow ego: each mode at least as far as a start at start_floor_accel_mps2
                    # from rest, up to its own 8-s progress (the network's modes from a
                    # standstill stand for seconds before they go, and stand again at the next
                    # replan)
                    ego_v = start_velocity.norm(dim=-1) if start_velocity is not None else torch.zeros_like(u0)
                    t_s = torch.arange(1, u.shape[-1] + 1, dtype=u.dtype, device=u.device)[None, None, :] * self.dt_s
                    go = (refline.monotone_progress(u, u0)[..., -1:] - u0[:, None, None]).clamp(min=0.0)
                    floor = u0[:, None, None] + torch.minimum(go, 0.5 * c.start_floor_accel_mps2 * t_s * t_s)
                    slow = (ego_v < c.start_floor_below_mps)[:, None, None]
                    u = torch.where(slow, torch.maximum(u, floor), u)
                if c.cruise_floor_accel_mps2 > 0.0:
                    # every mode never slower along the line than a drive from the ego's speed
                    # now up to the lane's limit (the speed now held where none is known): its
                    # speed is the larger of its own and the floor's at each step, so a mode
                    # that slows below the floor runs on from where it is, with no jump in speed;
                    # past the mode's own end the path runs on along the line (the offset is
                    # looked up by step)
                    ego_v = start_velocity.norm(dim=-1) if start_velocity is not None else torch.zeros_like(u0)
                    target = ego_v
                    if lane_limit is not None:
                        target = torch.where(lane_limit < 1.0e8, lane_limit * c.cruise_floor_speed_factor, ego_v)
                    t_s = torch.arange(1, u.shape[-1] + 1, dtype=u.dtype, device=u.device)[None, :] * self.dt_s
                    v_f = torch.minimum(ego_v[:, None] + c.cruise_floor_accel_mps2 * t_s, target[:, None])[:, None, :]  # [B, 1, T]
                    with_now = torch.cat([u0[:, None, None].expand(b, k, 1), u], dim=-1)
                    v_own = (with_now[..., 1:] - with_now[..., :-1]) / self.dt_s
                    u_f = u0[:, None, None] + torch.cumsum(torch.maximum(v_own, v_f) * self.dt_s, dim=-1)
                    floored = torch.ones_like(u_f[..., 0], dtype=torch.bool)  # [B, K]
                    if others is not None and c.cruise_floor_clear_s > 0.0:
                        # only where the floored drive meets no road user on its path: where one
                        # is, the network's own (slower) mode stands
                        boxes, velocity, valid, ego_size, yaw_rate = others
                        meet_f = refline.yield_stop(reference, refline.monotone_progress(u_f, u0), w, u0, boxes, velocity,
                                                    valid, ego_size, ego_v, self.ref_spacing_m, self.ref_origin, self.dt_s,
                                                    c.cruise_floor_clear_s, c.yield_gap_m, c.cruise_floor_headway_s,
                                                    c.cruise_floor_margin_m, yaw_rate=yaw_rate)
                        floored = meet_f > 1.0e3
                    u = torch.where(floored[:, :, None], u_f, u)
                    # a floored mode's speed is its progress's own, so that it never jumps where
                    # the floor takes over from the network's speed
                    speed = torch.where(floored[:, :, None, None], torch.maximum(v_own, v_f).unsqueeze(-1), speed)
                v_allowed, u_stop = refline.speed_envelope(reference, reference_mask, self.ref_spacing_m, self.ref_origin,
                                                           c.envelope_lat_accel_mps2, c.envelope_decel_mps2, c.route_end_margin_m)
                if speed_cap is not None:
                    v_allowed = torch.minimum(v_allowed, speed_cap[:, None])
                if others is not None and c.yield_to_agents:
                    # a stop per mode, short of the first road user it would meet
                    boxes, velocity, valid, ego_size = others[:4]
                    ego_speed = start_velocity.norm(dim=-1) if start_velocity is not None else torch.zeros_like(u0)
                    knots = refline.monotone_progress(u, u0)
                    meet = refline.yield_stop(reference, knots, w, u0, boxes, velocity, valid, ego_size, ego_speed,
                                              self.ref_spacing_m, self.ref_origin, self.dt_s, c.yield_horizon_s,
                                              c.yield_gap_m, c.yield_headway_s, c.yield_lateral_margin_m)
                    if not self.yield_everywhere:  # not in the routed scene: no yield stop
                        meet = torch.where(self.yield_on.index_select(0, scene)[:, None] > 0.5, meet, torch.full_like(meet, 1.0e4))
                    stop_k = torch.minimum(u_stop[:, None], meet)  # [B, K]
                    r = reference.shape[1]
                    v_k = torch.minimum(v_allowed[:, None, :], refline.stop_speed(meet, r, self.ref_spacing_m, self.ref_origin,
                                                                                  c.yield_decel_mps2))
                    t = u.shape[-1]
                    flat = lambda x: x.reshape(b * k, 1, t)  # noqa: E731 -- one plan per row
                    _, held, v_held = refline.envelope_progress(
                        flat(u), flat(speed[..., 0]), u0[:, None].expand(b, k).reshape(b * k), v_k.reshape(b * k, r),
                        stop_k.reshape(b * k), self.dt_s, self.ref_spacing_m, self.ref_origin, knots=flat(knots))
                    held, v_held = held.reshape(b, k, t), v_held.reshape(b, k, t)
                else:
                    knots, held, v_held = refline.envelope_progress(u, speed[..., 0], u0, v_allowed, u_stop, self.dt_s,
                                                                    self.ref_spacing_m, self.ref_origin)
                wa = refline.along_path(knots, torch.stack([w, a], dim=-1), held, u0, torch.stack([w0, torch.zeros_like(w0)], dim=-1))
                w_held, a_held = wa[..., 0], wa[..., 1]
                traj = self._along_line(reference, held, w_held, a_held, v_held.unsqueeze(-1), c0, s0)
        elif self.curve is not None:
            v0 = None if start_velocity is None else start_velocity.unsqueeze(1).expand(b, k, 2)
            xya, vel = self.curve(q, v0)  # [B, K, T, 3] (x, y, angle), [B, K, T, 2]
            speed = torch.sqrt((vel * vel).sum(-1, keepdim=True) + 1e-6)
            h = xya[..., 2:3]
            ch = {self.xy_index: xya[..., 0:1], self.xy_index + 1: xya[..., 1:2], self.cos_index: h.cos(),
                  self.cos_index + 1: h.sin(), self.v_index: speed}
            traj = torch.cat([ch[i] for i in range(self.traj_channels)], dim=-1)
        else:
            traj = self.traj_head(q).reshape(b, k, self.cfg.future_steps, self.traj_channels - 1) * self.traj_scale
            traj = _heading_from_angle(traj, self.cos_index)
        if self.score_steps:
            if score_points is None:
                score_points = traj[:, :, self.score_steps, :]
            f = (score_points.detach() * self.score_feature_scale).reshape(b, k, -1)
            logits = self.score_head(torch.cat([q, f], dim=-1))[..., 0]
        else:
            logits = self.score_head(q)[..., 0]  # [B, K] (indexing, not squeeze: no If node in the graph)
        return traj, logits, q


class PredictionDecoder(nn.Module):
    """Agents' futures (T_F steps of x, y, cos h, sin h, ego frame) from their scene tokens,
    after cross-attending to the ego mode queries (planning-first interaction)."""

    def __init__(self, cfg: ModelConfig, pred_channels: int, xy_index: int, cos_index: int, dt_s: float = 0.1):
        super().__init__()
        d = cfg.d_model
        self.cfg = cfg
        self.pred_channels = pred_channels
        self.xy_index = xy_index
        self.cos_index = cos_index
        self.interaction = cfg.use_interaction
        if self.interaction:
            self.norm_q = nn.LayerNorm(d)
            self.norm_kv = nn.LayerNorm(d)
            self.cross_attn = MultiHeadAttention(d, cfg.num_heads, cfg.dropout)
        self.norm_ffn = nn.LayerNorm(d)
        self.ffn = Mlp(d, cfg.ffn_hidden, d, cfg.dropout)
        self.norm = nn.LayerNorm(d)
        raw = pred_channels - 1  # (cos, sin) from one angle
        if cfg.trajectory_basis_degree:
            self.curve: CurveHead | None = CurveHead(
                d, 2 * d, cfg.future_steps, cfg.trajectory_basis_degree, dt_s, raw, cos_index, xy_index, cfg.output_scale
            )
        else:
            self.curve = None
            self.head = Mlp(d, 2 * d, cfg.future_steps * raw)
            self.register_buffer("pred_scale", _head_scale(raw, cos_index, cfg.output_scale), persistent=False)

    def forward(self, agent_tokens: Tensor, agent_pose: Tensor, agent_valid: Tensor, ego_queries: Tensor) -> Tensor:
        a = agent_tokens
        if self.interaction:
            a = a + self.cross_attn(self.norm_q(a), self.norm_kv(ego_queries))
        a = a + self.ffn(self.norm_ffn(a))
        b, n, _ = a.shape
        if self.curve is not None:
            out, _ = self.curve(self.norm(a))
        else:
            out = self.head(self.norm(a)).reshape(b, n, self.cfg.future_steps, self.pred_channels - 1) * self.pred_scale
        # positions as offsets from the agent's current position (pose = x, y, cos, sin)
        i = self.xy_index
        xy = out[..., i : i + 2] + agent_pose[..., None, :2]
        out = _heading_from_angle(torch.cat([out[..., :i], xy, out[..., i + 2 :]], dim=-1), self.cos_index)
        return torch.where(agent_valid[..., None, None], out, torch.zeros_like(out))
