//! Each CLS-NR metric on hand-built histories.

use crate::metrics::*;
use crate::testutil::{agent, two_lane_road};
use crate::world::World;
use kinematics::Pose2;
use kinematics::{EgoState, VehicleParams};
use scenario::AgentType;

const DT: f64 = 0.1;

fn params() -> VehicleParams {
    VehicleParams::pacifica()
}

/// Ego rear-axle states along y = `y` at constant `speed`, starting with the box centre at x = 0.
fn cruise(steps: usize, speed: f64, y: f64) -> Vec<EgoState> {
    let d = params().rear_axle_to_center_m();
    (0..steps)
        .map(|t| EgoState::at(Pose2::new(speed * DT * t as f64 - d, y, 0.0), speed))
        .collect()
}

fn history(world: &World, ego: Vec<EgoState>) -> SimHistory {
    let objects = (0..ego.len()).map(|t| world.logged_objects(t)).collect();
    SimHistory {
        dt_s: DT,
        start_step: 0,
        ego,
        objects,
    }
}

fn eval(world: &World, ego: Vec<EgoState>) -> MetricReport {
    evaluate(
        world,
        &history(world, ego),
        &params(),
        &MetricConfig::default(),
    )
}

#[test]
fn following_the_expert_scores_full_marks() {
    let world = World::new(two_lane_road(100, 8.0, Some(15.0), vec![])).expect("world");
    let r = eval(&world, cruise(100, 8.0, 0.0));
    assert_eq!(r.no_at_fault_collisions, 1.0);
    assert_eq!(r.drivable_area_compliance, 1.0);
    assert_eq!(r.driving_direction_compliance, 1.0);
    assert_eq!(r.making_progress, 1.0);
    assert!((r.progress - 1.0).abs() < 1e-9, "progress {}", r.progress);
    assert_eq!(r.time_to_collision, 1.0);
    assert_eq!(r.speed_limit, 1.0);
    assert_eq!(r.comfort, 1.0);
    assert!((r.score - 1.0).abs() < 1e-9);
    assert!((r.ego_progress_m - 79.2).abs() < 0.01);
}

#[test]
fn running_into_a_slower_leader_is_an_at_fault_front_collision() {
    // Leader 15 m ahead at 2 m/s; the ego keeps 8 m/s and drives into it.
    let lead: Vec<_> = (0..100)
        .map(|t| (15.0 + 2.0 * DT * t as f64, 0.0, 0.0, 2.0))
        .collect();
    let world = World::new(two_lane_road(
        100,
        8.0,
        None,
        vec![agent("lead", AgentType::Vehicle, 4.5, 2.0, &lead)],
    ))
    .expect("world");
    let r = eval(&world, cruise(100, 8.0, 0.0));
    assert_eq!(
        r.collisions.len(),
        1,
        "counted once although the boxes overlap for many steps"
    );
    assert_eq!(r.collisions[0].collision_type, CollisionType::ActiveFront);
    assert!(r.collisions[0].at_fault);
    assert_eq!(r.no_at_fault_collisions, 0.0);
    assert_eq!(r.score, 0.0);
    // The step of the at-fault collision has TTC 0.
    assert_eq!(r.min_ttc_s, 0.0);
}

#[test]
fn being_hit_while_stopped_or_from_behind_is_not_at_fault() {
    // A follower at 6 m/s closes on an ego standing still.
    let follower: Vec<_> = (0..60)
        .map(|t| (-20.0 + 6.0 * DT * t as f64, 0.0, 0.0, 6.0))
        .collect();
    let world = World::new(two_lane_road(
        60,
        0.0,
        None,
        vec![agent("f", AgentType::Vehicle, 4.5, 2.0, &follower)],
    ))
    .expect("world");
    let r = eval(&world, cruise(60, 0.0, 0.0));
    assert_eq!(r.collisions.len(), 1);
    assert_eq!(r.collisions[0].collision_type, CollisionType::StoppedEgo);
    assert_eq!(r.no_at_fault_collisions, 1.0);

    // A faster follower rear-ends a moving ego.
    let follower: Vec<_> = (0..60)
        .map(|t| (-15.0 + 9.0 * DT * t as f64, 0.0, 0.0, 9.0))
        .collect();
    let world = World::new(two_lane_road(
        60,
        3.0,
        None,
        vec![agent("f", AgentType::Vehicle, 4.5, 2.0, &follower)],
    ))
    .expect("world");
    let r = eval(&world, cruise(60, 3.0, 0.0));
    assert_eq!(r.collisions.len(), 1);
    assert_eq!(r.collisions[0].collision_type, CollisionType::ActiveRear);
    assert_eq!(r.no_at_fault_collisions, 1.0);
}

