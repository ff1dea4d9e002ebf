//! Frames over the prepared map's grids are the frames of the definition (every lane,
//! crosswalk and road edge scanned, the parked-car check against every lane): byte for byte
//! the same, on generated grid cities up to 10,000 lanes and on the five real recordings, for
//! the logged ego and for a displaced (closed-loop) ego. A prepared map serves later builders
//! of its scenario and refuses another scenario.

use ipc_types::prelude::*;
use perception_adapter::{
    BuildError, EgoInput, FrameBuilder, FrameBuilderConfig, FrameStats, PreparedMap,
};
use scenario::{GridCity, LaneIndex, Scenario};
use std::sync::Arc;

fn real_scenarios() -> Vec<Scenario> {
    test_support::real_scenarios()
        .iter()
        .map(|p| Scenario::load(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .collect()
}

/// Every step's frame both ways; returns the summed stats of the indexed frames.
fn compare(s: &Scenario) -> FrameStats {
    let config = FrameBuilderConfig::default();
    let prepared = Arc::new(PreparedMap::new(s, config).expect("valid scenario"));
    let mut fast = FrameBuilder::from_prepared(s, Arc::clone(&prepared)).expect("same scenario");
    let mut slow = FrameBuilder::from_prepared(s, prepared)
        .expect("same scenario")
        .scan_every_map_element(true);
    let (mut a, mut b) = (
        PerceptionFrame::boxed_zeroed(),
        PerceptionFrame::boxed_zeroed(),
    );
    let mut total = FrameStats::default();
    let ego = s.ego();
    let mut history: Vec<MapState> = Vec::new();
    for t in (0..s.num_steps).filter(|&t| ego.is_valid(t)) {
        let sa = fast.build_logged(t, t as u64 + 1, &mut a).expect("frame");
        let sb = slow.build_logged(t, t as u64 + 1, &mut b).expect("frame");
        assert_eq!(sa, sb, "{} step {t}: stats", s.id);
        assert!(*a == *b, "{} step {t}: logged frames differ", s.id);
        // a closed-loop ego drifting off the log sideways
        let drift = 0.05 * t as f64;
        let h = ego.heading[t];
        history.push(MapState {
            x: ego.x[t] - h.sin() * drift,
            y: ego.y[t] + h.cos() * drift,
            heading: h + 0.01 * drift,
            vx: ego.vx[t],
            vy: ego.vy[t],
        });
        let input = EgoInput {
            history: &history,
            dynamics: None,
        };
        let sa = fast.build(t, t as u64 + 1, &input, &mut a).expect("frame");
        let sb = slow.build(t, t as u64 + 1, &input, &mut b).expect("frame");
        assert_eq!(sa, sb, "{} step {t}: closed-loop stats", s.id);
        assert!(*a == *b, "{} step {t}: closed-loop frames differ", s.id);
        total.lanes_sent += sa.lanes_sent;
        total.lanes_in_range += sa.lanes_in_range;
        total.crosswalks_sent += sa.crosswalks_sent;
        total.road_edges_sent += sa.road_edges_sent;
        total.parked_vehicles += sa.parked_vehicles;
        total.statics_sent += sa.statics_sent;
    }
    total
}

#[test]
fn grid_city_frames_are_the_scanned_frames() {
    for target in [100, 1000, 10_000] {
        let s = GridCity::with_lanes(target).build("grid");
        let total = compare(&s);
        assert!(total.lanes_sent > 0 && total.crosswalks_sent > 0 && total.road_edges_sent > 0);
        assert!(total.parked_vehicles > 0, "the parked car is found parked");
        assert!(
            total.lanes_in_range < (s.lanes.len() * s.num_steps) as u32,
            "the radius leaves most of the map out"
        );
    }
}

#[test]
fn real_frames_are_the_scanned_frames() {
    for s in real_scenarios() {
        let total = compare(&s);
        assert!(total.lanes_sent > 0, "{}", s.id);
    }
}

#[test]
fn a_prepared_map_serves_its_scenario_only() {
    let a = GridCity::with_lanes(100).build("a");
    let b = GridCity::with_lanes(1000).build("b");
    let prepared = Arc::new(PreparedMap::new(&a, FrameBuilderConfig::default()).expect("valid"));
    assert!(prepared.is_of(&a) && !prepared.is_of(&b));
    assert!(matches!(
        FrameBuilder::from_prepared(&b, Arc::clone(&prepared)),
        Err(BuildError::OtherScenario { .. })
    ));
    // a builder made fresh and one over the kept preparation write the same frame
    let mut fresh = FrameBuilder::new(&a, FrameBuilderConfig::default()).expect("valid");
    let mut kept = FrameBuilder::from_prepared(&a, prepared).expect("same scenario");
    let (mut x, mut y) = (
        PerceptionFrame::boxed_zeroed(),
        PerceptionFrame::boxed_zeroed(),
    );
    fresh.build_logged(30, 7, &mut x).expect("frame");
    kept.build_logged(30, 7, &mut y).expect("frame");
    assert!(*x == *y);
    assert!(x.lane_count > 0);
    // the junction connectors near the ego come flagged, derived from the crossings
    let flagged = x.lanes[..x.lane_count as usize]
        .iter()
        .filter(|l| l.is_intersection == tristate::YES)
        .count();
    assert!(flagged > 0, "derived junction flags reach the frame");
    // over a lane index made elsewhere (the simulator's): the same frame; another map's index
    // is refused
    let shared = PreparedMap::with_lane_index(
        &a,
        FrameBuilderConfig::default(),
        Arc::new(LaneIndex::new(&a.lanes)),
    )
    .expect("the index of these lanes");
    let mut over_shared = FrameBuilder::from_prepared(&a, Arc::new(shared)).expect("same");
    over_shared.build_logged(30, 7, &mut y).expect("frame");
    assert!(*x == *y);
    assert!(matches!(
        PreparedMap::with_lane_index(
            &a,
            FrameBuilderConfig::default(),
            Arc::new(LaneIndex::new(&b.lanes))
        ),
        Err(BuildError::OtherScenario { .. })
    ));
}
