//! Closed-loop runs of the baselines on hand-built roads.

use crate::metrics::{MetricConfig, evaluate};
use crate::planner::{Plan, PlanError, Planner, PlannerInput, SimConfig, simulate};
use crate::planners::{IdmPlanner, LogReplay, PdmClosed, baseline};
use crate::testutil::{agent, two_lane_road};
use crate::world::World;
use scenario::AgentType;

fn run(
    world: &World,
    planner: &mut dyn Planner,
    reactive: bool,
) -> (crate::planner::SimResult, crate::metrics::MetricReport) {
    let cfg = SimConfig {
        reactive_agents: reactive,
        record_plans: true,
        ..SimConfig::default()
    };
    let result = simulate(world, planner, &cfg).expect("simulation");
    let report = evaluate(
        world,
        &result.history,
        &cfg.params,
        &MetricConfig::default(),
    );
    (result, report)
}

#[test]
fn log_replay_reproduces_the_expert() {
    let world = World::new(two_lane_road(150, 8.0, Some(15.0), vec![])).expect("world");
    let (result, report) = run(&world, &mut LogReplay, false);
    assert_eq!(result.history.ego.len(), 150);
    assert_eq!(result.plans.len(), 149);
    assert!(
        result
            .plans
            .iter()
            .all(|(_, p)| p.trajectory.points.len() == 80)
    );
    let last = result.history.ego.last().expect("ego");
    let expert = world.ego_log.state(149).expect("log");
    let c = last.center(&SimConfig::default().params);
    assert!(
        (c[0] - expert.x_m).abs() < 0.5 && (c[1] - expert.y_m).abs() < 0.1,
        "{c:?} vs {expert:?}"
    );
    assert!(report.score > 0.99, "{report:?}");
}

#[test]
fn idm_stops_behind_a_stopped_car() {
    let parked: Vec<_> = (0..150).map(|_| (60.0, 0.0, 0.0, 0.0)).collect();
    let world = World::new(two_lane_road(
        150,
        8.0,
        Some(12.0),
        vec![agent("stopped", AgentType::Vehicle, 4.5, 2.0, &parked)],
    ))
    .expect("world");
    let (result, report) = run(&world, &mut IdmPlanner::default(), false);
    assert!(report.collisions.is_empty(), "{:?}", report.collisions);
    let last = result.history.ego.last().expect("ego");
    assert!(last.speed_mps < 0.3, "still moving at {}", last.speed_mps);
    let front = last.pose.x_m + SimConfig::default().params.front_length_m;
    assert!(front < 57.75 && front > 50.0, "front bumper at {front}");
}

#[test]
fn pdm_closed_stops_behind_a_blocking_car_without_collision() {
    // A car stopped in the ego's lane; PDM may swerve by at most 1 m, which is not enough to
    // pass a 2 m wide car in the lane centre, so it must stop behind it without a collision.
    let parked: Vec<_> = (0..150).map(|_| (60.0, 0.0, 0.0, 0.0)).collect();
    let world = World::new(two_lane_road(
        150,
        8.0,
        Some(12.0),
        vec![agent("stopped", AgentType::Vehicle, 4.5, 2.0, &parked)],
    ))
    .expect("world");
    let mut pdm = PdmClosed::default();
    let (result, report) = run(&world, &mut pdm, false);
    assert!(
        report.collisions.iter().all(|c| !c.at_fault),
        "{:?}",
        report.collisions
    );
    assert_eq!(report.no_at_fault_collisions, 1.0);
    // Every step considered 15 proposals.
    assert!(result.plans.iter().all(|(_, p)| p.candidates.len() == 15));
    assert_eq!(pdm.last_scores.len(), 15);
    let last = result.history.ego.last().expect("ego");
    assert!(last.speed_mps < 0.5, "still moving at {}", last.speed_mps);
}

