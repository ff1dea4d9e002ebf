//! Hand-computed cases for `Tensorizer::tensorize`: transform, ordering, padding, truncation,
//! resampling, masks, errors. Every output is also checked with `validate_feature_tensors`.

mod common;

use common::*;
use core::f64::consts::FRAC_PI_2;
use ipc_types::prelude::*;
use tensorizer::{TensorizeError, Tensorizer, TensorizerConfig};

#[test]
fn rotation_and_translation_into_the_ego_frame() {
    // ego at (10, 5) facing north (+y map) at 4 m/s: ego x = map +y, ego y (left) = map -x
    let mut f = frame_with_ego(10.0, 5.0, FRAC_PI_2, 0.0, 4.0);
    f.ego.ax_mps2 = 0.5;
    f.ego.yaw_rate_radps = 0.1;
    let ahead = push_agent(&mut f, 1, 10.0, 15.0, FRAC_PI_2);
    f.agents[ahead].history[T_H - 1].vy = 3.0; // moving north = forward in the ego frame
    push_agent(&mut f, 2, 7.0, 5.0, 0.0); // 3 m west = 3 m to the left, facing east = right
    let (out, stats) = run(&f);
    assert_eq!(stats.agents_kept, 2);
    assert_eq!(out.map_from_ego, [10.0, 5.0, FRAC_PI_2]);
    // ego: velocity rotated into the ego frame, the rest copied
    assert!(close(out.ego_state[0], 4.0, 1e-6) && close(out.ego_state[1], 0.0, 1e-6));
    assert_eq!(out.ego_state[2], 0.5);
    assert_eq!(out.ego_state[4], 0.1);
    assert_eq!(out.ego_state[6], 4.8);
    // nearest first: the agent 3 m to the left, then the one 10 m ahead
    assert_eq!(&out.agent_track_ids[..2], &[2, 1]);
    let left = out.agents[0][T_H - 1];
    assert!(
        close(left[0], 0.0, 1e-5) && close(left[1], 3.0, 1e-5),
        "{left:?}"
    );
    // heading east seen from a north-facing ego: -pi/2, cos 0 sin -1
    assert!(
        close(left[2], 0.0, 1e-6) && close(left[3], -1.0, 1e-6),
        "{left:?}"
    );
    let front = out.agents[1][T_H - 1];
    assert!(
        close(front[0], 10.0, 1e-5) && close(front[1], 0.0, 1e-5),
        "{front:?}"
    );
    assert!(close(front[2], 1.0, 1e-6) && close(front[3], 0.0, 1e-6));
    assert!(
        close(front[4], 3.0, 1e-6) && close(front[5], 0.0, 1e-6),
        "velocity {front:?}"
    );
    // size and one-hot (vehicle)
    assert_eq!(&front[6..], &[4.5, 1.9, 1.0, 0.0, 0.0]);
}

#[test]
fn agents_nearest_first_ties_by_track_id_and_invalid_now_dropped() {
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    push_agent(&mut f, 30, 30.0, 0.0, 0.0);
    push_agent(&mut f, 10, 0.0, -10.0, 0.0);
    push_agent(&mut f, 9, -15.0, 0.0, 0.0);
    push_agent(&mut f, 4, 0.0, 15.0, 0.0);
    push_agent(&mut f, 20, 20.0, 0.0, 0.0);
    let gone = push_agent(&mut f, 1, 1.0, 0.0, 0.0);
    f.agents[gone].history_valid[T_H - 1] = 0; // seen before, not now
    let (out, stats) = run(&f);
    assert_eq!(stats.agents_in_range, 5);
    assert_eq!(&out.agent_track_ids[..6], &[10, 4, 9, 20, 30, 0]);
    assert_eq!(out.agent_count, 5);
    assert_eq!(out.header.flags & flags::TRUNCATED, 0);
}

#[test]
fn history_gaps_are_masked_and_zero() {
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    let a = push_agent(&mut f, 5, 12.0, 3.0, 0.0);
    for t in 0..5 {
        f.agents[a].history_valid[t] = 0;
        f.agents[a].history[t].x = 999.0; // meaningless where invalid: must not leak
    }
    f.agents[a].agent_type = agent_type::PEDESTRIAN;
    let (out, _) = run(&f);
    for t in 0..T_H {
        let valid = t >= 5;
        assert_eq!(out.agents_mask[0][t], u8::from(valid), "step {t}");
        if valid {
            assert_eq!(out.agents[0][t][0], 12.0);
            assert_eq!(
                &out.agents[0][t][8..],
                &[0.0, 1.0, 0.0],
                "pedestrian one-hot"
            );
        } else {
            assert_eq!(out.agents[0][t], [0.0; AGENT_CH], "step {t}");
        }
    }
}

