"""Loss math (eqs. 7-12) on hand-built tensors."""

import math

import pytest
import torch

import dataclasses

from emoe.config import ConfigError, LossConfig
from emoe.losses import compute_losses, step_weights


def test_step_weights_interval_and_decay():
    w = step_weights(torch.tensor([[10, 20], [0, 0]]), 80, 0.02)
    assert w.shape == (2, 80)
    for t in range(1, 81):
        inside = 10 <= t <= 20
        assert w[0, t - 1].item() == pytest.approx(1.0 if inside else math.exp(-0.02 * t), rel=1e-6)
        assert w[1, t - 1].item() == pytest.approx(math.exp(-0.02 * t), rel=1e-6)  # (0, 0): no interval
    assert w[0, 0].item() == pytest.approx(math.exp(-0.02))
    assert w[0, 79].item() == pytest.approx(math.exp(-1.6))
    assert torch.equal(step_weights(torch.tensor([[10, 20]]), 80, 0.02, uniform=True), torch.ones(1, 80))


T = 4


def _case(contract, mode0_dx=None, mode1_dy=1.0, label=0, interval=(0, 0), agent_gap=3.0):
    """One sample, two modes, T = 4 steps, one agent. GT: x = 1..4, y = 0, heading 0, v = 1."""
    traj_ch = contract.num_channels("model_traj")
    ix, iy = contract.channel("model_traj", "x"), contract.channel("model_traj", "y")
    ic, iv = contract.channel("model_traj", "cos_h"), contract.channel("model_traj", "v")
    gt = torch.zeros(1, T, 4)
    gt[0, :, contract.channel("traj", "x")] = torch.arange(1.0, T + 1)
    gt[0, :, contract.channel("traj", "v")] = 1.0
    traj = torch.zeros(1, 2, T, traj_ch)
    traj[0, :, :, ix] = torch.arange(1.0, T + 1)
    traj[0, :, :, ic] = 1.0
    traj[0, :, :, iv] = 1.0
    traj[0, 1, :, iy] = mode1_dy
    if mode0_dx is not None:
        traj[0, 0, :, ix] = mode0_dx
    ego = torch.zeros(1, contract.num_channels("ego"))
    ego[0, contract.channel("ego", "length")] = 4.0
    ego[0, contract.channel("ego", "width")] = 2.0
    agents = torch.zeros(1, 1, 2, contract.num_channels("agent"))
    agents[..., contract.channel("agent", "length")] = 2.0
    agents[..., contract.channel("agent", "width")] = 2.0
    agent_fut = torch.zeros(1, 1, T, 3)
    # ego circle centre is 1 m ahead of the rear axle (overhang 1, length 4, one circle)
    agent_fut[0, 0, :, 0] = torch.arange(1.0, T + 1) + 1.0 + agent_gap
    pred = torch.zeros(1, 1, T, 4)
    pred[..., :2] = agent_fut[..., :2]
    pred[..., 2] = 1.0
    out = {
        "trajectories": traj,
        "mode_logits": torch.tensor([[0.0, math.log(3.0)]]),
        "scene_logits": torch.zeros(1, 7),
        "predictions": pred,
    }
    inputs = {"ego_state": ego, "agents": agents, "agents_mask": torch.ones(1, 1, 2, dtype=torch.uint8)}
    targets = {
        "gt_ego_future": gt,
        "gt_ego_future_mask": torch.ones(1, T, dtype=torch.uint8),
        "gt_agent_future": agent_fut,
        "gt_agent_future_mask": torch.ones(1, 1, T, dtype=torch.uint8),
        "scene_label": torch.tensor([2]),
        "interaction_interval": torch.tensor([list(interval)]),
        "interaction_labels": torch.tensor([[label]], dtype=torch.uint8),
    }
    return out, inputs, targets


CFG = LossConfig(ego_circles=1, agent_circles=1, ego_rear_overhang_m=1.0, order_weight=1.0, interaction_agent_weight=2.0)


