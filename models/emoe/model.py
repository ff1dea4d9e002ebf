"""The EMoE-Planner network (paper section III, Fig. 2): encoders -> scene encoding -> scene
router -> EMoE planning decoder with scene-specific queries -> interaction-aware prediction.

Inputs and outputs are exactly the contract's ``model_inputs`` / ``model_outputs`` (names, order,
dtypes; masks ``uint8`` cast to bool here). :class:`EMoEPlanner` returns a dict with the contract
outputs plus the logits the losses need; :class:`ExportWrapper` returns the contract's outputs as a
tuple in order for ONNX.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from . import reference as refline
from .config import ModelConfig
from .contract import Contract, load_contract
from .decoder import PlanningDecoder, PredictionDecoder
from .encoders import AgentEncoder, EgoStateEncoder, MapEncoder, SceneEncoder, StaticEncoder
from .router import SceneRouter, choose_scene

# the cruise floor's look ahead turns the agents at the heading change over this many history steps
TURN_STEPS = 3

INPUT_NAMES = (
    "ego_state",
    "agents",
    "agents_mask",
    "static_objects",
    "static_mask",
    "map_points",
    "map_points_mask",
    "map_attrs",
    "map_mask",
    "reference_line",
    "reference_mask",
)
OUTPUT_NAMES = ("trajectories", "probabilities", "scene_probabilities", "predictions")


def _zero_where_not(x: Tensor, keep: Tensor) -> Tensor:
    return torch.where(keep.unsqueeze(-1), x, torch.zeros_like(x))


class EMoEPlanner(nn.Module):
    def __init__(self, cfg: ModelConfig | None = None, contract: Contract | None = None):
        super().__init__()
        c = contract or load_contract()
        cfg = (cfg or ModelConfig()).resolved(c)  # raises ConfigError on a contract mismatch
        if tuple(s.name for s in c.model_inputs) != INPUT_NAMES or tuple(s.name for s in c.model_outputs) != OUTPUT_NAMES:
            raise ValueError(
                f"{c.path}: model inputs/outputs {[s.name for s in c.model_inputs]} -> "
                f"{[s.name for s in c.model_outputs]} are not the ones this model implements "
                f"({list(INPUT_NAMES)} -> {list(OUTPUT_NAMES)})"
            )
        if c.channel("ego", "vy") != c.channel("ego", "vx") + 1:
            raise ValueError(f"{c.path}: the ego channels vx, vy must be adjacent (the curve head reads them as one slice)")
        self.cfg = cfg
        self.contract = c
        self.scenes = c.scenes
        self.ego = EgoStateEncoder(cfg, c)
        self.agent = AgentEncoder(cfg, c)
        self.static = StaticEncoder(cfg, c)
        self.map = MapEncoder(cfg, c)
        self.encoder = SceneEncoder(cfg)
        self.router = SceneRouter(cfg)
        self.planner = PlanningDecoder(
            cfg, c.scenes, c.num_channels("model_traj"), c.channel("model_traj", "cos_h"),
            c.channel("model_traj", "x"), c.channel("model_traj", "v"), c.dt_s, c,
        )
        self.predictor = PredictionDecoder(
            cfg, c.num_channels("prediction"), c.channel("prediction", "x"), c.channel("prediction", "cos_h"), c.dt_s
        )
        n_a, n_s, n_m = cfg.num_agents, cfg.num_static, cfg.num_polylines
        types = torch.tensor([SceneEncoder.EGO] + [SceneEncoder.AGENT] * n_a + [SceneEncoder.STATIC] * n_s + [SceneEncoder.MAP] * n_m)
        self.register_buffer("token_types", types, persistent=False)
        ego_pose = torch.zeros(4)
        ego_pose[2] = 1.0  # the ego frame's origin, heading 0
        self.register_buffer("ego_pose", ego_pose, persistent=False)

    @property
    def anchors(self) -> Tensor:
        return self.planner.anchors

    def set_anchors(self, anchors: Tensor) -> None:
        """Replace G (e.g. by the per-scene k-means of ground-truth endpoints)."""
        want = tuple(self.planner.anchors.shape)
        if tuple(anchors.shape) != want:
            raise ValueError(f"anchors must have shape {list(want)} [N_SCENE, K_A, 2], got {list(anchors.shape)}")
        if not torch.isfinite(anchors).all():
            raise ValueError("anchors must be finite")
        with torch.no_grad():
            self.planner.anchors.copy_(anchors.to(self.planner.anchors))

    def forward(
        self,
        ego_state: Tensor,
        agents: Tensor,
        agents_mask: Tensor,
        static_objects: Tensor,
        static_mask: Tensor,
        map_points: Tensor,
        map_points_mask: Tensor,
        map_attrs: Tensor,
        map_mask: Tensor,
        reference_line: Tensor | None = None,
        reference_mask: Tensor | None = None,
        scene_label: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """All tensors batch-first as in the contract. ``scene_label [B]`` (training): route by
        the label (teacher forcing, mixed with the router's choice per ``router_mix_prob``);
        without it the router's argmax routes."""
        steps_mask = agents_mask.to(torch.bool)
        s_mask = static_mask.to(torch.bool)
        m_mask = map_mask.to(torch.bool)
        p_mask = map_points_mask.to(torch.bool) & m_mask.unsqueeze(-1)
        # padded entries are zeroed before use: their content cannot reach an output (the agent
        # and map encoders zero their own padded steps and points, and the current step taken
        # from them, on the way in: one Where the fewer over the biggest inputs)
        static_objects = _zero_where_not(static_objects, s_mask)
        map_attrs = _zero_where_not(map_attrs, m_mask)
        a_valid = steps_mask.any(dim=-1)

        b = ego_state.shape[0]
        ego_tok = self.ego(ego_state).unsqueeze(1)
        agent_tok, agent_pose = self.agent(agents, steps_mask)
        static_tok, static_pose = self.static(static_objects)
        map_tok, map_pose = self.map(map_points, p_mask, map_attrs)
        tokens = torch.cat([ego_tok, agent_tok, static_tok, map_tok], dim=1)
        poses = torch.cat([self.ego_pose.expand(b, 1, 4), agent_pose, static_pose, map_pose], dim=1)
        valid = torch.cat([torch.ones_like(a_valid[:, :1]), a_valid, s_mask, m_mask], dim=1)
        poses = _zero_where_not(poses, valid)
        enc = self.encoder(tokens, poses, self.token_types, valid)

        scene_logits = self.router(enc, valid)
        scene = choose_scene(scene_logits, scene_label, self.cfg.router_mix_prob, self.training)
        # the raw current velocity (never state-dropped): the curve head starts every mode with it
        vx = self.contract.channel("ego", "vx")
        if self.cfg.reference_decode and reference_line is None:
            raise ValueError("this model decodes along the reference line: pass reference_line")
        ref = reference_line if self.cfg.reference_decode else None
        if self.cfg.speed_envelope and reference_mask is None:
            raise ValueError("this model holds its modes inside the speed envelope, which needs the route's end: pass reference_mask")
        ref_mask = reference_mask if self.cfg.speed_envelope else None
        others = None
        if self.cfg.yield_to_agents or self.cfg.cruise_floor_accel_mps2 > 0.0:
            others = self._others(agents, steps_mask, static_objects, s_mask, ego_state)
        speed_cap = lane_limit = None
        if self.cfg.speed_envelope and (self.cfg.speed_limit_factor > 0.0 or self.cfg.cruise_floor_accel_mps2 > 0.0):
            lane_limit = self._lane_speed_limit(map_points, p_mask, map_attrs, m_mask)
            if self.cfg.speed_limit_factor > 0.0:
                speed_cap = lane_limit * self.cfg.speed_limit_factor
        traj, mode_logits, ego_q = self.planner(enc, valid, scene, ego_state[:, vx : vx + 2], ref, ref_mask, others, speed_cap,
                                                lane_limit)
        n_a = self.cfg.num_agents
        pred = self.predictor(enc[:, 1 : 1 + n_a], agent_pose, a_valid, ego_q)
        return {
            "trajectories": traj,
            "probabilities": mode_logits.softmax(dim=-1),
            "scene_probabilities": scene_logits.softmax(dim=-1),
            "predictions": pred,
            "mode_logits": mode_logits,
            "scene_logits": scene_logits,
            "scene_index": scene,
            "mode_anchors": self.mode_anchors(scene, ref),  # [B, K, 2]
        }

    def _lane_speed_limit(self, map_points: Tensor, p_mask: Tensor, map_attrs: Tensor, m_mask: Tensor) -> Tensor:
        """``[B]``: the speed limit of the route lane the ego is on, for ``speed_limit_factor``:
        among the route polylines whose limit is known, the one with a valid point nearest the
        ego, if within ``speed_limit_lane_m``; a large number (no cap) where none is."""
        c = self.contract
        big = 1.0e9
        x, y = c.channel("map_point", "x"), c.channel("map_point", "y")
        d2 = map_points[..., x] * map_points[..., x] + map_points[..., y] * map_points[..., y]  # [B, M, P]
        d2 = torch.where(p_mask, d2, torch.full_like(d2, big)).amin(dim=-1)  # [B, M]
        lim = map_attrs[..., c.channel("map_attr", "speed_limit")]
        known = map_attrs[..., c.channel("map_attr", "has_speed_limit")] > 0.5
        route = map_attrs[..., c.channel("map_attr", "on_route")] > 0.5
        usable = m_mask & known & route & (d2 <= self.cfg.speed_limit_lane_m ** 2)
        d2 = torch.where(usable, d2, torch.full_like(d2, big))
        nearest = d2.argmin(dim=-1, keepdim=True)  # [B, 1]
        found = usable.any(dim=-1)
        return torch.where(found, torch.gather(lim, 1, nearest)[:, 0], torch.full_like(found, big, dtype=lim.dtype))

    def _others(self, agents: Tensor, steps_mask: Tensor, static_objects: Tensor, s_mask: Tensor,
                ego_state: Tensor) -> tuple[Tensor, ...]:
        """The other road users now for ``yield_to_agents`` and the cruise floor: the agents'
        current boxes and velocities and the static objects (standing), ``(boxes [B, M, 6],
        velocity [B, M, 2], valid [B, M], ego size [B, 2])``, and with the cruise floor their turn
        rates ``[B, M]`` (rad/s; 0 for the static objects) last."""
        c = self.contract
        a = _zero_where_not(agents[:, :, -1], steps_mask[:, :, -1])  # the current step (history is oldest first)
        ai = [c.channel("agent", n) for n in ("x", "y", "cos_h", "sin_h", "length", "width")]
        si = [c.channel("static", n) for n in ("x", "y", "cos_h", "sin_h", "length", "width")]
        avx, svx = c.channel("agent", "vx"), c.channel("agent", "vy")
        boxes = torch.cat([a[..., ai], static_objects[..., si]], dim=1)
        vel = torch.cat([a[..., [avx, svx]], torch.zeros_like(static_objects[..., 0:2])], dim=1)
        valid = torch.cat([steps_mask[:, :, -1], s_mask], dim=1)
        ego_size = ego_state[:, [c.channel("ego", "length"), c.channel("ego", "width")]]
        if self.cfg.cruise_floor_accel_mps2 <= 0.0:
            return boxes, vel, valid, ego_size
        # the agents' turn rate now, for the cruise floor's look ahead: the heading change over
        # the last TURN_STEPS history steps (0 where either step is missing), at most 1 rad/s
        k = TURN_STEPS
        ci, si = c.channel("agent", "cos_h"), c.channel("agent", "sin_h")
        now, before = agents[:, :, -1], agents[:, :, -1 - k]
        turn = torch.atan2(now[..., si] * before[..., ci] - now[..., ci] * before[..., si],
                           now[..., ci] * before[..., ci] + now[..., si] * before[..., si])
        both = steps_mask[:, :, -1] & steps_mask[:, :, -1 - k]
        rate = torch.where(both, turn / (k * self.contract.dt_s), torch.zeros_like(turn)).clamp(-1.0, 1.0)
        yaw = torch.cat([rate, torch.zeros_like(static_objects[..., 0])], dim=1)
        return boxes, vel, valid, ego_size, yaw

    def mode_anchors(self, scene: Tensor, reference: Tensor | None) -> Tensor:
        """The routed scene's anchors as ego-frame endpoints ``[B, K, 2]``. With
        ``reference_decode`` G holds (progress along, offset beside) the reference line and each
        anchor is placed along the sample's own line."""
        g = self.planner.anchors.index_select(0, scene)
        if reference is None:
            return g
        xy, _ = refline.decode(reference, g[..., 0], g[..., 1], self.planner.ref_spacing_m, self.planner.ref_origin)
        return xy


class ExportWrapper(nn.Module):
    """The contract's interface for ONNX: the eleven inputs in order, four outputs in order. A
    model that does not decode along the reference line still takes it (and its mask), so every
    model file has the contract's inputs."""

    def __init__(self, model: EMoEPlanner):
        super().__init__()
        self.model = model

    def forward(self, ego_state, agents, agents_mask, static_objects, static_mask, map_points, map_points_mask, map_attrs, map_mask,
                reference_line, reference_mask):
        out = self.model(ego_state, agents, agents_mask, static_objects, static_mask, map_points, map_points_mask, map_attrs, map_mask,
                         reference_line, reference_mask)
        return tuple(out[n] for n in OUTPUT_NAMES)


def build_model(cfg: ModelConfig | None = None, seed: int = 0, contract: Contract | None = None) -> EMoEPlanner:
    """A freshly initialised model; the same seed gives the same weights."""
    gen_state = torch.random.get_rng_state()
    torch.manual_seed(seed)
    try:
        return EMoEPlanner(cfg, contract)
    finally:
        torch.random.set_rng_state(gen_state)