#[test]
fn padding_is_zero_even_over_a_dirty_buffer() {
    let mut f = frame_with_ego(3.0, -2.0, 0.3, 1.0, 0.0);
    push_agent(&mut f, 1, 10.0, 0.0, 0.0);
    push_static(&mut f, 2, 5.0, 1.0, static_kind::BARRIER);
    push_lane(&mut f, 3, [-20.0, 0.0], [20.0, 0.0], 5, 1.75);
    let (clean, _) = run(&f);

    let mut dirty = FeatureTensors::boxed_zeroed();
    dirty.agents.as_flattened_mut().as_flattened_mut().fill(7.0);
    dirty.agents_mask.as_flattened_mut().fill(1);
    dirty
        .map_points
        .as_flattened_mut()
        .as_flattened_mut()
        .fill(-3.0);
    dirty.map_attrs.as_flattened_mut().fill(2.0);
    dirty.static_objects.as_flattened_mut().fill(9.0);
    dirty.agent_track_ids.fill(77);
    dirty._pad = 0xdead;
    let mut t = Tensorizer::new(TensorizerConfig::default());
    t.tensorize(&f, &mut dirty).expect("valid frame");
    assert_eq!(bytes(&dirty), bytes(&clean), "every byte rewritten");
    assert_eq!(clean.agents[1], [[0.0; AGENT_CH]; T_H]);
    assert_eq!(clean.agents_mask[1], [0; T_H]);
    assert_eq!(clean.agent_track_ids[1], 0);
    assert_eq!(clean.static_mask[1], 0);
    assert_eq!(clean.map_mask[1], 0);
    assert_eq!(clean.map_points[1], [[0.0; MAP_POINT_CH]; L_P]);
}

#[test]
fn truncation_when_the_scene_holds_more_than_capacity() {
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    // 60 agents at 1, 2, ..., 60 m ahead, pushed farthest first
    for k in (1..=60u64).rev() {
        push_agent(&mut f, 1000 + k, k as f64, 0.0, 0.0);
    }
    for k in 1..=20u64 {
        push_static(&mut f, k, 0.0, k as f64, static_kind::OTHER);
    }
    // 120 parallel lanes 1 m apart, each 10 m long
    for k in 0..120u64 {
        let y = k as f32 - 60.0;
        push_lane(&mut f, k, [-5.0, y], [5.0, y], 2, 0.5);
    }
    let (out, stats) = run(&f);
    assert!(stats.truncated);
    assert_ne!(out.header.flags & flags::TRUNCATED, 0);
    assert_eq!((stats.agents_in_range, stats.agents_kept), (60, N_A as u32));
    assert_eq!(out.agent_count as usize, N_A);
    // the nearest 48 survive, in order
    for (a, id) in out.agent_track_ids.iter().enumerate() {
        assert_eq!(*id, 1001 + a as u64);
    }
    assert_eq!(out.static_count as usize, N_S);
    assert_eq!(out.static_objects[N_S - 1][1], N_S as f32);
    assert_eq!(out.map_count as usize, N_M);
    assert_eq!(stats.map_in_range, 120);
    // the farthest kept lane is 48 m to one side (lanes at |y| <= 47 and one at -48 by id)
    let max_abs_y = (0..N_M)
        .map(|m| out.map_points[m][0][1].abs())
        .fold(0.0f32, f32::max);
    assert_eq!(max_abs_y, 48.0);
}

