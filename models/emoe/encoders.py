"""Scene encoders (paper section III-B): ego state (SDE), static objects, agents (eq. 4), map
polylines (eq. 5) and the Transformer scene encoder over all tokens.

Conventions (from ``contract.json`` ``frames``): everything is in the ego frame at the current
step, origin at the ego reference point (the pose the feed reports: the ego's box centre in
scenario files), x forward, y left; history step
t = 0 is the oldest, t = T_H - 1 the current one. Each token carries a pose (x, y, cos h, sin h)
used for its Fourier positional embedding; heading enters as its cosine and sine (the same
information as the angle, with no atan2 in the graph). The ego token's pose is the origin.

Padding: every padded input entry is zeroed before it is used (the agent and map encoders zero
their padded steps and points, and the pose taken from them; ``EMoEPlanner.forward`` the static
objects and polyline attributes) and padded tokens are masked in attention, so the content of
padded agents, statics, polylines, steps and points cannot reach any output.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .config import ModelConfig
from .contract import Contract
from .layers import FourierEmbedding, MixerBlock, Mlp, MultiHeadAttention, TransformerLayer, masked_max


def _pose(features: Tensor, c: Contract, table: str, cos_name: str, sin_name: str) -> Tensor:
    """Select (x, y, cos, sin) channels of ``table`` from ``features[..., C]``."""
    idx = [c.channel(table, "x"), c.channel(table, "y"), c.channel(table, cos_name), c.channel(table, sin_name)]
    return features[..., idx]


def _xy_selector(c: Contract, table: str) -> Tensor:
    """1 on the x and y channels of ``table``, 0 elsewhere: ``features * sel`` keeps the position."""
    sel = torch.zeros(c.num_channels(table))
    sel[c.channel(table, "x")] = 1.0
    sel[c.channel(table, "y")] = 1.0
    return sel


class EgoStateEncoder(nn.Module):
    """State-dropout encoder (SDE, as in PlanTF): one embedding per ego state scalar, one learned
    query attending over them. In training each of the contract's ``ego_dropout_channels``
    (velocity, acceleration, yaw rate, steering) is dropped per sample with probability
    ``state_dropout``; the other channels (length, width) are always visible, so the query never
    faces an empty key set."""

    def __init__(self, cfg: ModelConfig, c: Contract):
        super().__init__()
        n = c.num_channels("ego")
        self.weight = nn.Parameter(torch.randn(n, cfg.d_model) * 0.02)
        self.bias = nn.Parameter(torch.randn(n, cfg.d_model) * 0.02)
        self.norm = nn.LayerNorm(cfg.d_model)
        self.query = nn.Parameter(torch.randn(1, 1, cfg.d_model) * 0.02)
        self.attn = MultiHeadAttention(cfg.d_model, cfg.num_heads, 0.0)
        self.out = nn.LayerNorm(cfg.d_model)
        self.p = cfg.state_dropout
        droppable = torch.zeros(n, dtype=torch.bool)
        droppable[c.ego_dropout_channels] = True
        self.register_buffer("droppable", droppable, persistent=False)

    def forward(self, ego_state: Tensor) -> Tensor:
        tokens = self.norm(ego_state.unsqueeze(-1) * self.weight + self.bias)  # [B, C, D]
        b = ego_state.shape[0]
        if self.training and self.p > 0:
            dropped = (torch.rand(b, self.droppable.numel(), device=ego_state.device) < self.p) & self.droppable
            visible = ~dropped
        else:
            visible = None
        q = self.query.expand(b, -1, -1)
        return self.out(self.attn(q, tokens, visible)[:, 0])  # [B, D]


class StaticEncoder(nn.Module):
    """Static objects: an MLP over each object's channels."""

    def __init__(self, cfg: ModelConfig, c: Contract):
        super().__init__()
        self.c = c
        self.mlp = nn.Sequential(Mlp(c.num_channels("static"), cfg.d_model, cfg.d_model), nn.LayerNorm(cfg.d_model))

    def forward(self, statics: Tensor) -> tuple[Tensor, Tensor]:
        return self.mlp(statics), _pose(statics, self.c, "static", "cos_h", "sin_h")