def test_regression_classification_router(contract):
    out, inputs, targets = _case(contract)
    loss = compute_losses(out, inputs, targets, CFG, contract=contract)
    assert int(loss["best_mode"][0]) == 0
    assert loss["regression"].item() == pytest.approx(0.0, abs=1e-6)
    assert loss["classification"].item() == pytest.approx(math.log(4.0), rel=1e-5)  # p(mode 0) = 1/4
    assert loss["router"].item() == pytest.approx(math.log(7.0), rel=1e-5)
    # mode 0 off by 0.5 m in x at t = 2 only: L1 0.5 weighted exp(-0.04) / sum exp(-0.02 t)
    out["trajectories"][0, 0, 1, contract.channel("model_traj", "x")] += 0.5
    loss = compute_losses(out, inputs, targets, CFG, contract=contract)
    ws = [math.exp(-0.02 * t) for t in range(1, T + 1)]
    assert loss["regression"].item() == pytest.approx(0.5 * ws[1] / sum(ws), rel=1e-5)
    # inside an interaction interval covering t = 2 that step weighs 1
    targets["interaction_interval"] = torch.tensor([[2, 3]])
    loss = compute_losses(out, inputs, targets, CFG, contract=contract)
    ws2 = [1.0 if 2 <= t <= 3 else w for t, w in zip(range(1, T + 1), ws)]
    assert loss["regression"].item() == pytest.approx(0.5 * 1.0 / sum(ws2), rel=1e-5)
    # the no-interaction ablation weighs uniformly
    loss = compute_losses(out, inputs, targets, CFG, use_interaction=False, contract=contract)
    assert loss["regression"].item() == pytest.approx(0.5 / T, rel=1e-5)


def test_nearest_mode_is_selected(contract):
    out, inputs, targets = _case(contract, mode0_dx=torch.arange(1.0, T + 1) + 2.0, mode1_dy=0.5)
    loss = compute_losses(out, inputs, targets, CFG, contract=contract)
    assert int(loss["best_mode"][0]) == 1
    # L1 of mode 1 is 0.5 (y) at every step
    assert loss["regression"].item() == pytest.approx(0.5, rel=1e-5)
    assert loss["classification"].item() == pytest.approx(-math.log(0.75), rel=1e-5)


def test_anchor_assignment_targets_the_anchor_nearest_the_endpoint(contract):
    """With mode_assignment = "anchor" the assigned mode is the one whose anchor lies nearest the
    ground truth's endpoint (4, 0), even where the other mode's trajectory is nearer."""
    out, inputs, targets = _case(contract, mode0_dx=torch.arange(1.0, T + 1) + 2.0, mode1_dy=0.5)
    out["mode_anchors"] = torch.tensor([[[4.5, 0.0], [20.0, 5.0]]])
    cfg = dataclasses.replace(CFG, mode_assignment="anchor")
    loss = compute_losses(out, inputs, targets, cfg, contract=contract)
    assert int(loss["best_mode"][0]) == 0
    assert loss["regression"].item() == pytest.approx(2.0, rel=1e-5)  # mode 0 is 2 m off in x
    assert loss["classification"].item() == pytest.approx(math.log(4.0), rel=1e-5)
    # the endpoint is the last valid step: with steps 3-4 invalid it is (2, 0), nearer anchor 1 now
    out["mode_anchors"] = torch.tensor([[[4.5, 0.0], [2.0, 0.2]]])
    targets["gt_ego_future_mask"] = torch.tensor([[1, 1, 0, 0]], dtype=torch.uint8)
    assert int(compute_losses(out, inputs, targets, cfg, contract=contract)["best_mode"][0]) == 1
    with pytest.raises(ConfigError, match="mode_assignment"):
        dataclasses.replace(CFG, mode_assignment="closest").validate()