#[test]
fn the_max_counts_keep_the_nearest_and_are_not_a_truncation() {
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    for k in (1..=30u64).rev() {
        push_agent(&mut f, 1000 + k, k as f64, 0.0, 0.0);
    }
    for k in 1..=10u64 {
        push_static(&mut f, k, 0.0, k as f64, static_kind::OTHER);
    }
    for k in 0..40u64 {
        let y = k as f32 - 20.0;
        push_lane(&mut f, k, [-5.0, y], [5.0, y], 2, 0.5);
    }
    let config = TensorizerConfig {
        max_agents: 8,
        max_static_objects: 3,
        max_map_polylines: 12,
        ..TensorizerConfig::default()
    };
    config.validate().expect("valid caps");
    let mut t = Tensorizer::new(config);
    let mut out = FeatureTensors::boxed_zeroed();
    let stats = t.tensorize(&f, &mut out).expect("valid frame");
    // all within capacity: what the caps leave out is out of scope, not a truncation
    assert!(!stats.truncated);
    assert_eq!(out.header.flags & flags::TRUNCATED, 0);
    assert_eq!((stats.agents_in_range, stats.agents_kept), (30, 8));
    assert_eq!(out.agent_count, 8);
    for (a, id) in out.agent_track_ids.iter().enumerate() {
        assert_eq!(*id, if a < 8 { 1001 + a as u64 } else { 0 }, "slot {a}");
    }
    assert_eq!(out.static_count, 3);
    assert_eq!(out.static_mask.iter().filter(|&&m| m == 1).count(), 3);
    assert_eq!(out.map_count, 12);
    assert_eq!(out.map_mask.iter().filter(|&&m| m == 1).count(), 12);
    // the nearest twelve lanes: |y| <= 6
    let max_abs_y = (0..12)
        .map(|m| out.map_points[m][0][1].abs())
        .fold(0.0f32, f32::max);
    assert_eq!(max_abs_y, 6.0);
    // a cap above capacity is refused, naming the key
    let e = TensorizerConfig {
        max_agents: N_A + 1,
        ..TensorizerConfig::default()
    }
    .validate()
    .expect_err("above N_A");
    assert!(e.to_string().contains("max_agents"), "{e}");
}

#[test]
fn nothing_truncated_at_exact_capacity() {
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    for k in 0..N_A as u64 {
        push_agent(&mut f, k + 1, k as f64 + 1.0, 0.0, 0.0);
    }
    let (out, stats) = run(&f);
    assert!(!stats.truncated);
    assert_eq!(out.header.flags & flags::TRUNCATED, 0);
    assert_eq!(out.agent_count as usize, N_A);
}

