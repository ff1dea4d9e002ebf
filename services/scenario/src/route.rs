//! Route derivation for recorded scenarios: the lanes the ego's logged path runs along,
//! connected through the lane graph.

use crate::map::LaneGraph;
use crate::types::{LaneKind, Point2, Scenario};
use std::collections::{HashMap, VecDeque};

/// A pose counts as on a lane within this distance of its centreline (half a wide lane plus
/// the box-centre wobble of a recorded track).
const ON_LANE_M: f64 = 2.2;
/// Farther than this from every lane the pose is off the map and is skipped.
const MATCH_MAX_M: f64 = 4.0;
/// Heading agreement needed to match a lane (a lane change stays well inside this).
const MAX_HEADING_ERROR_RAD: f64 = std::f64::consts::FRAC_PI_3;
/// How far the derived route is extended past the end of the log along unambiguous
/// successors, so a planner near the end still sees the road ahead.
const EXTEND_M: f64 = 60.0;
/// Longest chain of lanes inserted to bridge two matched lanes.
const MAX_BRIDGE_LANES: usize = 6;

impl Scenario {
    /// The route if the file has one, else [`Scenario::derive_route`].
    pub fn route_or_derived(&self) -> Vec<String> {
        match &self.route {
            Some(r) if !r.is_empty() => r.clone(),
            _ => self.derive_route(),
        }
    }

    /// [`Scenario::route_or_derived`] over a lane graph of this scenario built already.
    pub fn route_or_derived_with(&self, graph: &LaneGraph<'_>) -> Vec<String> {
        match &self.route {
            Some(r) if !r.is_empty() => r.clone(),
            _ => self.derive_route_with(graph),
        }
    }

    /// Derives the route from the ego's logged path: the lanes its positions map to (with
    /// heading agreement and hysteresis, so it does not flicker between overlapping lanes),
    /// joined through successors where the matches skip lanes, then extended ahead.
    pub fn derive_route(&self) -> Vec<String> {
        self.derive_route_with(&LaneGraph::new(self))
    }

    /// [`Scenario::derive_route`] over a lane graph of this scenario built already (a graph of
    /// other lanes gives a meaningless route).
    pub fn derive_route_with(&self, graph: &LaneGraph<'_>) -> Vec<String> {
        debug_assert_eq!(graph.lanes().len(), self.lanes.len());
        let ego = self.ego();
        let vehicle_kinds = [LaneKind::Vehicle, LaneKind::Bus];
        let poses: Vec<(Point2, f64)> = (0..self.num_steps).filter_map(|t| ego.pose(t)).collect();
        let mut seq: Vec<usize> = Vec::new();
        let mut current: Option<usize> = None;
        for &(p, h) in &poses {
            if let Some(c) = current
                && on_lane(graph, c, p, h)
            {
                continue;
            }
            let next = current
                .and_then(|c| best_of(graph, ahead_of(graph, c), p, h))
                .or_else(|| {
                    current.and_then(|c| best_of(graph, graph.neighbors(c).collect(), p, h))
                })
                .or_else(|| {
                    graph
                        .nearest_lane(
                            p,
                            Some(h),
                            MAX_HEADING_ERROR_RAD,
                            MATCH_MAX_M,
                            &vehicle_kinds,
                        )
                        .or_else(|| {
                            graph.nearest_lane(p, Some(h), MAX_HEADING_ERROR_RAD, MATCH_MAX_M, &[])
                        })
                        .map(|m| m.lane_index)
                });
            if let Some(n) = next
                && Some(n) != current
            {
                seq.push(n);
                current = Some(n);
            }
        }
        let mut route = bridge(graph, &seq);
        extend(graph, &mut route);
        route
            .into_iter()
            .map(|i| self.lanes[i].id.clone())
            .collect()
    }
}

fn on_lane(graph: &LaneGraph<'_>, i: usize, p: Point2, h: f64) -> bool {
    graph.project(i, p).is_some_and(|proj| {
        proj.distance_m < ON_LANE_M
            && proj.overshoot_m.abs() < 0.5
            && crate::wrap_angle(h - proj.heading_rad).abs() < MAX_HEADING_ERROR_RAD
    })
}

/// Successors and their successors: at 10 Hz a short connector can be skipped in one step.
fn ahead_of(graph: &LaneGraph<'_>, i: usize) -> Vec<usize> {
    let mut out: Vec<usize> = graph.successors(i).collect();
    let first = out.clone();
    for s in first {
        out.extend(graph.successors(s));
    }
    out
}

fn best_of(graph: &LaneGraph<'_>, candidates: Vec<usize>, p: Point2, h: f64) -> Option<usize> {
    candidates
        .into_iter()
        .filter(|&c| on_lane(graph, c, p, h))
        .min_by(|&a, &b| {
            let da = graph.project(a, p).map_or(f64::INFINITY, |q| q.distance_m);
            let db = graph.project(b, p).map_or(f64::INFINITY, |q| q.distance_m);
            da.total_cmp(&db)
        })
}

/// Inserts the shortest successor chain between consecutive matched lanes that are neither
/// successors nor neighbours; pairs that cannot be joined are kept as they are.
fn bridge(graph: &LaneGraph<'_>, seq: &[usize]) -> Vec<usize> {
    let mut out: Vec<usize> = Vec::new();
    for &lane in seq {
        if let Some(&prev) = out.last()
            && !graph.is_successor(prev, lane)
            && !graph.is_neighbor(prev, lane)
            && let Some(path) = shortest_chain(graph, prev, lane)
        {
            out.extend(path.into_iter().skip(1).take_while(|&l| l != lane));
        }
        if out.last() != Some(&lane) {
            out.push(lane);
        }
    }
    out
}

fn shortest_chain(graph: &LaneGraph<'_>, from: usize, to: usize) -> Option<Vec<usize>> {
    let mut parent: HashMap<usize, usize> = HashMap::new();
    let mut queue = VecDeque::from([(from, 0usize)]);
    parent.insert(from, from);
    while let Some((i, depth)) = queue.pop_front() {
        if i == to {
            let mut path = vec![to];
            let mut cur = to;
            while cur != from {
                cur = *parent.get(&cur)?;
                path.push(cur);
            }
            path.reverse();
            return Some(path);
        }
        if depth >= MAX_BRIDGE_LANES {
            continue;
        }
        for s in graph.successors(i) {
            if let std::collections::hash_map::Entry::Vacant(e) = parent.entry(s) {
                e.insert(i);
                queue.push_back((s, depth + 1));
            }
        }
    }
    None
}

fn extend(graph: &LaneGraph<'_>, route: &mut Vec<usize>) {
    let mut added_m = 0.0;
    while added_m < EXTEND_M {
        let Some(&last) = route.last() else { return };
        let mut succ = graph.successors(last);
        let (Some(next), None) = (succ.next(), succ.next()) else {
            return;
        };
        if route.contains(&next) {
            return;
        }
        added_m += graph.lanes()[next].length_m();
        route.push(next);
    }
}