def test_collision_penetration(contract):
    r_ego, r_agent = math.sqrt(2.0**2 + 1.0**2), math.sqrt(1.0 + 1.0)
    out, inputs, targets = _case(contract, agent_gap=3.0, mode1_dy=1.0)
    loss = compute_losses(out, inputs, targets, CFG, contract=contract)
    pen0 = r_ego + r_agent - 3.0
    pen1 = r_ego + r_agent - math.sqrt(9.0 + 1.0)
    assert pen0 > 0 and pen1 > 0
    assert loss["collision"].item() == pytest.approx((pen0 + pen1) / 2, rel=1e-5)
    # an interacting agent weighs interaction_agent_weight
    out, inputs, targets = _case(contract, agent_gap=3.0, mode1_dy=1.0, label=2)
    loss = compute_losses(out, inputs, targets, CFG, contract=contract)
    assert loss["collision"].item() == pytest.approx(2.0 * (pen0 + pen1) / 2, rel=1e-5)
    # far away: no penalty
    out, inputs, targets = _case(contract, agent_gap=10.0)
    assert compute_losses(out, inputs, targets, CFG, contract=contract)["collision"].item() == 0.0


def test_overtake_yield_ordering(contract):
    slow = torch.arange(1.0, T + 1) * 0.5  # best mode travels half the ground truth's distance
    for label, expected in ((1, (0.5 + 1.0 + 1.5 + 2.0) / 4), (2, 0.0), (0, 0.0)):
        out, inputs, targets = _case(contract, mode0_dx=slow, mode1_dy=20.0, label=label, interval=(1, 4), agent_gap=50.0)
        loss = compute_losses(out, inputs, targets, CFG, contract=contract)
        assert int(loss["best_mode"][0]) == 0
        assert loss["order"].item() == pytest.approx(expected, rel=1e-5), label
    fast = torch.arange(1.0, T + 1) * 1.5
    out, inputs, targets = _case(contract, mode0_dx=fast, mode1_dy=20.0, label=2, interval=(3, 4), agent_gap=50.0)
    loss = compute_losses(out, inputs, targets, CFG, contract=contract)
    assert loss["order"].item() == pytest.approx((1.5 + 2.0) / 2, rel=1e-5)  # ahead by 1.5 and 2 m at t = 3, 4


def test_prediction_smooth_l1(contract):
    out, inputs, targets = _case(contract, agent_gap=50.0)
    assert compute_losses(out, inputs, targets, CFG, contract=contract)["prediction"].item() == pytest.approx(0.0, abs=1e-6)
    out["predictions"][0, 0, 1, 0] += 0.5  # smooth L1 (beta 1) of 0.5 = 0.125, over 4 valid steps
    out["predictions"][0, 0, 2, 1] += 3.0  # 3 - 0.5 = 2.5
    targets["gt_agent_future_mask"][0, 0, 3] = 0
    out["predictions"][0, 0, 3, 1] += 100.0  # an invalid step does not count
    loss = compute_losses(out, inputs, targets, CFG, contract=contract)
    assert loss["prediction"].item() == pytest.approx((0.125 + 2.5) / 3, rel=1e-5)


def test_total_is_the_weighted_sum(contract):
    out, inputs, targets = _case(contract, mode0_dx=torch.arange(1.0, T + 1) * 0.5, mode1_dy=20.0, label=1, interval=(1, 4))
    out["predictions"][0, 0, 1, 0] += 0.5
    cfg = LossConfig(
        w1_regression=0.5, w2_classification=2.0, w3_collision=3.0, w4_prediction=4.0, w5_router=5.0,
        ego_circles=1, agent_circles=1, order_weight=0.25, ego_rear_overhang_m=1.0,
    )
    loss = compute_losses(out, inputs, targets, cfg, contract=contract)
    parts = [loss[k].item() for k in ("regression", "classification", "collision", "order", "prediction", "router")]
    assert all(p > 0 for p in parts)
    reg, cls, col, order, pred, router = parts
    expected = 0.5 * reg + 2.0 * cls + 3.0 * (col + 0.25 * order) + 4.0 * pred + 5.0 * router
    assert loss["total"].item() == pytest.approx(expected, rel=1e-5)


