"""Shapes, padding that cannot leak, and explicit expert selection (paper section III)."""

import torch

from emoe.config import ModelConfig
import dataclasses
import math

from emoe.decoder import ExpertFFN, bezier_basis, placeholder_anchors
from emoe.model import OUTPUT_NAMES, build_model
from emoe.sample import as_torch, random_inputs

from conftest import max_abs


def _run(model, x, **kw):
    with torch.no_grad():
        return model(**x, **kw)


def test_output_shapes_follow_contract(contract):
    model = build_model(ModelConfig(), seed=0, contract=contract).eval()
    out = _run(model, as_torch(random_inputs(batch=3, seed=1)))
    for spec in contract.model_outputs:
        assert tuple(out[spec.name].shape) == (3, *spec.shape), spec.name
        assert out[spec.name].dtype == torch.float32
        assert torch.isfinite(out[spec.name]).all(), spec.name
    assert torch.allclose(out["probabilities"].sum(-1), torch.ones(3), atol=1e-5)
    assert torch.allclose(out["scene_probabilities"].sum(-1), torch.ones(3), atol=1e-5)
    traj = out["trajectories"]
    ic = contract.channel("model_traj", "cos_h")
    assert torch.allclose(traj[..., ic] ** 2 + traj[..., ic + 1] ** 2, torch.ones(()), atol=1e-3)


def test_same_seed_same_weights_other_seed_differs(small_cfg):
    a, b, c = (build_model(small_cfg.model, seed=s) for s in (4, 4, 5))
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert any(not torch.equal(sa[k], sc[k]) for k in sa if sa[k].is_floating_point() and "anchors" not in k)


def _scramble_padding(x, contract, seed=123):
    g = torch.Generator().manual_seed(seed)
    y = {k: v.clone() for k, v in x.items()}

    def noise(t):
        return torch.randn(t.shape, generator=g) * 50.0

    step_pad = y["agents_mask"] == 0  # masked steps of valid agents and all steps of padded agents
    y["agents"] = torch.where(step_pad.unsqueeze(-1), noise(y["agents"]), y["agents"])
    s_pad = y["static_mask"] == 0
    y["static_objects"] = torch.where(s_pad.unsqueeze(-1), noise(y["static_objects"]), y["static_objects"])
    p_pad = (y["map_points_mask"] == 0) | (y["map_mask"] == 0).unsqueeze(-1)
    y["map_points"] = torch.where(p_pad.unsqueeze(-1), noise(y["map_points"]), y["map_points"])
    # points of padded polylines flagged valid: a padded polyline's point mask must not matter
    y["map_points_mask"] = torch.where((y["map_mask"] == 0).unsqueeze(-1), torch.ones_like(y["map_points_mask"]), y["map_points_mask"])
    m_pad = y["map_mask"] == 0
    y["map_attrs"] = torch.where(m_pad.unsqueeze(-1), noise(y["map_attrs"]), y["map_attrs"])
    return y


def test_padding_does_not_leak(contract):
    model = build_model(ModelConfig(), seed=2, contract=contract).eval()
    x = as_torch(random_inputs(batch=2, seed=3, fill=0.5))
    assert (x["agents_mask"].sum(-1) == 0).any() and (x["map_mask"] == 0).any() and (x["static_mask"] == 0).any()
    y = _scramble_padding(x, contract)
    assert max_abs(x["agents"], y["agents"]) > 1.0 and max_abs(x["map_points"], y["map_points"]) > 1.0
    a, b = _run(model, x), _run(model, y)
    for name in OUTPUT_NAMES:
        assert max_abs(a[name], b[name]) <= 1e-6, name
    # padded agents predict zeros
    pad = x["agents_mask"].sum(-1) == 0
    assert a["predictions"][pad].abs().max() == 0


def test_empty_scene_is_finite(contract, small_cfg):
    model = build_model(small_cfg.model, seed=0).eval()
    x = as_torch(random_inputs(batch=1, seed=0))
    for k in ("agents_mask", "static_mask", "map_mask", "map_points_mask"):
        x[k].zero_()
    out = _run(model, x)
    for name in OUTPUT_NAMES:
        assert torch.isfinite(out[name]).all(), name


