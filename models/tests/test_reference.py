"""Decoding along the route reference line (``emoe/reference.py``, ``reference_decode``)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import onnxruntime as ort
import torch

from emoe import reference as refline
from emoe.config import ConfigError
from emoe.export import export_model
from emoe.model import OUTPUT_NAMES, build_model
from emoe.sample import as_torch, random_inputs


def _arc(kappa: float, h0: float, off: float, spacing: float, origin: int, n: int) -> torch.Tensor:
    """A circular arc of curvature ``kappa`` by arc length (exact points), the ego ``off`` metres
    to its right at the origin point, heading ``h0`` there."""
    s = (np.arange(n) - origin) * spacing
    h = h0 + kappa * s
    if abs(kappa) < 1e-12:
        x, y = s * math.cos(h0), s * math.sin(h0)
    else:
        x = (np.sin(h) - math.sin(h0)) / kappa
        y = (math.cos(h0) - np.cos(h)) / kappa
    x, y = x - off * math.sin(h0), y + off * math.cos(h0)
    return torch.tensor(np.stack([x, y, np.cos(h), np.sin(h)], -1), dtype=torch.float32).unsqueeze(0)


def test_zero_offset_follows_the_line_and_the_origin_is_the_ego(contract):
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    ref = _arc(0.03, 0.3, 1.5, spacing, origin, n)
    u0, w0, t0 = refline.origin_frame(ref, origin)
    # the ego's own position comes back from its Frenet start
    xy, _ = refline.decode(ref, u0.view(1, 1), w0.view(1, 1), spacing, origin)
    assert torch.allclose(xy, torch.zeros(1, 1, 2), atol=1e-4), xy
    assert abs(float(w0) + 1.5) < 1e-4  # the line runs 1.5 m to the ego's left: the ego is at w = -1.5
    # along the line at w = 0: every point lies on the circle
    u = torch.linspace(0.0, 150.0, 60).view(1, -1)
    xy, d = refline.decode(ref, u, torch.zeros_like(u), spacing, origin)
    centre = ref[0, origin, :2] + torch.tensor([-math.sin(0.3), math.cos(0.3)]) / 0.03
    r = (xy[0] - centre).norm(dim=-1)
    assert (r - 1 / 0.03).abs().max() < 0.05, r
    assert torch.allclose(d.norm(dim=-1), torch.ones(1, 60), atol=1e-5)


def test_frenet_round_trip(contract):
    spacing, origin = refline.reference_geometry(contract)
    ref = _arc(-0.02, -0.1, 0.0, spacing, origin, contract.cap("N_R"))
    g = torch.Generator().manual_seed(0)
    uw = torch.stack([torch.rand(1, 50, generator=g) * 120, (torch.rand(1, 50, generator=g) - 0.5) * 6], -1)
    xy, _ = refline.decode(ref, uw[..., 0], uw[..., 1], spacing, origin)
    back = refline.to_frenet(ref, xy, spacing, origin)
    assert torch.allclose(back, uw, atol=0.05), (back - uw).abs().max()


def _same_weights(cfg_a, cfg_b, x, contract):
    """The outputs on ``x`` of two models of configs ``cfg_a`` and ``cfg_b`` with the same weights
    (``cfg_a``'s seed-5 initialisation): decoding options change no weights."""
    a = build_model(cfg_a, seed=5, contract=contract).eval()
    b = build_model(cfg_b, seed=5, contract=contract).eval()
    b.load_state_dict(a.state_dict())
    with torch.no_grad():
        return a(**as_torch(x)), b(**as_torch(x)), b


def _frenet_brute_force(ref: torch.Tensor, pts: torch.Tensor, spacing: float, origin: int) -> torch.Tensor:
    """The nearest segment by its point-pair differences, in float64: the definition."""
    ref, pts = ref.double(), pts.double()
    a, b = ref[:, :-1, 0:2], ref[:, 1:, 0:2]
    d = b - a
    rel = pts.unsqueeze(2) - a.unsqueeze(1)
    t = ((rel * d.unsqueeze(1)).sum(-1) / (d * d).sum(-1).unsqueeze(1)).clamp(0.0, 1.0)
    foot = a.unsqueeze(1) + t.unsqueeze(-1) * d.unsqueeze(1)
    j = ((pts.unsqueeze(2) - foot) ** 2).sum(-1).argmin(-1)
    tj = torch.gather(t, 2, j.unsqueeze(-1)).squeeze(-1)
    dj = torch.gather(d, 1, j.unsqueeze(-1).expand(-1, -1, 2))
    fj = torch.gather(foot, 2, j[..., None, None].expand(-1, -1, 1, 2)).squeeze(2)
    dj = dj / dj.norm(dim=-1, keepdim=True)
    off = pts - fj
    w = dj[..., 0] * off[..., 1] - dj[..., 1] * off[..., 0]
    return torch.stack([(j.double() + tj - origin) * spacing, w], -1)


def test_frenet_projection_is_the_nearest_segment(contract):
    # the projection written out from matrix products (fast in ONNX Runtime) and repaired among
    # the chosen segment's neighbours agrees with the definition near the line, where yielding
    # and the metrics look, on winding lines far from the ego
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    g = torch.Generator().manual_seed(0)
    h = torch.cumsum(torch.randn(32, n, generator=g) * 0.08, 1) + torch.rand(32, 1, generator=g) * 6
    xy = torch.cumsum(torch.stack([h.cos(), h.sin()], -1) * spacing, 1)
    ref = torch.cat([xy - xy[:, origin : origin + 1], h.cos().unsqueeze(-1), h.sin().unsqueeze(-1)], -1)
    pts = torch.randn(32, 256, 2, generator=g) * 40
    truth = _frenet_brute_force(ref, pts, spacing, origin)
    got = refline.to_frenet(ref, pts, spacing, origin).double()
    near = truth[..., 1].abs() < 4.0
    assert int(near.sum()) > 300, "too few points near the lines to test"
    err = (got - truth).abs()[near].amax(-1)
    assert float((err > 1e-3).double().mean()) < 1e-3, float(err.max())
    assert float(err.max()) < 0.05


def test_lateral_return_brings_the_offset_back_inside_the_bound(small_cfg, contract):
    from emoe.config import Config

    base = dataclasses.replace(small_cfg.model, trajectory_basis_degree=9, reference_decode=True)
    scenes = list(contract.raw["scenes"])
    held_cfg = dataclasses.replace(base, lateral_limit_m={s: 0.5 for s in scenes})
    back_cfg = dataclasses.replace(held_cfg, lateral_return_mps=0.5)
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    x = random_inputs(batch=1, seed=3)
    x["reference_line"] = _arc(0.0, 0.0, 2.0, spacing, origin, n).numpy()  # the ego 2 m right of the line
    a, b, _ = _same_weights(held_cfg, back_cfg, x, contract)
    ref = torch.from_numpy(x["reference_line"])
    wa = refline.to_frenet(ref, a["trajectories"][..., 0:2].reshape(1, -1, 2), spacing, origin)[..., 1].reshape(-1, 80)
    wb = refline.to_frenet(ref, b["trajectories"][..., 0:2].reshape(1, -1, 2), spacing, origin)[..., 1].reshape(-1, 80)
    # held: the offset now (2 m) allowed the whole horizon; returning: 2 - 0.5 t, at least 0.5
    assert float(wa.abs().amax()) <= 2.0 + 0.02
    t = torch.arange(1, 81) * 0.1
    assert bool((wb.abs() <= torch.clamp(2.0 - 0.5 * t, min=0.5) + 0.05).all()), float((wb.abs() - torch.clamp(2.0 - 0.5 * t, min=0.5)).max())
    assert float(wb[:, -1].abs().amax()) <= 0.55
    assert torch.allclose(a["probabilities"], b["probabilities"]), "the return changes no mode's score"
    try:
        Config(model=dataclasses.replace(base, lateral_return_mps=0.5)).resolved(contract)
    except ConfigError as e:
        assert "lateral_return_mps needs lateral_limit_m" in str(e)
    else:
        raise AssertionError("a return without a bound was accepted")


def test_a_held_mode_runs_parallel_to_the_line_whatever_the_ego_heading(small_cfg, contract):
    # the line runs at 0.3 rad to the ego's heading (the ego leaving a turn); a mode held at the
    # bound heads along the line, not along the ego's heading now (the heading change that the
    # bound once set to 0 kept the ego's heading, and a tracker following it drove off the road
    # at that angle)
    base = dataclasses.replace(small_cfg.model, trajectory_basis_degree=9, reference_decode=True)
    scenes = list(contract.raw["scenes"])
    cfg = dataclasses.replace(base, lateral_limit_m={s: 0.05 for s in scenes}, lateral_return_mps=5.0)
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    x = random_inputs(batch=2, seed=3)
    x["reference_line"] = np.concatenate([_arc(0.0, 0.3, 0.0, spacing, origin, n).numpy(),
                                          _arc(0.01, -0.4, 0.5, spacing, origin, n).numpy()])
    model = build_model(cfg, seed=5, contract=contract).eval()
    with torch.no_grad():
        out = model(**as_torch(x))
    traj = out["trajectories"]  # [2, K, T, C]: x, y, cos h, sin h, v
    ref = torch.from_numpy(x["reference_line"])
    _, d = refline.to_frenet_with_direction(ref, traj[..., 0:2].reshape(2, -1, 2), spacing, origin)
    heading = traj[..., 2:4].reshape(2, -1, 2)
    heading = heading / heading.norm(dim=-1, keepdim=True)
    # past the first second (the return to the line is over): the plan's heading is the line's
    late = torch.zeros(traj.shape[1], traj.shape[2], dtype=torch.bool)
    late[:, 10:] = True
    cos_err = (heading * d).sum(-1)[:, late.reshape(-1)]
    assert float(cos_err.min()) > math.cos(0.02), math.degrees(math.acos(float(cos_err.min())))


def test_beyond_the_line_it_goes_on_straight(contract):
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    ref = _arc(0.0, 0.0, 0.0, spacing, origin, n)
    end = (n - 1 - origin) * spacing
    xy, _ = refline.decode(ref, torch.tensor([[end + 30.0, -origin * spacing - 7.0]]), torch.tensor([[1.0, 0.0]]), spacing, origin)
    assert torch.allclose(xy[0, 0], torch.tensor([end + 30.0, 1.0]), atol=1e-3)
    assert torch.allclose(xy[0, 1], torch.tensor([-origin * spacing - 7.0, 0.0]), atol=1e-3)


def test_reference_model_starts_at_the_ego_and_exports_with_parity(small_cfg, contract, tmp_path):
    cfg = dataclasses.replace(small_cfg.model, trajectory_basis_degree=9, reference_decode=True)
    model = build_model(cfg, seed=5, contract=contract).eval()
    x = random_inputs(batch=2, seed=3)
    with torch.no_grad():
        out = model(**as_torch(x))
    traj = out["trajectories"]
    # 0.1 s after now every mode is within one step of the ego at its speed
    v = torch.from_numpy(x["ego_state"][:, :2]).norm(dim=-1)
    first = traj[:, :, 0, :2].norm(dim=-1)
    assert (first <= 0.1 * v[:, None] * 1.5 + 0.5).all(), (first, v)
    # a different line moves the plan: the model reads it
    y = dict(x)
    y["reference_line"] = random_inputs(batch=2, seed=99)["reference_line"]
    with torch.no_grad():
        moved = model(**as_torch(y))["trajectories"]
    assert (moved - traj).abs().max() > 0.1
    full = dataclasses.replace(small_cfg, model=cfg)
    info = export_model(model, tmp_path / "ref.onnx", full, seed=5)
    assert info["parity_max_abs"] < 1e-3
    sess = ort.InferenceSession(str(tmp_path / "ref.onnx"), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == [s.name for s in contract.model_inputs]
    got = sess.run(list(OUTPUT_NAMES), x)
    assert np.abs(got[0] - traj.numpy()).max() < 1e-3


def test_speed_envelope_is_where_the_lanes_end(contract):
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    mask = torch.zeros(3, n, dtype=torch.uint8)
    mask[0, 3:40] = 1  # lanes to point 39, then the straight continuation
    mask[1, :] = 1  # lanes to the line's last point: no end in sight
    # row 2: no lane at all (the straight fallback): no end either
    stop = refline.route_end_progress(mask, spacing, origin, 3.5)
    assert abs(float(stop[0]) - ((39 - origin) * spacing - 3.5)) < 1e-4
    assert float(stop[1]) > 1e3 and float(stop[2]) > 1e3


def _held(ref, mask, u, speed, u_start, contract, lat=2.5, dec=1.5, margin=3.5):
    spacing, origin = refline.reference_geometry(contract)
    v_allowed, stop = refline.speed_envelope(ref, mask, spacing, origin, lat, dec, margin)
    return refline.envelope_progress(u, speed, u_start, v_allowed, stop, 0.1, spacing, origin)[1:] + (stop,)


def test_speed_envelope_brakes_to_a_stand_before_the_route_end(contract):
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    ref = _arc(0.0, 0.0, 0.0, spacing, origin, n)
    mask = torch.zeros(1, n, dtype=torch.uint8)
    mask[0, : origin + 21] = 1  # lanes end 40 m ahead: stand at 36.5 m
    t = torch.arange(1, 81, dtype=torch.float32) * 0.1
    u = (10.0 * t).view(1, 1, -1)  # 10 m/s for 8 s: 80 m
    held, v, stop = _held(ref, mask, u, torch.full_like(u, 10.0), torch.zeros(1), contract)
    assert abs(float(stop) - 36.5) < 1e-4
    assert float(held.max()) <= 36.5 + 0.02
    assert float(held[0, 0, -1]) > 36.0  # it gets there
    step = torch.diff(torch.cat([torch.zeros(1, 1, 1), held], -1), dim=-1) / 0.1
    dv = step[0, 0, 1:] - step[0, 0, :-1]
    moving = step[0, 0, :-1] > 2.0  # the last 2 m interpolate the root linearly: a firmer last metre
    assert dv[moving].min() > -1.5 * 1.5 * 0.1, "braking harder than the envelope (the root is interpolated linearly between points 2 m apart)"
    assert float(held[0, 0, -1] - held[0, 0, -11]) < 0.3  # standing for the last second
    assert float(v[0, 0, -1]) < 1.5  # the speed channel: the envelope's at the point reached
    # a slow plan is untouched; one already past the end stands still; none goes backwards
    slow = (2.5 * t).view(1, 1, -1)
    same, _, _ = _held(ref, mask, slow, torch.full_like(slow, 2.5), torch.zeros(1), contract)
    assert torch.allclose(same, slow)
    past, _, _ = _held(ref, mask, u + 50.0, torch.full_like(u, 10.0), torch.tensor([50.0]), contract)
    assert float((past - 50.0).abs().max()) < 0.01
    back, _, _ = _held(ref, mask, -slow, torch.full_like(slow, 2.5), torch.zeros(1), contract)
    assert float(back.min()) >= 0.0


def test_speed_envelope_slows_for_a_curve(contract):
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    ref = _arc(0.1, 0.0, 0.0, spacing, origin, n)  # radius 10 m all along: sqrt(2.5 / 0.1) = 5 m/s
    mask = torch.ones(1, n, dtype=torch.uint8)
    t = torch.arange(1, 81, dtype=torch.float32) * 0.1
    u = (10.0 * t).view(1, 1, -1)
    held, v, stop = _held(ref, mask, u, torch.full_like(u, 10.0), torch.zeros(1), contract)
    assert float(stop) > 1e3  # lanes to the line's end: no stop
    step = torch.diff(torch.cat([torch.zeros(1, 1, 1), held], -1), dim=-1) / 0.1
    assert float(step.max()) < 5.0 * 1.05 and float(step.min()) > 5.0 * 0.9, step
    assert float(v.max()) < 5.0 * 1.05
    # the re-timed plan keeps the drawn path: an offset growing with progress stays that function
    spacing_, origin_ = refline.reference_geometry(contract)
    v_allowed, stop = refline.speed_envelope(ref, mask, spacing_, origin_, 2.5, 1.5, 3.5)
    knots, held2, _ = refline.envelope_progress(u, torch.full_like(u, 10.0), torch.zeros(1), v_allowed, stop, 0.1, spacing_, origin_)
    w = refline.along_path(knots, 0.05 * u, held2, torch.zeros(1), torch.zeros(1))
    assert torch.allclose(w, 0.05 * held2, atol=1e-4)
    # on a straight line without an end the same plan comes back unchanged
    straight = _arc(0.0, 0.0, 0.0, spacing, origin, n)
    same, _, _ = _held(straight, mask, u, torch.full_like(u, 10.0), torch.zeros(1), contract)
    assert torch.allclose(same, u, atol=1e-5)


def test_speed_envelope_model_never_plans_past_the_end(small_cfg, contract, tmp_path):
    cfg = dataclasses.replace(small_cfg.model, trajectory_basis_degree=9, reference_decode=True, speed_envelope=True)
    model = build_model(cfg, seed=5, contract=contract).eval()
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    x = random_inputs(batch=2, seed=3)
    x["reference_line"] = np.repeat(_arc(0.0, 0.0, 0.0, spacing, origin, n).numpy(), 2, axis=0)
    mask = np.zeros((2, n), dtype=np.uint8)
    mask[:, : origin + 8] = 1  # the lanes end 16 m ahead of the ego
    x["reference_mask"] = mask
    x["ego_state"][:, 0] = 12.0  # driving at 12 m/s
    with torch.no_grad():
        traj = model(**as_torch(x))["trajectories"]
    stop = 7 * spacing - cfg.route_end_margin_m
    assert float(traj[..., 0].max()) <= stop + 0.05, float(traj[..., 0].max())
    full = dataclasses.replace(small_cfg, model=cfg)
    info = export_model(model, tmp_path / "stop.onnx", full, seed=5)
    assert info["parity_max_abs"] < 1e-3


def test_speed_envelope_export_flag_is_refused_without_reference_decoding(tmp_path, capsys):
    from emoe.export import main

    # the default config decodes in the ego frame: the flag must not be silently ignored
    assert main(["--out", str(tmp_path / "m.onnx"), "--speed-envelope"]) == 2
    assert "speed_envelope needs reference_decode" in capsys.readouterr().err
    assert not (tmp_path / "m.onnx").exists()


def _recursion(u, u_start, v_allowed, u_stop, dt, spacing, origin, substeps=40):
    """The envelope step by step, as it is meant: each step goes to the plan's own (monotone,
    stopped) place or as far as driving at the allowed speed takes it, in fine Euler substeps."""
    b, k, t = u.shape
    a = torch.maximum(torch.cummax(u, dim=-1).values, u_start[:, None, None])
    a = torch.minimum(a, torch.maximum(u_stop, u_start)[:, None, None])
    x = u_start[:, None].expand(b, k).clone()
    out = torch.zeros_like(u)
    for i in range(t):
        free = x
        for _ in range(substeps):
            free = free + refline._at(v_allowed, free, spacing, origin) * (dt / substeps)
        x = torch.minimum(a[..., i], free)
        out[..., i] = x
    return out


def test_speed_envelope_closed_form_is_the_recursion(contract):
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    g = torch.Generator().manual_seed(4)
    ref = torch.cat([_arc(k, 0.0, 0.0, spacing, origin, n) for k in (0.0, 0.05, -0.12)])
    mask = torch.ones(3, n, dtype=torch.uint8)
    mask[2, origin + 30 :] = 0  # the third line's lanes end 60 m ahead
    v_allowed, stop = refline.speed_envelope(ref, mask, spacing, origin, 2.5, 1.5, 3.5)
    # plans of 5 modes with noisy speeds up to 20 m/s, some stopping and backing off
    steps = torch.rand(3, 5, 80, generator=g) * 2.0 - 0.2
    u_start = torch.tensor([0.0, 1.5, -0.5])
    u = torch.cumsum(steps, dim=-1) + u_start[:, None, None]
    knots, held, _ = refline.envelope_progress(u, torch.ones_like(u), u_start, v_allowed, stop, 0.1, spacing, origin)
    want = _recursion(u, u_start, v_allowed, stop, 0.1, spacing, origin)
    assert float((held - want).abs().max()) < 0.1, float((held - want).abs().max())
    assert bool((torch.diff(held, dim=-1) >= -1e-5).all()), "never backwards"
    assert bool((held <= knots + 1e-5).all()), "never ahead of the plan itself"
    assert float(held[2].max()) <= float(stop[2]) + 1e-4, "never past the stop"
    # the envelope caps: the fast plans are slowed on the tight curve
    assert float(held[2].max()) < float(u[2].max()) - 5.0
    # a plan inside the envelope comes back bit for bit
    slow = torch.cumsum(torch.full((3, 5, 80), 0.2), dim=-1) + u_start[:, None, None]
    _, same, _ = refline.envelope_progress(slow, torch.ones_like(slow), u_start, v_allowed, stop, 0.1, spacing, origin)
    assert torch.equal(same, slow)


def test_lateral_limit_holds_modes_beside_the_line_and_keeps_scores(small_cfg, contract, tmp_path):
    from emoe.config import ConfigError, Config

    base = dataclasses.replace(small_cfg.model, trajectory_basis_degree=9, reference_decode=True)
    scenes = list(contract.raw["scenes"])
    limited = dataclasses.replace(base, lateral_limit_m={s: 0.5 for s in scenes if s != "straight"})
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    x = random_inputs(batch=2, seed=3)
    x["reference_line"] = np.concatenate([_arc(0.0, 0.0, 0.2, spacing, origin, n).numpy(),
                                          _arc(-0.01, 0.0, -0.3, spacing, origin, n).numpy()])
    a, b, held = _same_weights(base, limited, x, contract)
    ref = torch.from_numpy(x["reference_line"])
    for out, scene in ((a, None), (b, b["scene_index"])):
        traj = out["trajectories"]
        uw = refline.to_frenet(ref, traj[..., 0:2].reshape(2, -1, 2), spacing, origin)
        w = uw[..., 1].abs().reshape(2, -1).amax(-1)
        if scene is None:
            assert float(w.min()) > 0.6, "the untrained free model wanders further than the bound (else this test proves nothing)"
        else:
            for i in range(2):
                bound = 1e4 if scenes[int(scene[i])] == "straight" else 0.5
                w0 = (0.2, 0.3)[i]
                assert float(w[i]) <= max(bound, w0) + 0.02, (i, float(w[i]))
    assert torch.allclose(a["probabilities"], b["probabilities"]), "the bound changes no mode's score"
    full = dataclasses.replace(small_cfg, model=limited)
    assert export_model(held, tmp_path / "lim.onnx", full, seed=5)["parity_max_abs"] < 1e-3
    with_bad = dataclasses.replace(base, lateral_limit_m={"motorway": 2.0})
    try:
        Config(model=with_bad).resolved(contract)
    except ConfigError as e:
        assert "motorway" in str(e) and "left_turn_junction" in str(e)
    else:
        raise AssertionError("an unknown scene name was accepted")


def test_lateral_limit_export_flag(tmp_path, capsys):
    from emoe.export import main, parse_lateral_limit

    assert parse_lateral_limit("left_turn_junction=2, u_turn=1.5") == {"left_turn_junction": 2.0, "u_turn": 1.5}
    assert main(["--out", str(tmp_path / "m.onnx"), "--lateral-limit", "left_turn_junction"]) == 2
    assert "SCENE=METRES" in capsys.readouterr().err
    # the default config decodes in the ego frame: refused, not ignored
    assert main(["--out", str(tmp_path / "m.onnx"), "--lateral-limit", "u_turn=2"]) == 2
    assert "lateral_limit_m needs reference_decode" in capsys.readouterr().err
    assert not (tmp_path / "m.onnx").exists()


def test_yield_stops_short_of_a_road_user_on_the_path_only(small_cfg, contract, tmp_path):
    cfg = dataclasses.replace(small_cfg.model, trajectory_basis_degree=9, reference_decode=True, speed_envelope=True,
                              yield_to_agents=True)
    model = build_model(cfg, seed=5, contract=contract).eval()
    free = build_model(dataclasses.replace(cfg, yield_to_agents=False), seed=5, contract=contract).eval()
    free.load_state_dict(model.state_dict())
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    x = random_inputs(batch=1, seed=3)
    x["reference_line"] = _arc(0.0, 0.0, 0.0, spacing, origin, n).numpy()
    x["reference_mask"] = np.ones((1, n), dtype=np.uint8)
    ego = {c: contract.channel("ego", c) for c in ("vx", "vy", "length", "width")}
    x["ego_state"][:] = 0.0
    x["ego_state"][0, ego["vx"]], x["ego_state"][0, ego["length"]], x["ego_state"][0, ego["width"]] = 8.0, 4.8, 2.0
    # the planner's untrained modes all go forward fast: hold them to > 60 m so a stop shows
    ch = {c: contract.channel("agent", c) for c in ("x", "y", "cos_h", "sin_h", "vx", "vy", "length", "width", "is_vehicle")}
    x["agents"][:] = 0.0
    x["agents_mask"][:] = 0
    x["static_mask"][:] = 0

    def put(i, px, py, vx=0.0):
        x["agents"][0, i, :, ch["x"]], x["agents"][0, i, :, ch["y"]] = px, py
        x["agents"][0, i, :, ch["cos_h"]], x["agents"][0, i, :, ch["vx"]] = 1.0, vx
        x["agents"][0, i, :, ch["length"]], x["agents"][0, i, :, ch["width"]] = 4.6, 1.9
        x["agents"][0, i, :, ch["is_vehicle"]] = 1.0
        x["agents_mask"][0, i, :] = 1

    put(0, 20.0, 3.6)  # the next lane: not on the path
    put(1, -12.0, 0.0, vx=8.0)  # behind, following: never a reason to stop
    put(3, -8.0, 0.0, vx=20.0)  # behind and faster: constant velocity carries it through the ego and
    # ahead within the horizon, still no reason to stop (it was standing short of such followers)
    with torch.no_grad():
        before = free(**as_torch(x))["trajectories"][..., 0]
        beside = model(**as_torch(x))["trajectories"][..., 0]
    assert float(before.max()) > 20.0, "the free modes must reach past the parked car, else this proves nothing"
    assert torch.allclose(before, beside, atol=1e-4), "a car in the next lane or behind changed the plan"
    put(2, 20.0, 0.2)  # standing in the ego's lane 20 m ahead
    with torch.no_grad():
        held = model(**as_torch(x))["trajectories"]
    gap = cfg.yield_gap_m + cfg.yield_headway_s * 8.0
    stand = 20.0 - 2.3 - 2.4 - gap  # its near end, the ego's half length, the gap
    assert float(held[..., 0].max()) <= stand + 0.05, (float(held[..., 0].max()), stand)
    assert float(held[..., 0].max()) > stand - 1.5, "it still gets close"
    full = dataclasses.replace(small_cfg, model=cfg)
    assert export_model(model, tmp_path / "yield.onnx", full, seed=5)["parity_max_abs"] < 1e-3
    # yield_scenes: where the router chose a scene not named, the modes do not yield
    with torch.no_grad():
        routed = int(model(**as_torch(x))["scene_index"][0])
    scenes = list(contract.scenes)
    others = [s for s in scenes if s != scenes[routed]]
    elsewhere = build_model(dataclasses.replace(cfg, yield_scenes=others), seed=5, contract=contract).eval()
    here = build_model(dataclasses.replace(cfg, yield_scenes=[scenes[routed]]), seed=5, contract=contract).eval()
    elsewhere.load_state_dict(model.state_dict())
    here.load_state_dict(model.state_dict())
    with torch.no_grad():
        unheld = elsewhere(**as_torch(x))["trajectories"]
        held_here = here(**as_torch(x))["trajectories"]
    assert torch.allclose(held_here, held, atol=1e-5)
    assert torch.allclose(unheld, free(**as_torch(x))["trajectories"], atol=1e-4)
    with pytest.raises(ConfigError, match="yield_scenes names scene"):
        dataclasses.replace(cfg, yield_scenes=["motorway"]).resolved(contract)
    with pytest.raises(ConfigError, match="yield_scenes needs yield_to_agents"):
        dataclasses.replace(cfg, yield_to_agents=False, yield_scenes=[scenes[0]]).resolved(contract)


def _held_cfg(small_cfg, contract, **extra):
    base = dataclasses.replace(small_cfg.model, trajectory_basis_degree=9, reference_decode=True, speed_envelope=True)
    scenes = list(contract.raw["scenes"])
    return dataclasses.replace(base, lateral_limit_m={s: 0.05 for s in scenes}, **extra)


def test_an_instant_return_puts_the_first_point_back_on_the_line(small_cfg, contract):
    # the ego 0.8 m beside the line (a right turn's exit): returning at 5 m/s the plan's first
    # point is still 0.3 m off and the tracker never closes the gap (session 12: DAC 88 % on the
    # right turns); at 50 m/s every point is within the bound
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    x = random_inputs(batch=2, seed=3)
    x["reference_line"] = np.concatenate([_arc(0.0, 0.0, 0.8, spacing, origin, n).numpy(),
                                          _arc(-0.05, 0.1, -0.8, spacing, origin, n).numpy()])
    x["reference_mask"] = np.ones_like(x["reference_mask"])
    first_offsets = {}
    slow, fast, _ = _same_weights(_held_cfg(small_cfg, contract, lateral_return_mps=5.0),
                                  _held_cfg(small_cfg, contract, lateral_return_mps=50.0), x, contract)
    for rate, o in ((5.0, slow), (50.0, fast)):
        traj = o["trajectories"]
        ref = torch.from_numpy(x["reference_line"])
        w = refline.to_frenet(ref, traj[..., 0:2].reshape(2, -1, 2), spacing, origin)[..., 1]
        first_offsets[rate] = float(w.reshape(2, traj.shape[1], traj.shape[2])[:, :, 0].abs().max())
    assert first_offsets[5.0] > 0.2, first_offsets
    assert first_offsets[50.0] < 0.06, first_offsets


def _on_a_straight_line(contract, seed: int) -> dict[str, np.ndarray]:
    """Two random samples whose reference line runs straight ahead of the ego, on lanes all along."""
    spacing, origin = refline.reference_geometry(contract)
    x = random_inputs(batch=2, seed=seed)
    x["reference_line"] = np.concatenate([_arc(0.0, 0.0, 0.0, spacing, origin, contract.cap("N_R")).numpy()] * 2)
    x["reference_mask"] = np.ones_like(x["reference_mask"])
    return x


def test_the_start_floor_moves_a_stopped_ego_and_leaves_a_moving_one_alone(small_cfg, contract):
    x = _on_a_straight_line(contract, seed=4)
    x["ego_state"][0, :2] = [0.0, 0.0]  # stopped
    x["ego_state"][1, :2] = [8.0, 0.0]  # moving: above the floor's 1 m/s
    a, b, _ = _same_weights(_held_cfg(small_cfg, contract, lateral_return_mps=50.0),
                            _held_cfg(small_cfg, contract, lateral_return_mps=50.0, start_floor_below_mps=1.0), x, contract)
    out = {0.0: a["trajectories"], 1.0: b["trajectories"]}
    # the moving ego: the same plans bit for bit
    assert torch.equal(out[0.0][1], out[1.0][1])
    # the stopped ego: each mode at least as far along as a 1 m/s^2 start, up to its own 8-s
    # progress (x is the progress on this straight line)
    s = out[1.0][0, :, :, 0]
    t = torch.arange(1, s.shape[-1] + 1, dtype=s.dtype) * 0.1
    go = out[0.0][0, :, -1, 0].clamp(min=0.0)
    want = torch.minimum(go[:, None], 0.5 * 1.0 * t * t)
    assert bool((s >= want - 0.05).all()), float((want - s).max())
    assert torch.allclose(a["probabilities"], b["probabilities"]), "the floor changes no mode's score"


def test_the_cruise_floor_drives_on_to_the_lane_limit_unless_a_road_user_is_on_the_path(small_cfg, contract, tmp_path):
    x = _on_a_straight_line(contract, seed=4)
    ego = {c: contract.channel("ego", c) for c in ("vx", "vy", "length", "width")}
    x["ego_state"][:] = 0.0
    x["ego_state"][:, ego["vx"]], x["ego_state"][:, ego["length"]], x["ego_state"][:, ego["width"]] = 8.0, 4.8, 2.0
    # the route lane under the ego, limit 20 m/s; no other polyline is on the route
    attr = {c: contract.channel("map_attr", c) for c in ("on_route", "speed_limit", "has_speed_limit")}
    px, py = contract.channel("map_point", "x"), contract.channel("map_point", "y")
    x["map_attrs"][:, :, attr["on_route"]] = 0.0
    x["map_attrs"][:, 0, [attr["on_route"], attr["speed_limit"], attr["has_speed_limit"]]] = [1.0, 20.0, 1.0]
    x["map_mask"][:, 0] = 1
    x["map_points_mask"][:, 0] = 1
    x["map_points"][:, 0, :, px] = np.arange(x["map_points"].shape[2], dtype=np.float32) * 2.0
    x["map_points"][:, 0, :, py] = 0.0
    x["agents_mask"][:] = 0
    x["static_mask"][:] = 0
    plain = _held_cfg(small_cfg, contract, lateral_return_mps=50.0, yield_to_agents=True)
    floored = dataclasses.replace(plain, cruise_floor_accel_mps2=1.0)
    a, b, _ = _same_weights(plain, floored, x, contract)
    # no road user: every mode at least as far along as 8 m/s rising at 1 m/s^2 towards 20
    t = torch.arange(1, 81, dtype=torch.float32) * 0.1
    v = torch.clamp(8.0 + t, max=20.0)
    want = torch.cumsum(0.5 * (torch.cat([torch.tensor([8.0]), v[:-1]]) + v) * 0.1, dim=0)
    s = b["trajectories"][..., 0]
    assert bool((s >= want - 0.1).all()), float((want - s).max())
    assert float((s - a["trajectories"][..., 0]).max()) > 5.0, "no mode was slower than the floor: this proves nothing"
    assert torch.allclose(a["probabilities"], b["probabilities"]), "the floor changes no mode's score"
    # a car standing in the lane 60 m ahead: every floored drive would meet it within 6 s, so
    # every mode is the network's own
    ch = {c: contract.channel("agent", c) for c in ("x", "y", "cos_h", "vx", "length", "width", "is_vehicle")}
    x["agents"][:, 0] = 0.0
    x["agents"][:, 0, :, ch["x"]], x["agents"][:, 0, :, ch["cos_h"]] = 60.0, 1.0
    x["agents"][:, 0, :, ch["length"]], x["agents"][:, 0, :, ch["width"]], x["agents"][:, 0, :, ch["is_vehicle"]] = 4.6, 1.9, 1.0
    x["agents_mask"][:, 0] = 1
    a, b, model = _same_weights(plain, floored, x, contract)
    assert torch.equal(a["trajectories"], b["trajectories"])
    full = dataclasses.replace(small_cfg, model=floored)
    assert export_model(model, tmp_path / "cruise.onnx", full, seed=5)["parity_max_abs"] < 1e-3


def test_a_turning_car_is_met_where_its_arc_takes_it(contract):
    # a car 10 m left of a straight path, driving along it at 5 m/s and turning right at 0.5 rad/s:
    # straight on it never comes near the path; on its arc (centre on the path at x = 30) it
    # reaches the path at x = 40 after pi s, where the ego, at 10 m/s, is then too
    spacing, origin = refline.reference_geometry(contract)
    ref = _arc(0.0, 0.0, 0.0, spacing, origin, contract.cap("N_R"))
    t = torch.arange(1, 81, dtype=torch.float32) * 0.1
    knots = (10.0 * t)[None, None, :]
    w_plan = torch.zeros_like(knots)
    boxes = torch.tensor([[[30.0, 10.0, 1.0, 0.0, 4.6, 1.9]]])
    velocity = torch.tensor([[[5.0, 0.0]]])
    valid = torch.ones(1, 1, dtype=torch.bool)
    args = (ref, knots, w_plan, torch.zeros(1), boxes, velocity, valid, torch.tensor([[4.8, 2.0]]), torch.tensor([10.0]),
            spacing, origin, 0.1, 6.0, 2.0, 0.5, 0.3)
    straight = refline.yield_stop(*args)
    still = refline.yield_stop(*args, yaw_rate=torch.zeros(1, 1))
    turning = refline.yield_stop(*args, yaw_rate=torch.tensor([[-0.5]]))
    assert float(straight[0, 0]) > 1.0e3, "straight on, the car stays 10 m beside the path"
    assert torch.allclose(still, straight), "a turn rate of 0 is straight on"
    assert float(turning[0, 0]) < 45.0, float(turning[0, 0])


def test_decoding_options_out_of_range_are_refused(small_cfg, contract):
    for bad in ({"lateral_return_mps": 101.0}, {"start_floor_below_mps": -1.0},
                {"start_floor_accel_mps2": 0.0}, {"held_heading_parallel": "yes"}, {"cruise_floor_accel_mps2": -1.0},
                {"cruise_floor_speed_factor": 0.0}, {"cruise_floor_clear_s": 9.0}):
        with pytest.raises(ConfigError):
            _held_cfg(small_cfg, contract, **bad).resolved(contract)


def _decode_plain(ref, u, w, spacing, origin):
    """``refline.decode`` written out on ``[..., 2]`` pairs (the form before session 22)."""
    b, r = ref.shape[0], ref.shape[1]
    pos = origin + u.reshape(b, -1) / spacing
    posc = pos.clamp(0.0, r - 1 - 1e-4)
    i0 = posc.floor()
    f = (posc - i0).unsqueeze(-1)
    idx0 = i0.to(torch.int64).unsqueeze(-1).expand(-1, -1, 4)
    p0, p1 = torch.gather(ref, 1, idx0), torch.gather(ref, 1, idx0 + 1)
    base = p0[..., 0:2] + f * (p1[..., 0:2] - p0[..., 0:2])
    d = p0[..., 2:4] + f * (p1[..., 2:4] - p0[..., 2:4])
    d = d / torch.sqrt((d * d).sum(-1, keepdim=True)).clamp(min=1e-6)
    base = base + ((pos - posc) * spacing).unsqueeze(-1) * d
    xy = base + w.reshape(b, -1).unsqueeze(-1) * torch.stack([-d[..., 1], d[..., 0]], dim=-1)
    return xy.reshape(*u.shape, 2), d.reshape(*u.shape, 2)


def _yield_plain(ref, knots, w_plan, u_start, boxes, velocity, valid, ego_size, ego_speed, spacing, origin, steps):
    """``refline.yield_stop`` as one loop over the modes, the others and the sample times."""
    out = torch.full(knots.shape[:2], 1.0e4)
    for bi in range(knots.shape[0]):
        for m in range(boxes.shape[1]):
            if not bool(valid[bi, m]):
                continue
            (x, y, c, s, length, width), v = boxes[bi, m].tolist(), velocity[bi, m]
            for ti, step in enumerate([None] + steps):
                t_s = 0.0 if step is None else (step + 1) * 0.1
                p = torch.tensor([[[x, y]]]) + v * t_s
                uw, d = refline.to_frenet_with_direction(ref[bi : bi + 1], p, spacing, origin)
                cos_rel = abs(c * float(d[0, 0, 0]) + s * float(d[0, 0, 1]))
                sin_rel = abs(float(d[0, 0, 0]) * s - float(d[0, 0, 1]) * c)
                along, beside = 0.5 * (cos_rel * length + sin_rel * width), 0.5 * (sin_rel * length + cos_rel * width)
                ua, wa = float(uw[0, 0, 0]), float(uw[0, 0, 1])
                if step is None:
                    if ua - along <= float(u_start[bi]) + 0.5 * float(ego_size[bi, 0]):
                        break  # not ahead of the ego's front now
                    continue
                half_len, gap = 0.5 * float(ego_size[bi, 0]), 2.0 + 0.5 * max(float(ego_speed[bi]), 0.0)
                for k in range(knots.shape[1]):
                    xk, wk = float(knots[bi, k, step]), float(w_plan[bi, k, step])
                    if (abs(wk - wa) < 0.5 * float(ego_size[bi, 1]) + beside + 0.3 and xk + half_len + gap > ua - along
                            and xk - half_len < ua + along):
                        out[bi, k] = min(float(out[bi, k]), ua - along - half_len - gap)
    return out


def test_the_channel_wise_decoding_is_the_plain_one(contract):
    # decode and yield_stop work on channels side by side (fast in ONNX Runtime); they give the
    # plain pairwise decoding bit for bit and the plain loop's stops
    spacing, origin = refline.reference_geometry(contract)
    n = contract.cap("N_R")
    g = torch.Generator().manual_seed(3)
    h = torch.cumsum(torch.randn(3, n, generator=g) * 0.05, 1)
    xy = torch.cumsum(torch.stack([h.cos(), h.sin()], -1) * spacing, 1)
    ref = torch.cat([xy - xy[:, origin : origin + 1], h.cos().unsqueeze(-1), h.sin().unsqueeze(-1)], -1)
    u = torch.rand(3, 6, 80, generator=g) * 120 - 10
    w = torch.randn(3, 6, 80, generator=g)
    got, want = refline.decode(ref, u, w, spacing, origin), _decode_plain(ref, u, w, spacing, origin)
    assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1])

    knots = refline.monotone_progress(torch.cumsum(torch.rand(3, 6, 80, generator=g) * 1.5, -1), torch.zeros(3))
    w_plan = torch.randn(3, 6, 80, generator=g) * 0.5
    m = 12
    at = torch.rand(3, m, generator=g) * 60
    pos, _ = refline.decode(ref, at, torch.randn(3, m, generator=g) * 2, spacing, origin)
    heading = torch.rand(3, m, generator=g) * 2 * math.pi
    boxes = torch.cat([pos, heading.cos()[..., None], heading.sin()[..., None],
                       torch.full((3, m, 1), 4.5), torch.full((3, m, 1), 1.9)], -1)
    velocity = torch.randn(3, m, 2, generator=g) * 3
    valid = torch.rand(3, m, generator=g) > 0.2
    ego_size, ego_speed, u_start = torch.tensor([[4.6, 1.9]] * 3), torch.tensor([0.0, 5.0, 12.0]), torch.zeros(3)
    stop = refline.yield_stop(ref, knots, w_plan, u_start, boxes, velocity, valid, ego_size, ego_speed, spacing, origin,
                              0.1, 2.5, 2.0, 0.5, 0.3)
    plain = _yield_plain(ref, knots, w_plan, u_start, boxes, velocity, valid, ego_size, ego_speed, spacing, origin,
                         [4, 9, 14, 19, 24])
    assert int((plain < 1.0e4).sum()) >= 3, "too few modes meet a road user to test"
    assert torch.allclose(stop, plain, atol=1e-4), (stop - plain).abs().max()