def test_missing_target_is_named(contract):
    out, inputs, targets = _case(contract)
    del targets["interaction_labels"]
    with pytest.raises(KeyError, match="interaction_labels"):
        compute_losses(out, inputs, targets, CFG, contract=contract)


def test_collision_with_three_circles_each(contract):
    cfg = LossConfig(ego_circles=3, agent_circles=3, ego_rear_overhang_m=1.0)
    out, inputs, targets = _case(contract, agent_gap=5.0, mode1_dy=1.0)  # agent centre 6 m ahead of the rear axle
    inputs["ego_state"][0, contract.channel("ego", "length")] = 6.0
    # ego circles at 0, 2, 4 m (radius sqrt(2)); agent circles at 6 - 2/3, 6, 6 + 2/3 m (radius sqrt(1/9 + 1))
    r = math.sqrt(2.0) + math.sqrt(1.0 / 9.0 + 1.0)
    d0 = 6.0 - 2.0 / 3.0 - 4.0
    d1 = math.hypot(d0, 1.0)
    loss = compute_losses(out, inputs, targets, cfg, contract=contract)
    assert loss["collision"].item() == pytest.approx(((r - d0) + (r - d1)) / 2, rel=1e-5)


def test_default_overhang_puts_the_reference_point_at_the_box_centre(contract):
    """With the default (None) the ego footprint is centred on the reference point: a mode that
    passes an agent 2.4 m behind the reference point collides exactly when the rear half of a
    5 m box reaches it, not with a 1 m rear overhang."""
    from emoe.losses import box_circles

    xy = torch.zeros(1, 2)
    one = torch.ones(1)
    centres, r = box_circles(xy, one, 0 * one, 5.0 * one, 2.0 * one, 5, 2.5 * one)
    assert torch.allclose(centres[0, :, 0], torch.tensor([-2.0, -1.0, 0.0, 1.0, 2.0]))
    assert LossConfig().ego_rear_overhang_m is None
    LossConfig().validate()


def _crowd(contract, n_agents, near):
    """One sample, 24 modes fanned out, ``n_agents`` agents of which the first ``near`` sit on the
    modes' paths (within reach) and the rest 60 m or more away."""
    g = torch.Generator().manual_seed(0)
    traj_ch = contract.num_channels("model_traj")
    ix, iy = contract.channel("model_traj", "x"), contract.channel("model_traj", "y")
    ic = contract.channel("model_traj", "cos_h")
    k, t = 24, 8
    steps = torch.arange(1.0, t + 1)
    traj = torch.zeros(1, k, t, traj_ch)
    traj[0, :, :, ix] = steps
    traj[0, :, :, iy] = torch.linspace(-3, 3, k)[:, None] * steps / t
    traj[0, :, :, ic] = 1.0
    traj.requires_grad_(True)
    agent_fut = torch.zeros(1, n_agents, t, 3)
    agent_fut[0, :near, :, 0] = steps + torch.rand(near, 1, generator=g) * 4
    agent_fut[0, :near, :, 1] = torch.rand(near, 1, generator=g) * 4 - 2
    agent_fut[0, near:, :, 0] = 60.0 + 10 * torch.rand(n_agents - near, 1, generator=g)
    agents = torch.zeros(1, n_agents, 2, contract.num_channels("agent"))
    agents[..., contract.channel("agent", "length")] = 4.5
    agents[..., contract.channel("agent", "width")] = 2.0
    ego = torch.zeros(1, contract.num_channels("ego"))
    ego[0, contract.channel("ego", "length")] = 5.0
    ego[0, contract.channel("ego", "width")] = 2.0
    gt = torch.zeros(1, t, 4)
    gt[0, :, contract.channel("traj", "x")] = steps
    out = {"trajectories": traj, "mode_logits": torch.zeros(1, k), "scene_logits": torch.zeros(1, 7), "predictions": torch.zeros(1, n_agents, t, 4)}
    inputs = {"ego_state": ego, "agents": agents, "agents_mask": torch.ones(1, n_agents, 2, dtype=torch.uint8)}
    targets = {
        "gt_ego_future": gt,
        "gt_ego_future_mask": torch.ones(1, t, dtype=torch.uint8),
        "gt_agent_future": agent_fut,
        "gt_agent_future_mask": torch.ones(1, n_agents, t, dtype=torch.uint8),
        "scene_label": torch.tensor([3]),
        "interaction_interval": torch.tensor([[0, 0]]),
        "interaction_labels": torch.zeros(1, n_agents, dtype=torch.uint8),
    }
    return out, inputs, targets