class AgentEncoder(nn.Module):
    """Eq. 4: Fourier embedding of each history step's channels, MLP-Mixer across time and
    channels, compressed to one token per agent by a masked max over valid steps.

    Positions enter relative to the agent's last valid step (its token pose), so the token's
    content describes its motion and the pose embedding says where it is."""

    def __init__(self, cfg: ModelConfig, c: Contract):
        super().__init__()
        self.c = c
        self.register_buffer("xy_sel", _xy_selector(c, "agent"), persistent=False)
        self.embed = FourierEmbedding(c.num_channels("agent"), cfg.d_model, cfg.fourier_bands)
        self.mixer = nn.Sequential(*[MixerBlock(cfg.history_steps, cfg.d_model, cfg.dropout) for _ in range(cfg.mixer_blocks)])
        self.norm = nn.LayerNorm(cfg.d_model)

    def forward(self, agents: Tensor, steps_mask: Tensor) -> tuple[Tensor, Tensor]:
        t = agents.shape[2]
        # last valid step per agent (0 for a padded agent: its current state is zeroed below)
        order = torch.arange(1, t + 1, device=agents.device, dtype=torch.float32)
        last = (steps_mask.to(torch.float32) * order).argmax(dim=-1)  # [B, N]
        idx = last[..., None, None].expand(-1, -1, 1, agents.shape[-1])
        current = torch.gather(agents, 2, idx)[:, :, 0]  # [B, N, C]
        current = torch.where(steps_mask.any(dim=-1, keepdim=True), current, torch.zeros_like(current))
        pose = _pose(current, self.c, "agent", "cos_h", "sin_h")
        shift = current * self.xy_sel
        rel = torch.where(steps_mask.unsqueeze(-1), agents - shift.unsqueeze(2), torch.zeros_like(agents))
        h = self.embed(rel)
        h = torch.where(steps_mask.unsqueeze(-1), h, torch.zeros_like(h))
        h = self.mixer(h)
        return self.norm(masked_max(h, steps_mask, dim=2)), pose


class MapEncoder(nn.Module):
    """Eq. 5: a linear layer per polyline point, an MLP-Mixer across points and channels, one
    token per polyline (masked max over valid points), plus an embedding of the polyline's
    attributes (lane kind, route, speed limit, junction, traffic light).

    Points enter relative to the polyline's first valid point, which (with the direction there)
    is the token's pose."""

    def __init__(self, cfg: ModelConfig, c: Contract):
        super().__init__()
        self.c = c
        self.register_buffer("xy_sel", _xy_selector(c, "map_point"), persistent=False)
        self.point = nn.Linear(c.num_channels("map_point"), cfg.d_model)
        self.mixer = nn.Sequential(*[MixerBlock(cfg.polyline_points, cfg.d_model, cfg.dropout) for _ in range(cfg.mixer_blocks)])
        self.attr = Mlp(c.num_channels("map_attr"), cfg.d_model, cfg.d_model)
        self.norm = nn.LayerNorm(cfg.d_model)

    def forward(self, points: Tensor, points_mask: Tensor, attrs: Tensor) -> tuple[Tensor, Tensor]:
        first = points_mask.to(torch.float32).argmax(dim=-1)  # first valid point (0 if none: the start is zeroed below)
        idx = first[..., None, None].expand(-1, -1, 1, points.shape[-1])
        start = torch.gather(points, 2, idx)[:, :, 0]  # [B, M, C]
        start = torch.where(points_mask.any(dim=-1, keepdim=True), start, torch.zeros_like(start))
        pose = _pose(start, self.c, "map_point", "cos_d", "sin_d")
        shift = start * self.xy_sel
        rel = torch.where(points_mask.unsqueeze(-1), points - shift.unsqueeze(2), torch.zeros_like(points))
        h = self.point(rel)
        h = torch.where(points_mask.unsqueeze(-1), h, torch.zeros_like(h))
        h = self.mixer(h)
        return self.norm(masked_max(h, points_mask, dim=2) + self.attr(attrs)), pose


class SceneEncoder(nn.Module):
    """All tokens (ego, agents, statics, polylines) plus a Fourier positional embedding of their
    pose and a learned type embedding, through L_e pre-norm Transformer layers with padding masks
    (section III-B): the scene encoding."""

    EGO, AGENT, STATIC, MAP = range(4)

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.pos = FourierEmbedding(4, cfg.d_model, cfg.fourier_bands)
        self.type_embed = nn.Parameter(torch.randn(4, cfg.d_model) * 0.02)
        self.layers = nn.ModuleList(
            [TransformerLayer(cfg.d_model, cfg.num_heads, cfg.ffn_hidden, cfg.dropout) for _ in range(cfg.encoder_layers)]
        )
        self.norm = nn.LayerNorm(cfg.d_model)

    def forward(self, tokens: Tensor, poses: Tensor, types: Tensor, valid: Tensor) -> Tensor:
        x = tokens + self.pos(poses) + self.type_embed[types]
        x = torch.where(valid.unsqueeze(-1), x, torch.zeros_like(x))
        for layer in self.layers:
            x = layer(x, valid)
        return self.norm(x)