#[test]
fn reactive_follower_brakes_for_a_slow_ego() {
    // A follower logged at 10 m/s drives through the ego's position in the log; with the ego
    // crawling at 2 m/s, replay collides while reactive IDM brakes.
    let follower: Vec<_> = (0..100)
        .map(|t| (-25.0 + 10.0 * 0.1 * t as f64, 0.0, 0.0, 10.0))
        .collect();
    let world = World::new(two_lane_road(
        100,
        2.0,
        None,
        vec![agent("f", AgentType::Vehicle, 4.5, 2.0, &follower)],
    ))
    .expect("world");
    let (_, replayed) = run(&world, &mut LogReplay, false);
    assert!(!replayed.collisions.is_empty());
    let (_, reactive) = run(&world, &mut LogReplay, true);
    assert!(reactive.collisions.is_empty(), "{:?}", reactive.collisions);
}

/// Fails on every step: the runner must keep driving (previous plan, then a stop).
struct Failing;

impl Planner for Failing {
    fn name(&self) -> &str {
        "failing"
    }
    fn plan(&mut self, _input: &PlannerInput<'_>) -> Result<Plan, PlanError> {
        Err(PlanError::Failed("always".into()))
    }
}

#[test]
fn a_failing_planner_brings_the_ego_to_a_stop() {
    let world = World::new(two_lane_road(100, 6.0, None, vec![])).expect("world");
    let (result, _) = run(&world, &mut Failing, false);
    assert_eq!(result.planner_failures, 99);
    let last = result.history.ego.last().expect("ego");
    assert!(last.speed_mps < 0.3, "{}", last.speed_mps);
}

#[test]
fn baselines_by_name() {
    for name in crate::planners::BASELINES {
        let p = baseline(name).expect("known");
        assert_eq!(p.name(), name);
    }
    assert!(baseline("nope").is_none());
}

/// A road whose second lane (x 60..600) is behind a light red for the first 8 s, then green.
fn road_with_a_light() -> World {
    use crate::testutil::straight_lane;
    let mut s = two_lane_road(150, 8.0, Some(12.0), vec![]);
    let mut before = straight_lane("r", 0.0, -50.0, 60.0, Some(12.0));
    let mut after = straight_lane("j", 0.0, 60.0, 600.0, Some(12.0));
    before.successors = vec!["j".into()];
    after.predecessors = vec!["r".into()];
    s.lanes = vec![before, after];
    s.route = Some(vec!["r".into(), "j".into()]);
    s.traffic_lights = vec![scenario::TrafficLight {
        lane_id: "j".into(),
        state: (0..150)
            .map(|t| {
                if t < 80 {
                    scenario::LightState::Red
                } else {
                    scenario::LightState::Green
                }
            })
            .collect(),
    }];
    World::new(s).expect("world")
}

#[test]
fn idm_and_pdm_closed_stop_at_a_red_light_and_go_at_green() {
    let world = road_with_a_light();
    let front_length = SimConfig::default().params.front_length_m;
    for planner in [
        &mut IdmPlanner::default() as &mut dyn Planner,
        &mut PdmClosed::default(),
    ] {
        let name = planner.name().to_string();
        let (result, report) = run(&world, planner, false);
        assert!(
            report.collisions.is_empty(),
            "{name}: {:?}",
            report.collisions
        );
        // never past the line while red, and slowed to a near stand before it
        let fronts: Vec<(f64, f64)> = result.history.ego[..80]
            .iter()
            .map(|e| (e.pose.x_m + front_length, e.speed_mps))
            .collect();
        let (front, v) = fronts[79];
        assert!(
            fronts.iter().all(|f| f.0 < 60.0),
            "{name}: past the line while red"
        );
        assert!(
            front > 50.0 && v < 3.0,
            "{name}: front at {front}, {v} m/s while red"
        );
        // through after it turned green
        let last = result.history.ego.last().expect("ego");
        assert!(
            last.pose.x_m > 65.0,
            "{name}: at {} after green",
            last.pose.x_m
        );
    }
}