#[test]
fn a_long_lane_is_clipped_to_the_radius_and_resampled() {
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    push_lane(&mut f, 42, [-100.0, 2.0], [100.0, 2.0], 3, 1.75);
    f.lanes[0].has_speed_limit = 1;
    f.lanes[0].speed_limit_mps = 13.9;
    f.lanes[0].traffic_light = traffic_light::RED;
    f.lanes[0].is_intersection = tristate::YES;
    let (out, stats) = run(&f);
    assert_eq!(stats.lanes_kept, 1);
    // inside 80 m: x in [-sqrt(80^2 - 2^2), +sqrt(...)], 20 points evenly spaced
    let half = (80.0f64 * 80.0 - 4.0).sqrt();
    for k in 0..L_P {
        let want_x = -half + 2.0 * half * k as f64 / (L_P - 1) as f64;
        let p = out.map_points[0][k];
        assert!(
            close(p[0], want_x as f32, 1e-3),
            "point {k}: {p:?} want x {want_x}"
        );
        assert!(close(p[1], 2.0, 1e-5));
        assert_eq!((p[2], p[3]), (1.0, 0.0), "direction along +x");
        // left boundary 1.75 m to the left (+y), right 1.75 m to the right
        assert!(close(p[4], 0.0, 1e-4) && close(p[5], 1.75, 1e-4), "{p:?}");
        assert!(close(p[6], 0.0, 1e-4) && close(p[7], -1.75, 1e-4), "{p:?}");
        assert_eq!(out.map_points_mask[0][k], 1);
    }
    assert_eq!(
        out.map_attrs[0],
        [1.0, 0.0, 0.0, 0.0, 0.0, 13.9, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    );
}

#[test]
fn boundaries_rotate_with_the_ego_and_missing_ones_are_zero() {
    // ego facing north; lane running north 3 m to the ego's right (map +x)
    let mut f = frame_with_ego(0.0, 0.0, FRAC_PI_2, 0.0, 0.0);
    push_lane(&mut f, 1, [3.0, -10.0], [3.0, 10.0], 4, 1.5);
    f.lanes[0].right_boundary.count = 0;
    let (out, _) = run(&f);
    let p = out.map_points[0][0];
    assert!(close(p[0], -10.0, 1e-4) && close(p[1], -3.0, 1e-4), "{p:?}");
    assert!(close(p[2], 1.0, 1e-6) && close(p[3], 0.0, 1e-6));
    // the lane's left (map -x) is the ego's left (+y)
    assert!(close(p[4], 0.0, 1e-4) && close(p[5], 1.5, 1e-4), "{p:?}");
    assert_eq!((p[6], p[7]), (0.0, 0.0));
}

#[test]
fn route_lanes_first_then_by_distance_crosswalks_included() {
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    push_lane(&mut f, 100, [-5.0, 5.0], [5.0, 5.0], 2, 1.0); // 5 m
    let far_route = push_lane(&mut f, 200, [-5.0, 40.0], [5.0, 40.0], 2, 1.0); // 40 m
    f.lanes[far_route].on_route = 1;
    push_lane(&mut f, 50, [-5.0, -9.0], [5.0, -9.0], 2, 1.0); // 9 m
    // a 2 m x 2 m crosswalk square whose nearest edge is 7 m ahead
    set_polyline(
        &mut f.crosswalks[0],
        &[[7.0, -1.0], [9.0, -1.0], [9.0, 1.0], [7.0, 1.0]],
    );
    f.crosswalk_count = 1;
    let (out, stats) = run(&f);
    assert_eq!((stats.lanes_kept, stats.crosswalks_kept), (3, 1));
    // order: route lane (y 40), lane at 5 m, crosswalk at 7 m, lane at 9 m
    let ys: Vec<f32> = (0..4).map(|m| out.map_points[m][0][1]).collect();
    assert_eq!(ys[0], 40.0);
    assert_eq!(out.map_attrs[0][4], 1.0, "on_route");
    assert_eq!(ys[1], 5.0);
    assert_eq!(out.map_attrs[2][3], 1.0, "is_crosswalk");
    assert_eq!(out.map_attrs[2][8], 1.0, "crosswalk traffic light unknown");
    assert_eq!(ys[3], -9.0);
    // the crosswalk polygon is closed: 8 m of outline, first point = last point
    let cw = &out.map_points[2];
    assert_eq!((cw[0][0], cw[0][1]), (7.0, -1.0));
    assert!(close(cw[L_P - 1][0], 7.0, 1e-5) && close(cw[L_P - 1][1], -1.0, 1e-5));
    assert_eq!(&cw[0][4..], &[0.0; 4], "no boundaries for a crosswalk");
    assert_eq!(out.map_count, 4);
}

#[test]
fn lanes_beyond_the_radius_are_left_out_without_truncation() {
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    push_lane(&mut f, 1, [-5.0, 81.0], [5.0, 81.0], 2, 1.0);
    push_lane(&mut f, 2, [-5.0, 79.0], [5.0, 79.0], 2, 1.0);
    let (out, stats) = run(&f);
    assert_eq!(out.map_count, 1);
    assert_eq!(out.map_points[0][0][1], 79.0);
    assert!(!stats.truncated);
}

#[test]
fn statics_one_hot_and_order() {
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    push_static(&mut f, 8, 0.0, 6.0, static_kind::PARKED_VEHICLE);
    push_static(&mut f, 3, 2.0, 0.0, static_kind::BARRIER);
    push_static(&mut f, 4, 90.0, 0.0, static_kind::BARRIER); // beyond 80 m
    let (out, stats) = run(&f);
    assert_eq!((stats.statics_in_range, out.static_count), (2, 2));
    assert_eq!(
        out.static_objects[0],
        [2.0, 0.0, 1.0, 0.0, 0.5, 0.5, 1.0, 0.0, 0.0]
    );
    assert_eq!(&out.static_objects[1][6..], &[0.0, 1.0, 0.0]);
    assert_eq!(out.static_mask, {
        let mut m = [0u8; N_S];
        m[..2].fill(1);
        m
    });
}

#[test]
fn deterministic_across_calls_and_instances() {
    let mut f = frame_with_ego(100.0, -50.0, 2.5, -3.0, 2.0);
    for k in 0..70u64 {
        // pairs of agents at equal distance: ties broken by id
        let ang = k as f64 * 0.7;
        let d = 5.0 + (k / 2) as f64;
        push_agent(
            &mut f,
            500 - k,
            100.0 + d * ang.cos(),
            -50.0 + d * ang.sin(),
            ang,
        );
    }
    for k in 0..30u64 {
        let y = -50.0 + k as f32 * 3.0;
        push_lane(&mut f, k, [60.0, y], [140.0, y + 7.0], 9, 1.6);
    }
    let mut a = FeatureTensors::boxed_zeroed();
    let mut b = FeatureTensors::boxed_zeroed();
    let mut t1 = Tensorizer::new(TensorizerConfig::default());
    let mut t2 = Tensorizer::new(TensorizerConfig::default());
    t1.tensorize(&f, &mut a).expect("valid");
    t2.tensorize(&f, &mut b).expect("valid");
    assert_eq!(bytes(&a), bytes(&b));
    t1.tensorize(&f, &mut b).expect("valid");
    assert_eq!(bytes(&a), bytes(&b));
    validate_feature_tensors(&a, None).expect("validates");
}

#[test]
fn header_is_copied_with_truncated_added() {
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    f.header.flags = flags::ROUTE_DERIVED;
    f.header.stamp_mut(Stage::Adapter).published_ns = 123;
    let (out, _) = run(&f);
    assert_eq!(out.header.frame_id, 7);
    assert_eq!(out.header.scenario_time_us, 700_000);
    assert_eq!(out.header.flags, flags::ROUTE_DERIVED);
    assert_eq!(out.header.stamp(Stage::Adapter).published_ns, 123);
}

#[test]
fn invalid_frames_are_refused_and_out_left_empty() {
    let mut t = Tensorizer::new(TensorizerConfig::default());
    let mut out = FeatureTensors::boxed_zeroed();

    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    push_agent(&mut f, 1, 5.0, 0.0, 0.0);
    t.tensorize(&f, &mut out).expect("valid");
    assert_eq!(out.agent_count, 1);

    f.agents[0].history[T_H - 1].x = f64::NAN;
    let err = t.tensorize(&f, &mut out).expect_err("NaN refused");
    assert!(matches!(
        err,
        TensorizeError::InvalidFrame(ValidationError::NonFinite { .. })
    ));
    assert_eq!(out.agent_count, 0);
    assert_eq!(out.agents_mask[0], [0; T_H]);
    validate_feature_tensors(&out, None).expect("an empty output is still valid");

    let mut g = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    g.header.contract_hash ^= 1;
    assert!(matches!(
        t.tensorize(&g, &mut out),
        Err(TensorizeError::InvalidFrame(
            ValidationError::ContractHash { .. }
        ))
    ));

    let mut h = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    h.agent_count = FRAME_AGENTS as u32 + 1;
    assert!(matches!(
        t.tensorize(&h, &mut out),
        Err(TensorizeError::InvalidFrame(
            ValidationError::CountOverCapacity { .. }
        ))
    ));
}

#[test]
fn values_beyond_f32_are_refused_at_the_input_with_their_reason() {
    // the model reads f32: a finite f64 it cannot hold is refused by the frame's validation,
    // naming the field (found by fuzzing: an ego steering of 1e300 passed validation and only
    // the tensorizer's output check caught the infinity it became)
    let config = TensorizerConfig {
        agent_radius_m: f64::INFINITY,
        ..TensorizerConfig::default()
    };
    let mut t = Tensorizer::new(config);
    let mut out = FeatureTensors::boxed_zeroed();
    let mut f = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
    push_agent(&mut f, 1, 1e39, 0.0, 0.0);
    assert!(matches!(
        t.tensorize(&f, &mut out),
        Err(TensorizeError::InvalidFrame(ValidationError::BeyondF32 {
            field: "agents.history",
            ..
        }))
    ));
    assert_eq!(out.agent_count, 0);
    for set in [
        |f: &mut PerceptionFrame| f.ego.steering_rad = 1e300,
        |f: &mut PerceptionFrame| f.ego.width_m = -4e38,
        |f: &mut PerceptionFrame| f.ego.history[T_H - 1].vx = 1e39,
    ] {
        let mut g = frame_with_ego(0.0, 0.0, 0.0, 0.0, 0.0);
        set(&mut g);
        let err = t.tensorize(&g, &mut out).expect_err("refused");
        assert!(
            matches!(
                err,
                TensorizeError::InvalidFrame(ValidationError::BeyondF32 { .. })
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("beyond the f32 range"), "{err}");
    }
}

#[test]
fn config_validation() {
    assert!(TensorizerConfig::default().validate().is_ok());
    let bad = TensorizerConfig {
        map_radius_m: f64::NAN,
        ..TensorizerConfig::default()
    };
    assert_eq!(
        bad.validate().expect_err("NaN radius").field,
        "map_radius_m"
    );
}
