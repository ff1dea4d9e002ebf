//! The generated world against the simulator that scores it (issue 11): the logged expert,
//! replayed through nuPlan's tracker and bicycle, stays inside the drivable area in every
//! family, and the `expert` planner returns to its path from an offset start.

use scenario::SceneType;
use sim::planners::{ExpertPlanner, LogReplay};
use sim::{EgoState, MetricConfig, Pose2, SimConfig, World, evaluate, simulate};

fn world(seed: u64, family: SceneType) -> World {
    let g = scenario_gen::generate(seed, family).expect("generated");
    World::new(g.scenario).expect("simulable")
}

/// Worst corner distance outside the drivable area and worst lateral distance of the box
/// centre from the logged path, over a closed-loop run.
fn worst_offsets(world: &World, ego: &[EgoState], cfg: &SimConfig) -> (f64, f64) {
    let path = world.ego_log.path();
    let mut outside: f64 = 0.0;
    let mut lateral: f64 = 0.0;
    for e in ego {
        for c in e.footprint(&cfg.params).corners() {
            outside = outside.max(world.map.distance_outside_drivable_m(c));
        }
        if let Some(p) = path.project(e.center(&cfg.params)) {
            lateral = lateral.max(p.lateral_m.abs());
        }
    }
    (outside, lateral)
}

#[test]
fn log_replay_of_every_family_stays_in_the_drivable_area() {
    let cfg = SimConfig::default();
    let mut failures = Vec::new();
    for family in SceneType::ALL {
        for seed in [11u64, 12, 13] {
            let w = world(seed, family);
            let run = simulate(&w, &mut LogReplay, &cfg).expect("simulated");
            let (outside, lateral) = worst_offsets(&w, &run.history.ego, &cfg);
            let report = evaluate(&w, &run.history, &cfg.params, &MetricConfig::default());
            // nuPlan's tolerance: a corner more than 0.3 m outside fails DAC
            if outside > 0.3 || report.drivable_area_compliance < 1.0 {
                failures.push(format!(
                    "{family:?} seed {seed}: corner {outside:.2} m outside, lateral {lateral:.2} m off the log"
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "log replay leaves the road: {failures:#?}"
    );
}

/// The logged start moved `lateral_m` to the left and turned by `yaw_rad`.
fn offset_start(w: &World, lateral_m: f64, yaw_rad: f64, cfg: &SimConfig) -> EgoState {
    let mut s = sim::logged_ego_state(w, 0, &cfg.params).expect("logged start");
    let (sn, cs) = s.pose.heading_rad.sin_cos();
    s.pose = Pose2::new(
        s.pose.x_m - sn * lateral_m,
        s.pose.y_m + cs * lateral_m,
        s.pose.heading_rad + yaw_rad,
    );
    s.steering_angle_rad = 0.0;
    s.yaw_rate_radps = 0.0;
    s
}

#[test]
fn expert_returns_to_its_path_from_an_offset_start() {
    for (family, seed) in [(SceneType::Straight, 21u64), (SceneType::Roundabout, 22)] {
        let w = world(seed, family);
        let base = SimConfig::default();
        let cfg = SimConfig {
            start_state: Some(offset_start(&w, 1.5, 0.2, &base)),
            ..base
        };
        let run = simulate(&w, &mut ExpertPlanner::default(), &cfg).expect("simulated");
        let path = w.ego_log.path();
        let lateral: Vec<f64> = run
            .history
            .ego
            .iter()
            .map(|e| {
                path.project(e.center(&cfg.params))
                    .map_or(f64::INFINITY, |p| p.lateral_m.abs())
            })
            .collect();
        assert!(
            lateral[0] > 1.0,
            "{family:?}: the start is offset ({:.2} m)",
            lateral[0]
        );
        // back within 0.3 m within 5 s, and staying there for the next second
        let back = lateral
            .iter()
            .position(|&d| d <= 0.3)
            .unwrap_or_else(|| panic!("{family:?}: never back within 0.3 m: {lateral:?}"));
        assert!(
            back <= 50,
            "{family:?}: back within 0.3 m only after {} s: {lateral:?}",
            back as f64 * 0.1
        );
        let after = &lateral[back..(back + 10).min(lateral.len())];
        assert!(
            after.iter().all(|&d| d <= 0.5),
            "{family:?}: does not stay on the path after returning: {after:?}"
        );
    }
}

#[test]
fn expert_from_the_logged_start_drives_like_the_log() {
    let cfg = SimConfig::default();
    for family in [
        SceneType::LeftTurnJunction,
        SceneType::Roundabout,
        SceneType::Other,
    ] {
        let w = world(31, family);
        let run = simulate(&w, &mut ExpertPlanner::default(), &cfg).expect("simulated");
        let report = evaluate(&w, &run.history, &cfg.params, &MetricConfig::default());
        assert_eq!(
            report.no_at_fault_collisions, 1.0,
            "{family:?}: at-fault collision"
        );
        assert_eq!(
            report.drivable_area_compliance, 1.0,
            "{family:?}: off the road"
        );
        assert!(
            report.progress > 0.9,
            "{family:?}: progress {}",
            report.progress
        );
    }
}