def test_collision_pairs_only_the_nearest_agents_and_is_exact_while_they_are_few(contract):
    out, inputs, targets = _crowd(contract, n_agents=30, near=5)
    full = compute_losses(out, inputs, targets, LossConfig(collision_agents=0), contract=contract)["collision"]
    (g_full,) = torch.autograd.grad(full, out["trajectories"])
    capped = compute_losses(out, inputs, targets, LossConfig(collision_agents=8), contract=contract)["collision"]
    (g_capped,) = torch.autograd.grad(capped, out["trajectories"])
    assert full.item() > 0.1
    assert capped.item() == pytest.approx(full.item(), rel=1e-6)
    assert torch.allclose(g_full, g_capped, atol=1e-7)
    # more agents within reach than the cap: the capped term leaves some out, never adds any
    out, inputs, targets = _crowd(contract, n_agents=30, near=20)
    full = compute_losses(out, inputs, targets, LossConfig(collision_agents=0), contract=contract)["collision"].item()
    capped = compute_losses(out, inputs, targets, LossConfig(collision_agents=8), contract=contract)["collision"].item()
    assert 0 < capped < full


def _straight_lane_inputs(contract, half_width=1.75, boundaries=True):
    """One vehicle lane along x from -10 to 90 m (centreline y = 0), its boundaries at
    +-half_width (or none), and an ego box of 4 x 2 m."""
    m, p = contract.cap("N_M"), contract.cap("L_P")
    pts = torch.zeros(1, m, p, contract.num_channels("map_point"))
    x = torch.linspace(-10.0, 90.0, p)
    pts[0, 0, :, contract.channel("map_point", "x")] = x
    pts[0, 0, :, contract.channel("map_point", "cos_d")] = 1.0
    if boundaries:
        pts[0, 0, :, contract.channel("map_point", "left_dy")] = half_width
        pts[0, 0, :, contract.channel("map_point", "right_dy")] = -half_width
    pmask = torch.zeros(1, m, p, dtype=torch.uint8)
    pmask[0, 0] = 1
    attrs = torch.zeros(1, m, contract.num_channels("map_attr"))
    attrs[0, 0, contract.channel("map_attr", "is_vehicle_lane")] = 1.0
    # a crosswalk polyline beside the lane is not drivable area for this loss
    pts[0, 1, :, contract.channel("map_point", "x")] = x
    pts[0, 1, :, contract.channel("map_point", "y")] = 6.0
    pmask[0, 1] = 1
    attrs[0, 1, contract.channel("map_attr", "is_crosswalk")] = 1.0
    mmask = torch.zeros(1, m, dtype=torch.uint8)
    mmask[0, :2] = 1
    ego = torch.zeros(1, contract.num_channels("ego"))
    ego[0, contract.channel("ego", "length")] = 4.0
    ego[0, contract.channel("ego", "width")] = 2.0
    return {"ego_state": ego, "map_points": pts, "map_points_mask": pmask, "map_attrs": attrs, "map_mask": mmask}