#[test]
fn hitting_a_static_object_halves_the_multiplier() {
    let cone: Vec<_> = (0..60).map(|_| (20.0, 0.0, 0.0, 0.0)).collect();
    let world = World::new(two_lane_road(
        60,
        6.0,
        None,
        vec![agent("cone", AgentType::Static, 0.5, 0.5, &cone)],
    ))
    .expect("world");
    let r = eval(&world, cruise(60, 6.0, 0.0));
    assert_eq!(r.collisions[0].collision_type, CollisionType::StoppedTrack);
    assert_eq!(r.no_at_fault_collisions, 0.5);
}

#[test]
fn lateral_collision_is_at_fault_only_when_straddling_lanes() {
    // A car in the left lane, level with the ego's middle, drifts into it at the same speed.
    let drift = |y_end: f64| -> Vec<(f64, f64, f64, f64)> {
        (0..50)
            .map(|t| {
                let y = 3.6 + (y_end - 3.6) * (t as f64 / 49.0);
                (-1.5 + 5.0 * DT * t as f64, y, 0.0, 5.0)
            })
            .collect()
    };
    let world = World::new(two_lane_road(
        50,
        5.0,
        None,
        vec![agent("side", AgentType::Vehicle, 4.5, 2.0, &drift(1.5))],
    ))
    .expect("world");
    let r = eval(&world, cruise(50, 5.0, 0.0));
    assert_eq!(r.collisions.len(), 1);
    assert_eq!(r.collisions[0].collision_type, CollisionType::ActiveLateral);
    assert_eq!(r.no_at_fault_collisions, 1.0, "ego within its lane");

    // The same with the ego straddling the lane line (y = 1.8).
    let world = World::new(two_lane_road(
        50,
        5.0,
        None,
        vec![agent("side", AgentType::Vehicle, 4.5, 2.0, &drift(3.4))],
    ))
    .expect("world");
    let r = eval(&world, cruise(50, 5.0, 1.8));
    assert_eq!(r.collisions.len(), 1);
    assert_eq!(r.collisions[0].collision_type, CollisionType::ActiveLateral);
    assert_eq!(r.no_at_fault_collisions, 0.0, "ego in two lanes");
}

#[test]
fn drivable_area_allows_a_small_overhang_only() {
    let world = World::new(two_lane_road(50, 5.0, None, vec![])).expect("world");
    // The road spans y in [-1.8, 5.4]; the ego's right side is at y - 1.1485.
    let r = eval(&world, cruise(50, 5.0, -0.85));
    assert!(
        (r.max_drivable_violation_m - 0.1985).abs() < 1e-6,
        "{}",
        r.max_drivable_violation_m
    );
    assert_eq!(r.drivable_area_compliance, 1.0);
    let r = eval(&world, cruise(50, 5.0, -1.5));
    assert!(r.max_drivable_violation_m > 0.3);
    assert_eq!(r.drivable_area_compliance, 0.0);
    assert_eq!(r.score, 0.0);
}

#[test]
fn driving_direction_scores_backward_motion_over_one_second() {
    let world = World::new(two_lane_road(60, 0.0, None, vec![])).expect("world");
    let backwards = |speed: f64| -> Vec<EgoState> {
        (0..60)
            .map(|t| EgoState::at(Pose2::new(100.0 - speed * DT * t as f64, 0.0, 0.0), -speed))
            .collect()
    };
    // 1.5 m/s backwards: 1.5 m over the window, tolerated.
    assert_eq!(
        eval(&world, backwards(1.5)).driving_direction_compliance,
        1.0
    );
    // 3 m/s: nuPlan sums the current and the previous 10 per-step progresses (11 steps), so
    // 3.3 m; half score.
    let r = eval(&world, backwards(3.0));
    assert!(
        (r.max_backward_m - 3.3).abs() < 0.01,
        "{}",
        r.max_backward_m
    );
    assert_eq!(r.driving_direction_compliance, 0.5);
    // 7 m/s: beyond 6 m.
    assert_eq!(
        eval(&world, backwards(7.0)).driving_direction_compliance,
        0.0
    );
}

#[test]
fn progress_is_relative_to_the_expert_and_gates_the_score() {
    let world = World::new(two_lane_road(100, 10.0, None, vec![])).expect("world");
    // Half the expert's speed: half the progress, still making progress.
    let r = eval(&world, cruise(100, 5.0, 0.0));
    assert!((r.progress - 0.5).abs() < 0.01, "{}", r.progress);
    assert_eq!(r.making_progress, 1.0);
    // Standing still: the floor of 2 m against the expert's 99 m, below the 0.2 needed, so
    // the multiplier zeroes the score.
    let r = eval(&world, cruise(100, 0.0, 0.0));
    assert!((r.progress - 2.0 / 99.0).abs() < 1e-3, "{}", r.progress);
    assert_eq!(r.making_progress, 0.0);
    assert_eq!(r.score, 0.0);
    // An expert standing still: everyone gets full progress.
    let world = World::new(two_lane_road(100, 0.0, None, vec![])).expect("world");
    assert_eq!(eval(&world, cruise(100, 0.0, 0.0)).progress, 1.0);
}

