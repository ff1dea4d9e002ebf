"""Configuration dataclasses of the EMoE-Planner (paper Table I) and of its losses (eqs. 7-12).

Defaults are the paper's: D = 128, L_e = 4 encoder and L_d = 4 decoder layers, 7 experts,
K_a = 24 anchors, expert hidden size D_h = 512, T_f = 80, T_h = 20, k_R = 0.02. The sizes that the
contract fixes (history/future length, agent/static/polyline counts, channels, anchors, scenes)
default to the contract's values and are *checked* against it: a config that disagrees with
``contract.json`` is refused with a message naming the field, at build time and at export time.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .contract import Contract, load_contract


class ConfigError(ValueError):
    """A config value is invalid or disagrees with the contract."""


VARIANTS = ("full", "no_emoe", "no_scene_query", "no_interaction")


@dataclass
class ModelConfig:
    # Table I
    d_model: int = 128
    num_heads: int = 8
    encoder_layers: int = 4
    decoder_layers: int = 4
    num_experts: int = 7
    expert_hidden: int = 512
    ffn_hidden: int = 512  # encoder / shared FFN hidden size (4 x D, PlanTF-style)
    fourier_bands: int = 16  # learned frequencies per channel in the Fourier embeddings
    mixer_blocks: int = 2  # MLP-Mixer blocks in the agent (eq. 4) and map (eq. 5) encoders
    dropout: float = 0.1
    state_dropout: float = 0.75  # SDE drop probability per dropped ego channel (PlanTF)
    # the trajectory and prediction heads regress positions (m) and speeds (m/s) in units of
    # this many metres: Adam moves each weight by about the learning rate per step, so heads in
    # raw metres need hundreds of steps just to reach the 30-80 m scale of an 8 s future
    output_scale: float = 10.0
    # the heads' time parameterisation. 0: one regressed value per future step and channel (the
    # paper's MLP head). n > 0: each mode is a Bezier curve of degree n over the horizon, starting
    # at the agent's current position; the heading is a Bezier curve of its own and the ego speed
    # is the curve's analytic speed, so positions, heading and speed are smooth and consistent by
    # construction (degree 9 reproduces the dataset's ground-truth futures within 4 cm at p95)
    trajectory_basis_degree: int = 0
    # the score head reads, besides each mode's query, the mode's own decoded trajectory (x, y,
    # heading, speed at 1, 2, ..., 8 s; no gradient into the trajectory): which mode fits is a
    # question of where and how fast it goes, which the query alone encodes only indirectly
    score_trajectory_features: bool = False
    # decode every mode along the route reference line (``reference_line`` input, see
    # ``reference.py``): the head regresses progress along the line, offset beside it and the
    # heading change, so a mode with zero offset follows the lane through curves and junctions;
    # needs trajectory_basis_degree > 0. False: the modes are curves in the ego frame
    reference_decode: bool = False
    # with reference_decode: hold every mode inside a speed envelope along the reference line
    # (``reference.speed_envelope``): at most sqrt(envelope_lat_accel_mps2 / |curvature|) in
    # curves, reached braking at envelope_decel_mps2; never backwards along the line; a
    # comfortable stop route_end_margin_m before the route's end where the line runs on past its
    # last lane point (``reference_mask``: the world's expert stops at its route's end, and a
    # vehicle does not plan into unmapped space). No weights, so it can be switched on for a
    # trained model at export (``--speed-envelope``)
    speed_envelope: bool = False
    envelope_lat_accel_mps2: float = 2.5
    envelope_decel_mps2: float = 1.5
    route_end_margin_m: float = 3.5
    # with reference_decode: per scene name, the largest offset (m) beside the reference line a
    # mode may take, or the ego's own offset now when that is larger; where a mode is held at
    # the bound it runs parallel to the line. Scenes not named have no bound. The expert's
    # offsets (ds-cl, 12,000 training samples): at most 1.5-2.05 m in junctions, roundabouts and
    # U-turns, up to 4.6 m on straight roads and merges, where it changes lanes. No weights, so
    # it can be set for a trained model at export (``--lateral-limit``)
    lateral_limit_m: dict[str, float] = field(default_factory=dict)
    # with lateral_limit_m: the ego's own offset, where it is beyond the scene's bound, allowed
    # only as it was now and shrinking at this rate (m/s) over the horizon, so that every mode
    # comes back inside the bound; 0 keeps the offset now for the whole horizon (which lets an
    # offset ratchet outwards replan by replan: each plan may hold what the last one reached)
    lateral_return_mps: float = 0.0
    # with lateral_limit_m: every point of a mode parallel to the line, also where the mode is
    # inside its bound (false: there it keeps the network's own heading change)
    held_heading_parallel: bool = False
    # with speed_envelope: for an ego slower than this (m/s), a mode's progress along the line is
    # never less than a start from rest at start_floor_accel_mps2, up to the mode's own 8-s
    # progress (so a mode that goes 10 m in 8 s moves at once, 2 m in 2 s at 1 m/s^2, instead of
    # standing 4 s first and standing again at the next replan); a mode that does not go (0 m)
    # still stands, and the envelope and the yield stops apply after it. 0 = off. No weights
    # (``--start-floor``, ``--start-accel``)
    start_floor_below_mps: float = 0.0
    start_floor_accel_mps2: float = 1.0
    # with speed_envelope: every mode's speed along the line is never below that of a drive
    # accelerating from the ego's speed now at cruise_floor_accel_mps2 up to
    # cruise_floor_speed_factor x the speed limit of the route lane the ego is on (the lane of
    # speed_limit_factor; where no limit is known, the ego's speed now held): the larger of the
    # two at each step, so the speed never jumps. Past the mode's own end the path runs on along
    # the line. The network's modes slow where the expert drives on (a free straight at 9 m/s:
    # 55 m in 8 s against the expert's 127 m). A mode is floored only where the floored drive
    # meets no other road user within cruise_floor_clear_s (the yield stop's test, the agents
    # turning at their turn rate now); where one is on the path the network's own mode is kept.
    # The envelope (curves, the speed limit, the route's end) and the yield stops apply after
    # the floor. 0 = off. No weights (``--cruise-floor`` and the ``--cruise-*`` options)
    cruise_floor_accel_mps2: float = 0.0
    cruise_floor_speed_factor: float = 1.0
    cruise_floor_clear_s: float = 8.0
    # the look ahead's margin beside the path and its headway behind a road user ahead (the
    # yield stop's own are yield_lateral_margin_m and yield_headway_s)
    cruise_floor_margin_m: float = 0.3
    cruise_floor_headway_s: float = 0.5
    # with speed_envelope: never faster than this many times the speed limit of the route lane
    # the ego is on (the route polyline nearest the ego, within speed_limit_lane_m, whose limit
    # is known: map_attrs' on_route, speed_limit, has_speed_limit); 0 = off. No weights
    # (``--speed-limit``)
    speed_limit_factor: float = 0.0
    speed_limit_lane_m: float = 8.0
    # with speed_envelope: every mode also stands short of the first other road user it would
    # meet on its path (``reference.yield_stop``: the agents and static objects now, moved on at
    # constant velocity up to yield_horizon_s, a meeting within yield_lateral_margin_m beside
    # and yield_gap_m + yield_headway_s x the ego's speed behind), braking into the stop like
    # into the route's end (PDM-Closed's leading-agent rule). No weights (``--yield``)
    yield_to_agents: bool = False
    yield_horizon_s: float = 4.0
    yield_gap_m: float = 2.0
    yield_headway_s: float = 0.5
    yield_lateral_margin_m: float = 0.3
    yield_decel_mps2: float = 1.5  # braking into a yield stop (the route's end keeps envelope_decel_mps2)
    # the scenes (the router's choice) in which the modes yield; empty: every scene
    yield_scenes: list[str] = field(default_factory=list)
    # the contract's sizes: None means "take the contract's value"; a value must agree with it
    history_steps: int | None = None  # T_H
    future_steps: int | None = None  # T_F
    num_agents: int | None = None  # N_A
    num_static: int | None = None  # N_S
    num_polylines: int | None = None  # N_M
    polyline_points: int | None = None  # L_P
    num_anchors: int | None = None  # K_A
    num_scenes: int | None = None  # N_SCENE
    # ablation switches (paper Table IV)
    use_emoe: bool = True  # False: one shared FFN in every decoder layer
    use_scene_query: bool = True  # False: learned mode queries only (no FoPE(G[scene]))
    use_interaction: bool = True  # False: prediction without ego cross-attention; uniform W_t
    # training-time routing: probability per sample of routing by the router's argmax
    # instead of the scene label (teacher forcing is 0.0)
    router_mix_prob: float = 0.0

    def resolved(self, contract: Contract | None = None) -> "ModelConfig":
        """A copy with the contract's sizes filled in, validated (raises ConfigError)."""
        c = contract or load_contract()
        cfg = dataclasses.replace(self)
        pairs = {
            "history_steps": "T_H",
            "future_steps": "T_F",
            "num_agents": "N_A",
            "num_static": "N_S",
            "num_polylines": "N_M",
            "polyline_points": "L_P",
            "num_anchors": "K_A",
            "num_scenes": "N_SCENE",
        }
        for fname, cap in pairs.items():
            want = c.cap(cap)
            have = getattr(cfg, fname)
            if have is None:
                setattr(cfg, fname, want)
            elif int(have) != want:
                raise ConfigError(
                    f"config {fname} = {have} disagrees with the contract's {cap} = {want} "
                    f"({c.path}, contract {c.contract_hash}); the model's shapes are fixed by the contract"
                )
        if cfg.num_experts != cfg.num_scenes:
            raise ConfigError(
                f"config num_experts = {cfg.num_experts} must equal the contract's N_SCENE = {cfg.num_scenes}: "
                "expert k serves scene k (explicit MoE)"
            )
        for name in ("d_model", "num_heads", "encoder_layers", "decoder_layers", "expert_hidden", "ffn_hidden", "fourier_bands", "mixer_blocks"):
            v = getattr(cfg, name)
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                raise ConfigError(f"config {name} must be a positive integer, got {v!r}")
        if cfg.d_model % cfg.num_heads != 0:
            raise ConfigError(f"config d_model = {cfg.d_model} is not divisible by num_heads = {cfg.num_heads}")
        d = cfg.trajectory_basis_degree
        if isinstance(d, bool) or not isinstance(d, int) or d < 0 or (d > 0 and d >= cfg.future_steps):
            raise ConfigError(f"config trajectory_basis_degree must be 0 (per step) or 1..{cfg.future_steps - 1}, got {d!r}")
        if isinstance(cfg.output_scale, bool) or not isinstance(cfg.output_scale, (int, float)) or not cfg.output_scale > 0:
            raise ConfigError(f"config output_scale must be a number > 0, got {cfg.output_scale!r}")
        for name in ("dropout", "state_dropout", "router_mix_prob"):
            v = getattr(cfg, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not 0.0 <= v <= 1.0:
                raise ConfigError(f"config {name} must be in [0, 1], got {v!r}")
        if cfg.reference_decode is True and not cfg.trajectory_basis_degree:
            raise ConfigError("config reference_decode needs trajectory_basis_degree > 0 (the curve head decodes along the line)")
        if cfg.speed_envelope is True and cfg.reference_decode is not True:
            raise ConfigError("config speed_envelope needs reference_decode (the envelope lies along the reference line)")
        for name in ("envelope_lat_accel_mps2", "envelope_decel_mps2", "route_end_margin_m"):
            v = getattr(cfg, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 < v < 20.0:
                raise ConfigError(f"config {name} must be a number in (0, 20), got {v!r}")
        if cfg.yield_to_agents is True and cfg.speed_envelope is not True:
            raise ConfigError("config yield_to_agents needs speed_envelope (the stop is braked into along the envelope)")
        for name, hi in (("yield_horizon_s", 8.0), ("yield_gap_m", 20.0), ("yield_headway_s", 5.0), ("yield_lateral_margin_m", 5.0), ("yield_decel_mps2", 8.0)):
            v = getattr(cfg, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= hi:
                raise ConfigError(f"config {name} must be a number in [0, {hi:g}], got {v!r}")
        if not 0.5 <= cfg.yield_horizon_s <= 8.0:
            raise ConfigError(f"config yield_horizon_s must be in [0.5, 8] s (looked at every 0.5 s), got {cfg.yield_horizon_s!r}")
        ys = cfg.yield_scenes
        if not isinstance(ys, list) or not all(isinstance(x, str) for x in ys):
            raise ConfigError(f"config yield_scenes must be a list of scene names, got {ys!r}")
        if ys and cfg.yield_to_agents is not True:
            raise ConfigError("config yield_scenes needs yield_to_agents (it says in which scenes the modes yield)")
        for x in ys:
            if x not in list(c.raw["scenes"]):
                raise ConfigError(f"config yield_scenes names scene {x!r}; the contract's scenes are {', '.join(c.raw['scenes'])}")
        lim = cfg.lateral_limit_m
        if not isinstance(lim, dict):
            raise ConfigError(f"config lateral_limit_m must map scene names to metres, got {lim!r}")
        if lim and cfg.reference_decode is not True:
            raise ConfigError("config lateral_limit_m needs reference_decode (the bound is beside the reference line)")
        scenes = list(c.raw["scenes"])
        for k, v in lim.items():
            if k not in scenes:
                raise ConfigError(f"config lateral_limit_m names scene {k!r}; the contract's scenes are {', '.join(scenes)}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 < v < 20.0:
                raise ConfigError(f"config lateral_limit_m[{k!r}] must be a number of metres in (0, 20), got {v!r}")
        r = cfg.lateral_return_mps
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not 0.0 <= r <= 100.0:
            raise ConfigError(f"config lateral_return_mps must be a number of m/s in [0, 100], got {r!r}")
        if r > 0.0 and not lim:
            raise ConfigError("config lateral_return_mps needs lateral_limit_m (the offset returns inside the scene's bound)")
        if cfg.held_heading_parallel is True and not lim:
            raise ConfigError("config held_heading_parallel needs lateral_limit_m (the heading is held parallel where the offset is bounded)")
        f = cfg.start_floor_below_mps
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0.0 <= f <= 10.0:
            raise ConfigError(f"config start_floor_below_mps must be a number of m/s in [0, 10], got {f!r}")
        a = cfg.start_floor_accel_mps2
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not 0.0 < a <= 4.0:
            raise ConfigError(f"config start_floor_accel_mps2 must be a number of m/s^2 in (0, 4], got {a!r}")
        if f > 0.0 and not cfg.speed_envelope:
            raise ConfigError("config start_floor_below_mps needs speed_envelope (the floor is a progress along the line)")
        for name, hi in (("cruise_floor_accel_mps2", 4.0), ("cruise_floor_clear_s", 8.0), ("cruise_floor_margin_m", 5.0),
                         ("cruise_floor_headway_s", 5.0)):
            v = getattr(cfg, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= hi:
                raise ConfigError(f"config {name} must be a number in [0, {hi:g}], got {v!r}")
        cf = cfg.cruise_floor_speed_factor
        if isinstance(cf, bool) or not isinstance(cf, (int, float)) or not 0.0 < cf <= 1.5:
            raise ConfigError(f"config cruise_floor_speed_factor must be a factor in (0, 1.5], got {cf!r}")
        ca = cfg.cruise_floor_accel_mps2
        if ca > 0.0 and not cfg.speed_envelope:
            raise ConfigError("config cruise_floor_accel_mps2 needs speed_envelope (the floor is a progress along the line, held inside the envelope)")
        sl = cfg.speed_limit_factor
        if isinstance(sl, bool) or not isinstance(sl, (int, float)) or not 0.0 <= sl <= 2.0:
            raise ConfigError(f"config speed_limit_factor must be a factor in [0, 2], got {sl!r}")
        if sl > 0.0 and not cfg.speed_envelope:
            raise ConfigError("config speed_limit_factor needs speed_envelope (the limit caps the envelope's speed)")
        sd = cfg.speed_limit_lane_m
        if isinstance(sd, bool) or not isinstance(sd, (int, float)) or not 0.0 < sd <= 20.0:
            raise ConfigError(f"config speed_limit_lane_m must be a number of metres in (0, 20], got {sd!r}")
        for name in ("use_emoe", "use_scene_query", "use_interaction", "score_trajectory_features", "reference_decode", "speed_envelope", "yield_to_agents",
                     "held_heading_parallel"):
            if not isinstance(getattr(cfg, name), bool):
                raise ConfigError(f"config {name} must be true or false, got {getattr(cfg, name)!r}")
        kept = set(range(c.num_channels("ego"))) - set(c.ego_dropout_channels)
        if not kept:
            raise ConfigError(f"{c.path}: ego_dropout_channels drop every ego channel; the SDE needs one kept")
        return cfg

    def variant(self) -> str:
        flags = (self.use_emoe, self.use_scene_query, self.use_interaction)
        return {
            (True, True, True): "full",
            (False, True, True): "no_emoe",
            (True, False, True): "no_scene_query",
            (True, True, False): "no_interaction",
        }.get(flags, "custom")

    def with_variant(self, variant: str) -> "ModelConfig":
        if variant not in VARIANTS:
            raise ConfigError(f"unknown variant {variant!r}; one of {', '.join(VARIANTS)}")
        return dataclasses.replace(
            self,
            use_emoe=variant != "no_emoe",
            use_scene_query=variant != "no_scene_query",
            use_interaction=variant != "no_interaction",
        )


@dataclass
class LossConfig:
    """Weights and constants of eqs. 7-12 (total = w1 reg + w2 cls + w3 col + w4 pred + w5 router)."""

    w1_regression: float = 1.0
    w2_classification: float = 1.0
    w3_collision: float = 1.0
    w4_prediction: float = 1.0
    w5_router: float = 1.0
    k_r: float = 0.02  # decay of W_t outside the interaction interval
    ego_circles: int = 3  # circles covering the ego footprint
    agent_circles: int = 3  # circles covering each agent's box
    # rear bumper behind the ego reference point; None: half the ego's length (the feeds' ego
    # reference point is its box centre, see contract.json "frames")
    ego_rear_overhang_m: float | None = None
    collision_margin_m: float = 0.0
    collision_agents: int = 8  # agents paired in L_col, nearest first (0: all); see losses.py
    interaction_agent_weight: float = 2.0  # collision/prediction weight of agents labelled 1 or 2
    order_weight: float = 1.0  # weight of the overtake/yield ordering term inside L_col
    # which mode L_reg trains and L_cls targets: "nearest" (the mode whose trajectory is nearest
    # the ground truth, winner takes all) or "anchor" (the mode whose anchor G[scene, k] is
    # nearest the ground truth's endpoint, as intention-point planners assign: a target that is
    # a function of the scene, not of the moving regression outputs)
    mode_assignment: str = "nearest"
    # L_da, a drivable-area term (PLUTO's auxiliary cost, here from the map input itself): every
    # mode's ego box corners at every drivable_step_stride-th step up to drivable_horizon_steps
    # may not leave the union of the vehicle and bus lanes, each lane a chain of capsules around
    # its centreline as wide as its boundary offsets (drivable_default_half_width_m where a lane
    # has no boundaries); hinge on the distance outside, in metres. 0 turns it off.
    w6_drivable: float = 0.0
    drivable_horizon_steps: int = 40
    drivable_step_stride: int = 4
    drivable_radius_m: float = 60.0  # steps whose centre is farther out are not checked (the map input ends at 80 m)
    drivable_default_half_width_m: float = 1.75
    drivable_candidates: int = 16  # lane segments tried per step, nearest by midpoint first

    def validate(self) -> "LossConfig":
        if self.mode_assignment not in ("nearest", "anchor"):
            raise ConfigError(f"loss config mode_assignment must be 'nearest' or 'anchor', got {self.mode_assignment!r}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if (v is None and f.name == "ego_rear_overhang_m") or f.name == "mode_assignment":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(f"loss config {f.name} must be a number, got {v!r}")
            if v < 0:
                raise ConfigError(f"loss config {f.name} must be >= 0, got {v!r}")
        if self.ego_circles < 1 or self.agent_circles < 1:
            raise ConfigError("loss config ego_circles and agent_circles must be >= 1")
        for name in ("drivable_horizon_steps", "drivable_step_stride", "drivable_candidates"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ConfigError(f"loss config {name} must be an integer >= 1, got {v!r}")
        return self


@dataclass
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)

    def to_dict(self) -> dict[str, Any]:
        return {"model": dataclasses.asdict(self.model), "loss": dataclasses.asdict(self.loss)}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))

    @staticmethod
    def from_dict(d: dict[str, Any], source: str = "config") -> "Config":
        if not isinstance(d, dict):
            raise ConfigError(f"{source}: top level must be an object with 'model' and/or 'loss'")
        unknown = set(d) - {"model", "loss"}
        if unknown:
            raise ConfigError(f"{source}: unknown top-level keys {sorted(unknown)} (expected 'model', 'loss')")
        return Config(
            model=_build(ModelConfig, d.get("model", {}), f"{source}: model"),
            loss=_build(LossConfig, d.get("loss", {}), f"{source}: loss"),
        )

    @staticmethod
    def load(path: str | Path) -> "Config":
        p = Path(path)
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError as e:
            raise ConfigError(f"config file {p} not found") from e
        except json.JSONDecodeError as e:
            raise ConfigError(f"config file {p} is not valid JSON: {e}") from e
        if isinstance(d, dict):
            # a training config file (models/configs/*.json) may carry emoe.train's "train"
            # section; the network and losses are the rest
            d = {k: v for k, v in d.items() if k != "train"}
        return Config.from_dict(d, str(p))

    def resolved(self, contract: Contract | None = None) -> "Config":
        return Config(model=self.model.resolved(contract), loss=dataclasses.replace(self.loss).validate())


def _build(cls: type, d: Any, where: str):
    if not isinstance(d, dict):
        raise ConfigError(f"{where} must be an object, got {type(d).__name__}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise ConfigError(f"{where}: unknown keys {sorted(unknown)}; known: {sorted(names)}")
    return cls(**d)


def small_model_config(**overrides: Any) -> ModelConfig:
    """The full architecture at a small width, for fast tests (all components kept)."""
    base = dict(d_model=32, num_heads=4, expert_hidden=64, ffn_hidden=64, fourier_bands=4, dropout=0.0)
    base.update(overrides)
    return ModelConfig(**base)