def test_the_speed_limit_caps_every_mode_on_the_lane_the_ego_is_on(small_cfg, contract):
    x = _on_a_straight_line(contract, seed=6)
    x["ego_state"][:, :2] = [15.0, 0.0]
    px, py = contract.channel("map_point", "x"), contract.channel("map_point", "y")
    route, lim, known = (contract.channel("map_attr", k) for k in ("on_route", "speed_limit", "has_speed_limit"))
    x["map_attrs"][..., route] = 0.0
    along = np.linspace(-20.0, 80.0, x["map_points"].shape[2])
    # batch 0: the ego's route lane (limit 8 m/s) through the ego, a faster route lane 20 m aside;
    # batch 1: no route lane, no cap
    for m, (dy, v) in enumerate(((0.0, 8.0), (20.0, 30.0))):
        x["map_mask"][0, m] = 1
        x["map_points_mask"][0, m] = 1
        x["map_points"][0, m, :, px], x["map_points"][0, m, :, py] = along, dy
        x["map_attrs"][0, m, route], x["map_attrs"][0, m, lim], x["map_attrs"][0, m, known] = 1.0, v, 1.0
    free, capped, model = _same_weights(_held_cfg(small_cfg, contract, lateral_return_mps=50.0),
                                        _held_cfg(small_cfg, contract, lateral_return_mps=50.0, speed_limit_factor=1.0), x, contract)
    assert torch.equal(capped["trajectories"][1], free["trajectories"][1]), "no route lane: no cap"
    with torch.no_grad():
        got = model._lane_speed_limit(torch.from_numpy(x["map_points"]), torch.from_numpy(x["map_points_mask"]).bool(),
                                      torch.from_numpy(x["map_attrs"]), torch.from_numpy(x["map_mask"]).bool())
    assert float(got[0]) == 8.0 and float(got[1]) > 1e8
    xy = capped["trajectories"][0, :, :, 0:2]
    steps = torch.cat([torch.zeros_like(xy[:, :1]), xy], dim=1).diff(dim=1).norm(dim=-1) / 0.1
    assert float(steps.max()) <= 8.0 * 1.01, float(steps.max())
    fast = free["trajectories"][0, :, :, 0:2]
    assert float(torch.cat([torch.zeros_like(fast[:, :1]), fast], dim=1).diff(dim=1).norm(dim=-1).max()) / 0.1 > 9.0, "the cap had work to do"
    with pytest.raises(ConfigError, match="speed_limit_factor"):
        _held_cfg(small_cfg, contract, speed_limit_factor=3.0).resolved(contract)