def test_drivable_area_loss_is_the_distance_the_box_leaves_the_lane(contract):
    from emoe.losses import drivable_area_loss

    inputs = _straight_lane_inputs(contract)
    cfg = LossConfig(drivable_horizon_steps=8, drivable_step_stride=1)
    t = 8
    xy = torch.zeros(1, 3, t, 2)
    xy[..., 0] = torch.arange(1.0, t + 1)
    xy[0, 1, :, 1] = 1.5  # the box's left edge at y = 2.5: 0.75 m outside the 1.75 m boundary
    xy[0, 2, :, 1] = 6.0  # on the crosswalk, 5 m from the lane: the corners are 3.25-5.25 m out
    cos_h, sin_h = torch.ones(1, 3, t), torch.zeros(1, 3, t)
    xy.requires_grad_(True)
    loss, outside = drivable_area_loss(xy, cos_h, sin_h, inputs, cfg, contract)
    assert outside.shape == (1, 3, t, 4)
    assert outside[0, 0].abs().max().item() == 0.0
    # two corners on the left, 0.75 m out; the right ones inside
    assert sorted(outside[0, 1, 0].tolist()) == pytest.approx([0.0, 0.0, 0.75, 0.75], abs=1e-5)
    assert sorted(outside[0, 2, 0].tolist()) == pytest.approx([3.25, 3.25, 5.25, 5.25], abs=1e-5)
    assert loss.item() == pytest.approx((2 * 0.75 + 2 * 3.25 + 2 * 5.25) / 12, abs=1e-5)
    loss.backward()
    # the gradient pulls the offset box back towards the lane (descending lowers y)
    assert xy.grad[0, 1, :, 1].min().item() > 0
    assert xy.grad[0, 0].abs().max().item() == 0.0


def test_drivable_area_loss_checks_only_the_horizon_and_the_radius(contract):
    from emoe.losses import drivable_area_loss

    inputs = _straight_lane_inputs(contract, boundaries=False)  # the default half width
    cfg = LossConfig(drivable_horizon_steps=4, drivable_step_stride=2, drivable_radius_m=50.0, drivable_default_half_width_m=2.0)
    xy = torch.zeros(1, 1, 8, 2)
    xy[..., 0] = torch.tensor([1.0, 2, 3, 4, 5, 6, 7, 8])
    xy[0, 0, 1, 1] = 2.0  # step 2 (checked) is 1 m out with the 2 m default half width
    xy[0, 0, 5:, 1] = 10.0  # beyond the horizon: not checked
    loss, outside = drivable_area_loss(xy, torch.ones(1, 1, 8), torch.zeros(1, 1, 8), inputs, cfg, contract)
    assert outside.shape == (1, 1, 2, 4)  # steps 2 and 4 (0-based 1 and 3)
    assert sorted(outside[0, 0, 0].tolist()) == pytest.approx([0.0, 0.0, 1.0, 1.0], abs=1e-5)
    assert outside[0, 0, 1].abs().max().item() == 0.0
    far = xy.clone()
    far[0, 0, :, 0] += 100.0  # every step beyond the radius: nothing checked, loss 0
    loss, outside = drivable_area_loss(far, torch.ones(1, 1, 8), torch.zeros(1, 1, 8), inputs, cfg, contract)
    assert loss.item() == 0.0


def test_drivable_term_enters_the_total(contract):
    out, inputs, targets = _case(contract)
    inputs.update({k: v for k, v in _straight_lane_inputs(contract).items() if k != "ego_state"})
    out["trajectories"][0, 1, :, contract.channel("model_traj", "y")] = 5.0
    base = compute_losses(out, inputs, targets, CFG, contract=contract)
    with_da = compute_losses(out, inputs, targets, dataclasses.replace(CFG, w6_drivable=2.0, drivable_step_stride=1), contract=contract)
    assert base["drivable"].item() == 0.0
    assert with_da["drivable"].item() > 0.5
    assert with_da["total"].item() == pytest.approx(base["total"].item() + 2.0 * with_da["drivable"].item(), rel=1e-5)