def test_scene_index_selects_exactly_one_expert(small_cfg):
    model = build_model(small_cfg.model, seed=1).eval()
    x = as_torch(random_inputs(batch=1, seed=4))
    k = 3
    label = torch.tensor([k])
    base = _run(model, x, scene_label=label)
    assert int(base["scene_index"][0]) == k
    experts = [m for m in model.modules() if isinstance(m, ExpertFFN)]
    assert len(experts) == small_cfg.model.decoder_layers
    with torch.no_grad():
        for e in experts:  # change every expert except k, in every layer
            for p in (e.w1, e.w2, e.b1, e.b2):
                others = [j for j in range(p.shape[0]) if j != k]
                p[others] += torch.randn(p[others].shape)
    same = _run(model, x, scene_label=label)
    for name in OUTPUT_NAMES:
        assert max_abs(base[name], same[name]) == 0.0, name
    with torch.no_grad():
        experts[0].w1[k] += torch.randn(experts[0].w1[k].shape)  # now expert k of the first layer
    changed = _run(model, x, scene_label=label)
    assert max_abs(base["trajectories"], changed["trajectories"]) > 1e-4


def test_router_argmax_routes_at_inference(small_cfg):
    model = build_model(small_cfg.model, seed=1).eval()
    out = _run(model, as_torch(random_inputs(batch=4, seed=2)))
    assert torch.equal(out["scene_index"], out["scene_probabilities"].argmax(-1))


def test_scene_queries_use_the_scene_anchors(small_cfg):
    model = build_model(small_cfg.model, seed=1).eval()
    q0 = model.planner.mode_queries(torch.tensor([0]))
    q2 = model.planner.mode_queries(torch.tensor([2]))
    assert max_abs(q0, q2) > 1e-3  # left vs right turn anchors differ
    no_sq = build_model(small_cfg.model.with_variant("no_scene_query"), seed=1)
    assert max_abs(no_sq.planner.mode_queries(torch.tensor([0])), no_sq.planner.mode_queries(torch.tensor([2]))) == 0.0


def test_placeholder_anchors_deterministic_and_scene_specific(contract):
    g = placeholder_anchors(contract.scenes, contract.cap("K_A"))
    assert g.shape == (7, 24, 2)
    assert torch.equal(g, placeholder_anchors(contract.scenes, contract.cap("K_A")))
    left, right = contract.scenes.index("left_turn_junction"), contract.scenes.index("right_turn_junction")
    assert g[left, :, 1].mean() > 5 and g[right, :, 1].mean() < -5  # y left is positive


def test_set_anchors_validates(small_cfg):
    model = build_model(small_cfg.model, seed=0)
    g = torch.randn(7, 24, 2)
    model.set_anchors(g)
    assert torch.equal(model.anchors, g)
    assert torch.equal(model.state_dict()["planner.anchors"], g)
    import pytest

    with pytest.raises(ValueError, match="shape"):
        model.set_anchors(torch.zeros(7, 12, 2))


def test_state_dropout_only_in_training(small_cfg):
    model = build_model(small_cfg.model, seed=0)
    x = as_torch(random_inputs(batch=8, seed=0))
    model.eval()
    with torch.no_grad():
        e1, e2 = model.ego(x["ego_state"]), model.ego(x["ego_state"])
    assert torch.equal(e1, e2)
    model.train()
    torch.manual_seed(0)
    with torch.no_grad():
        t1 = model.ego(x["ego_state"])
    assert max_abs(t1, e1) > 1e-4  # some channels were dropped


def test_routing_teacher_forcing_and_mixing():
    from emoe.router import choose_scene

    logits = torch.tensor([[5.0, 0, 0, 0, 0, 0, 0]] * 64)
    label = torch.full((64,), 3)
    assert torch.equal(choose_scene(logits, label, 0.0, training=True), label)  # teacher forcing
    assert torch.equal(choose_scene(logits, label, 1.0, training=True), torch.zeros(64, dtype=torch.long))
    torch.manual_seed(0)
    mixed = choose_scene(logits, label, 0.5, training=True)
    assert (mixed == 0).any() and (mixed == 3).any()
    assert torch.equal(choose_scene(logits, None, 0.5, training=True), torch.zeros(64, dtype=torch.long))


def test_masked_softmax_fully_masked_row_is_zero_not_nan():
    from emoe.layers import masked_softmax

    scores = torch.tensor([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]])
    mask = torch.tensor([[True, False, True], [False, False, False]])
    w = masked_softmax(scores, mask)
    assert torch.isfinite(w).all()
    assert w[1].abs().max() == 0
    assert w[0, 1] == 0 and torch.allclose(w[0].sum(), torch.tensor(1.0))
    assert torch.allclose(w[0, 2] / w[0, 0], torch.exp(torch.tensor(2.0)))