#[test]
fn time_to_collision_flags_a_close_approach() {
    // A stopped car ahead; the ego passes it in the next lane at 10 m/s (never collides), but
    // at the last steps before passing, a car stopped in the ego's own lane is what counts.
    let parked: Vec<_> = (0..30).map(|_| (25.0, 0.0, 0.0, 0.0)).collect();
    let world = World::new(two_lane_road(
        30,
        10.0,
        None,
        vec![agent("p", AgentType::Vehicle, 4.5, 2.0, &parked)],
    ))
    .expect("world");
    // Ego stops 1 m short of the car after closing at 10 m/s: the projection at 10 m/s with a
    // gap under 9.5 m gives TTC below 0.95 s.
    let d = params().rear_axle_to_center_m();
    let mut ego = Vec::new();
    let mut x = -d;
    let mut v: f64 = 10.0;
    for _ in 0..30 {
        ego.push(EgoState::at(Pose2::new(x, 0.0, 0.0), v));
        x += v * DT;
        // Front bumper position vs the car's rear at 22.75 m.
        if x + d + 2.588 > 21.0 {
            v = 0.0;
        }
    }
    let r = eval(&world, ego);
    assert!(r.collisions.is_empty());
    assert!(r.min_ttc_s < 0.95, "{}", r.min_ttc_s);
    assert_eq!(r.time_to_collision, 0.0);

    // The same car in the other lane: no TTC event.
    let parked: Vec<_> = (0..30).map(|_| (25.0, 3.6, 0.0, 0.0)).collect();
    let world = World::new(two_lane_road(
        30,
        10.0,
        None,
        vec![agent("p", AgentType::Vehicle, 4.5, 2.0, &parked)],
    ))
    .expect("world");
    let r = eval(&world, cruise(30, 10.0, 0.0));
    assert!(r.min_ttc_s.is_infinite());
    assert_eq!(r.time_to_collision, 1.0);
}

#[test]
fn speed_limit_score_integrates_the_overspeed() {
    let world = World::new(two_lane_road(100, 12.0, Some(10.0), vec![])).expect("world");
    let r = eval(&world, cruise(100, 12.0, 0.0));
    // 2 m/s over for 100 samples of 0.1 s against 2.23 m/s x 9.9 s.
    let expected = 1.0 - (2.0 * 100.0 * 0.1) / (2.23 * 9.9);
    assert!(
        (r.speed_limit - expected).abs() < 1e-9,
        "{} vs {expected}",
        r.speed_limit
    );
    // Unknown limits never count.
    let world = World::new(two_lane_road(100, 12.0, None, vec![])).expect("world");
    assert_eq!(eval(&world, cruise(100, 12.0, 0.0)).speed_limit, 1.0);
}

#[test]
fn comfort_catches_harsh_braking_and_fast_yaw() {
    let world = World::new(two_lane_road(80, 10.0, None, vec![])).expect("world");
    let mut ego = Vec::new();
    let mut s = EgoState::at(Pose2::new(0.0, 0.0, 0.0), 10.0);
    for t in 0..80 {
        s.accel_mps2 = if (20..35).contains(&t) { -6.0 } else { 0.0 };
        ego.push(s);
        s.pose.x_m += s.speed_mps * DT;
        s.speed_mps = (s.speed_mps + s.accel_mps2 * DT).max(0.0);
    }
    let r = eval(&world, ego);
    assert_eq!(r.comfort, 0.0);
    assert!(r.comfort_detail.min_lon_accel_mps2 < -4.05);

    // Slaloming heading +-0.3 rad at 1 Hz: yaw rate about 1.9 rad/s.
    let ego: Vec<EgoState> = (0..80)
        .map(|t| {
            let h = 0.3 * (2.0 * std::f64::consts::PI * DT * t as f64).sin();
            EgoState::at(Pose2::new(t as f64, 0.0, h), 5.0)
        })
        .collect();
    let r = eval(&world, ego);
    assert!(r.comfort_detail.max_abs_yaw_rate_radps > 0.95);
    assert_eq!(r.comfort, 0.0);
}

#[test]
fn savgol_is_exact_on_polynomials() {
    let y: Vec<f64> = (0..30)
        .map(|i| {
            let t = i as f64 * DT;
            1.0 + 2.0 * t - 3.0 * t * t
        })
        .collect();
    let smooth = savgol(&y, 8, 2, 0, DT).expect("filter");
    let d1 = savgol(&y, 15, 2, 1, DT).expect("filter");
    let d2 = savgol(&y, 5, 3, 2, DT).expect("filter");
    for i in 0..30 {
        let t = i as f64 * DT;
        assert!((smooth[i] - y[i]).abs() < 1e-9);
        assert!((d1[i] - (2.0 - 6.0 * t)).abs() < 1e-8);
        assert!((d2[i] + 6.0).abs() < 1e-6);
    }
    assert!(savgol(&y[..2], 5, 2, 0, DT).is_none());
}
