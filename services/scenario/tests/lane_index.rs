//! The lane index answers as the definitions do (every lane scanned): the same intersection
//! flags and the same nearest lanes, on generated grid cities, on random maps with
//! connectivity and flags, and on the five real recordings (as recorded, and with their
//! intersection flags removed so that they are derived).

use scenario::{GridCity, Lane, LaneGraph, LaneIndex, LaneKind, Scenario};
use std::sync::Arc;

use test_support::real_scenarios as real_files;

struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Every lane's flag against the definition; returns how many are intersections.
fn check_flags(lanes: &[Lane]) -> usize {
    let graph = LaneGraph::from_lanes(lanes);
    let index = LaneIndex::new(lanes);
    let mut yes = 0;
    for (i, lane) in lanes.iter().enumerate() {
        let expected = graph.derive_intersection_brute_force(i);
        assert_eq!(graph.is_intersection(i), expected, "lane {} ({i})", lane.id);
        assert_eq!(index.is_intersection(i), expected, "lane {} ({i})", lane.id);
        yes += usize::from(expected);
    }
    yes
}

/// Nearest lanes at `queries` random points around the lanes, with and without heading, all
/// kinds and vehicle lanes only, at several distances; returns how many found a lane.
fn check_nearest(lanes: &[Lane], queries: usize, seed: u64) -> usize {
    let graph = LaneGraph::from_lanes(lanes);
    let shared = LaneGraph::with_index(lanes, Arc::clone(graph.index())).expect("same lanes");
    let pts: Vec<[f64; 2]> = lanes
        .iter()
        .flat_map(|l| l.centerline.iter().copied())
        .collect();
    assert!(!pts.is_empty());
    let mut rng = Lcg(seed);
    let mut found = 0;
    for q in 0..queries {
        let base = pts[(rng.next() * pts.len() as f64) as usize % pts.len()];
        let spread = [0.5, 3.0, 15.0][q % 3];
        let p = [
            base[0] + (rng.next() - 0.5) * 2.0 * spread,
            base[1] + (rng.next() - 0.5) * 2.0 * spread,
        ];
        let heading = (q % 2 == 0).then(|| (rng.next() - 0.5) * 2.0 * std::f64::consts::PI);
        let max_d = [0.3, 2.2, 4.0, 25.0, f64::INFINITY][q % 5];
        let kinds: &[LaneKind] = if q % 4 == 0 {
            &[LaneKind::Vehicle, LaneKind::Bus]
        } else {
            &[]
        };
        let err = [0.5, std::f64::consts::FRAC_PI_3, std::f64::consts::PI][q % 3];
        let expected = graph.nearest_lane_brute_force(p, heading, err, max_d, kinds);
        let got = graph.nearest_lane(p, heading, err, max_d, kinds);
        assert_eq!(got, expected, "query {q} at {p:?}");
        assert_eq!(shared.nearest_lane(p, heading, err, max_d, kinds), expected);
        found += usize::from(expected.is_some());
    }
    found
}

#[test]
fn grid_cities_get_the_brute_force_flags_and_nearest_lanes() {
    for target in [100, 1000] {
        let s = GridCity::with_lanes(target).build("grid");
        let yes = check_flags(&s.lanes);
        // most connectors cross another (a right turn may cross none); straight road lanes
        // cross nothing
        let graph = LaneGraph::new(&s);
        let connectors = s.lanes.iter().filter(|l| l.id.starts_with("conn_")).count();
        for (i, l) in s.lanes.iter().enumerate() {
            if !l.id.starts_with("conn_") {
                assert!(!graph.is_intersection(i), "{}", l.id);
            }
        }
        assert!(2 * yes >= connectors, "{yes} of {connectors} connectors");
        let found = check_nearest(&s.lanes, 3000, target as u64);
        assert!(found > 1000, "only {found} queries matched a lane");
    }
}

/// Random lanes: wiggly polylines of mixed kinds crossing each other, some flagged, some
/// connected or side by side, some degenerate (one point, repeated points).
fn random_lanes(n: usize, seed: u64) -> Vec<Lane> {
    let mut rng = Lcg(seed);
    let mut lanes: Vec<Lane> = (0..n)
        .map(|i| {
            let mut p = [rng.next() * 400.0, rng.next() * 300.0];
            let mut h = rng.next() * 6.3;
            let points = match i % 17 {
                0 => 1,
                _ => 2 + (rng.next() * 12.0) as usize,
            };
            let centerline = (0..points)
                .map(|k| {
                    if k > 0 && i % 13 != 0 {
                        h += (rng.next() - 0.5) * 0.6;
                        let step = 2.0 + rng.next() * 8.0;
                        p = [p[0] + h.cos() * step, p[1] + h.sin() * step];
                    }
                    p
                })
                .collect();
            Lane {
                id: format!("r{i}"),
                kind: [LaneKind::Vehicle, LaneKind::Bike, LaneKind::Bus][i % 3],
                centerline,
                left_boundary: None,
                right_boundary: None,
                successors: Vec::new(),
                predecessors: Vec::new(),
                left_neighbors: Vec::new(),
                right_neighbors: Vec::new(),
                speed_limit_mps: None,
                is_intersection: match i % 11 {
                    0 => Some(true),
                    1 => Some(false),
                    _ => None,
                },
                is_roundabout: None,
            }
        })
        .collect();
    for (i, lane) in lanes.iter_mut().enumerate() {
        let j = (rng.next() * n as f64) as usize % n;
        match i % 5 {
            0 => lane.successors.push(format!("r{j}")),
            1 => lane.predecessors.push(format!("r{j}")),
            2 => lane.left_neighbors.push(format!("r{j}")),
            _ => {}
        }
    }
    lanes
}

#[test]
fn random_maps_get_the_brute_force_flags_and_nearest_lanes() {
    for seed in 1..=4 {
        let lanes = random_lanes(400, seed);
        let yes = check_flags(&lanes);
        assert!(yes > 40, "seed {seed}: {yes} intersection lanes");
        check_nearest(&lanes, 2000, seed);
    }
}

#[test]
fn real_maps_get_the_brute_force_flags_and_nearest_lanes() {
    for f in real_files() {
        let mut s = Scenario::load(&f).unwrap_or_else(|e| panic!("{e}"));
        check_flags(&s.lanes);
        let found = check_nearest(&s.lanes, 2000, 5);
        assert!(found > 500, "{}: only {found} matched", f.display());
        // the same map without its flags: derived everywhere
        for l in &mut s.lanes {
            l.is_intersection = None;
        }
        let yes = check_flags(&s.lanes);
        assert!(yes > 0, "{}: no junction derived", f.display());
    }
}

#[test]
fn an_index_of_other_lanes_is_refused() {
    let a = GridCity::with_lanes(100).build("a");
    let b = GridCity::with_lanes(1000).build("b");
    let graph = LaneGraph::new(&a);
    assert!(LaneGraph::with_index(&b.lanes, Arc::clone(graph.index())).is_none());
    assert!(LaneGraph::with_index(&a.lanes, Arc::clone(graph.index())).is_some());
}