def test_bezier_basis_is_a_partition_of_unity_with_the_right_derivative():
    b, db = bezier_basis(80, 9, 0.1)
    assert b.shape == (80, 10) and db.shape == (80, 10)
    assert torch.allclose(b.sum(1), torch.ones(80), atol=1e-5)
    assert torch.allclose(db.sum(1), torch.zeros(80), atol=1e-4)  # a constant curve does not move
    # control points on a line at equal spacing trace x = 8 tau * 10 m = 10 m/s * t
    c = torch.linspace(0, 80.0, 10).unsqueeze(1)
    t = torch.arange(1, 81) * 0.1
    assert torch.allclose((b @ c)[:, 0], 10.0 * t, atol=1e-3)
    assert torch.allclose((db @ c)[:, 0], torch.full((80,), 10.0), atol=1e-3)


def test_curve_heads_are_smooth_start_here_and_speed_is_the_curves(small_cfg, contract):
    cfg = dataclasses.replace(small_cfg.model, trajectory_basis_degree=9)
    model = build_model(cfg, seed=3, contract=contract).eval()
    # the raw head weights are small at init: scale them up so the curves travel tens of metres
    with torch.no_grad():
        model.planner.curve.mlp[-1].weight.mul_(4.0)
    x = as_torch(random_inputs(batch=2, seed=4))
    out = _run(model, x)
    traj = out["trajectories"]
    ix, iv = contract.channel("model_traj", "x"), contract.channel("model_traj", "v")
    xy = torch.cat([torch.zeros_like(traj[..., :1, ix : ix + 2]), traj[..., ix : ix + 2]], dim=-2)
    step_speed = xy.diff(dim=-2).norm(dim=-1) / contract.dt_s  # [B, K, T]
    v = traj[..., iv]
    # the speed channel is the curve's own: between consecutive points the mean speed lies
    # within the speeds at both ends, up to the curve's bend inside one 0.1 s step
    lo, hi = torch.minimum(v[..., :-1], v[..., 1:]), torch.maximum(v[..., :-1], v[..., 1:])
    mid = step_speed[..., 1:]
    assert v.max() > 5.0  # the curves do travel
    assert (mid <= hi + 0.05).all()  # a chord is never longer than the arc
    moving = lo > 1.0  # (below that a curve may turn on the spot inside a step: chord << arc)
    assert (mid[moving] >= lo[moving] - 0.02 * hi[moving]).all()
    assert (v >= 0).all()
    # degree 9: no step-to-step jitter, the second difference of positions is tiny next to a step
    acc = xy.diff(dim=-2).diff(dim=-2).norm(dim=-1)
    assert acc.max() <= 0.2 * xy.diff(dim=-2).norm(dim=-1).max() + 1e-3
    assert torch.isfinite(out["predictions"]).all()


def test_curve_plan_continues_the_current_motion(small_cfg, contract):
    """Every mode leaves along the ego's heading (0) with its current velocity, whatever the
    state dropout hides from the encoder: the first step cannot jump in speed or heading."""
    cfg = dataclasses.replace(small_cfg.model, trajectory_basis_degree=9)
    model = build_model(cfg, seed=5, contract=contract).eval()
    xi = random_inputs(batch=2, seed=6)
    ivx = contract.channel("ego", "vx")
    xi["ego_state"][:, ivx] = [12.0, 3.0]
    xi["ego_state"][:, ivx + 1] = 0.0
    for training in (False, True):  # in training the SDE drops vx from the encoder's view
        model.train(training)
        torch.manual_seed(0)
        out = _run(model, as_torch(xi))
        traj = out["trajectories"]
        v1 = traj[:, :, 0, contract.channel("model_traj", "v")]
        h1 = torch.atan2(traj[:, :, 0, contract.channel("model_traj", "sin_h")], traj[:, :, 0, contract.channel("model_traj", "cos_h")])
        x1 = traj[:, :, 0, contract.channel("model_traj", "x")]
        assert torch.allclose(v1, torch.tensor([12.0, 3.0])[:, None].expand_as(v1), atol=0.3), v1
        assert torch.allclose(x1, torch.tensor([1.2, 0.3])[:, None].expand_as(x1), atol=0.05), x1
        assert h1.abs().max() < 0.05
