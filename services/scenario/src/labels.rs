//! Rule-based scene labels (the 7 classes of the EMoE paper, in its order) from the map and
//! the ego's ground-truth future.
//!
//! The rules, applied in this order to the ego's future 8 s from step `t`:
//! 1. roundabout: a future pose lies on a roundabout lane (flagged in generated maps, found by
//!    a loop heuristic in recorded ones);
//! 2. u_turn: |net heading change| > 150 deg;
//! 3. junction: a future pose lies on an intersection lane (the source's flag, or derived from
//!    the graph); then left / right by a net heading change beyond +-30 deg, else straight;
//! 4. other: outside junctions, a net change beyond 30 deg or a total change beyond 45 deg
//!    (curvy roads), a merge or split traversed, or a pose off every lane (pull-over, start);
//! 5. straight.
//!
//! A standing ego has no future path to read; the route ahead of it (30 m) stands in, so a
//! car waiting at a red light before a left turn is still a left turn.

use crate::geometry::{dist, polyline_point_at, project_onto_polyline, wrap_angle};
use crate::map::LaneGraph;
use crate::types::{LaneKind, Point2, Scenario};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The 7 scene types, in the paper's order (the index is the class id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneType {
    LeftTurnJunction,
    StraightJunction,
    RightTurnJunction,
    Straight,
    Roundabout,
    UTurn,
    Other,
}

impl SceneType {
    /// All types, in class-id order.
    pub const ALL: [SceneType; 7] = [
        SceneType::LeftTurnJunction,
        SceneType::StraightJunction,
        SceneType::RightTurnJunction,
        SceneType::Straight,
        SceneType::Roundabout,
        SceneType::UTurn,
        SceneType::Other,
    ];

    /// Class id, 0..7.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The type with this class id.
    pub fn from_index(i: usize) -> Option<SceneType> {
        Self::ALL.get(i).copied()
    }

    /// The snake_case name (`left_turn_junction`, ...).
    pub fn name(self) -> &'static str {
        match self {
            SceneType::LeftTurnJunction => "left_turn_junction",
            SceneType::StraightJunction => "straight_junction",
            SceneType::RightTurnJunction => "right_turn_junction",
            SceneType::Straight => "straight",
            SceneType::Roundabout => "roundabout",
            SceneType::UTurn => "u_turn",
            SceneType::Other => "other",
        }
    }

    /// The type with this name.
    pub fn from_name(name: &str) -> Option<SceneType> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }
}

impl std::fmt::Display for SceneType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Thresholds of the labeller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelConfig {
    /// Future steps read (80 = 8 s at 10 Hz).
    pub horizon_steps: usize,
    /// Net heading change beyond which a junction movement is a turn.
    pub turn_threshold_rad: f64,
    /// |Net heading change| beyond which the movement is a U-turn.
    pub u_turn_threshold_rad: f64,
    /// Outside junctions, a total (absolute) heading change beyond this is not straight.
    pub straight_total_heading_rad: f64,
    /// A future path shorter than this counts as standing still.
    pub min_path_m: f64,
    /// Length of the route stretch that stands in for a standing ego's path.
    pub standing_lookahead_m: f64,
    /// A pose farther than this from every lane agreeing in heading is off the lanes.
    pub off_lane_m: f64,
    /// Heading agreement for matching a pose to a lane.
    pub lane_heading_tolerance_rad: f64,
}

impl Default for LabelConfig {
    fn default() -> Self {
        Self {
            horizon_steps: 80,
            turn_threshold_rad: 30f64.to_radians(),
            u_turn_threshold_rad: 150f64.to_radians(),
            straight_total_heading_rad: 45f64.to_radians(),
            min_path_m: 2.0,
            standing_lookahead_m: 30.0,
            off_lane_m: 2.4,
            lane_heading_tolerance_rad: 60f64.to_radians(),
        }
    }
}

/// What the rules saw, kept with the label so a wrong label can be understood.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneLabel {
    pub scene: SceneType,
    /// Signed sum of the heading increments along the path, radians (not wrapped, so a
    /// U-turn reads about +-pi and a roundabout loop can exceed it).
    pub net_heading_change_rad: f64,
    /// Sum of the absolute heading increments, radians.
    pub total_heading_change_rad: f64,
    pub path_length_m: f64,
    /// The ego did not move `min_path_m`; the route ahead was read instead.
    pub standing: bool,
    pub in_junction: bool,
    pub in_roundabout: bool,
    pub off_lane: bool,
    pub merge_or_split: bool,
}

/// Labels samples of one scenario. Building it analyses the map once (junction flags,
/// roundabout loops, the route), so the dataset builder keeps one per scenario. It expects a
/// validated scenario (what [`Scenario::load`] returns).
#[derive(Debug, Clone)]
pub struct SceneLabeller<'a> {
    scenario: &'a Scenario,
    graph: LaneGraph<'a>,
    roundabout: Vec<bool>,
    /// The route as one polyline, for standing egos.
    route_line: Vec<Point2>,
    config: LabelConfig,
}

/// The step at which a whole scenario is labelled: the first with a full 2 s history
/// (T_H = 20 frames including the current one).
pub const SCENARIO_LABEL_STEP: usize = 19;

impl<'a> SceneLabeller<'a> {
    pub fn new(scenario: &'a Scenario, config: LabelConfig) -> Self {
        Self::with_graph(scenario, LaneGraph::new(scenario), config)
    }

    /// The labeller over a lane graph of `scenario` built already (its index shared).
    pub fn with_graph(scenario: &'a Scenario, graph: LaneGraph<'a>, config: LabelConfig) -> Self {
        let roundabout = roundabout_lanes(&graph);
        let route_line = scenario
            .route_or_derived_with(&graph)
            .iter()
            .filter_map(|id| graph.lane(id))
            .flat_map(|l| l.centerline.iter().copied())
            .fold(Vec::new(), |mut acc: Vec<Point2>, p| {
                if acc.last().is_none_or(|q| dist(*q, p) > 1e-3) {
                    acc.push(p);
                }
                acc
            });
        Self {
            scenario,
            graph,
            roundabout,
            route_line,
            config,
        }
    }

    pub fn scenario(&self) -> &'a Scenario {
        self.scenario
    }

    pub fn graph(&self) -> &LaneGraph<'a> {
        &self.graph
    }

    /// Whether lane `i` is part of a roundabout (flag or loop heuristic).
    pub fn is_roundabout_lane(&self, i: usize) -> bool {
        self.roundabout.get(i).copied().unwrap_or(false)
    }

    /// The label of the sample at step `t` (the ego's future `t+1 ..= t+horizon`).
    pub fn label(&self, t: usize) -> SceneLabel {
        let ego = self.scenario.ego();
        let end = (t + self.config.horizon_steps).min(self.scenario.num_steps.saturating_sub(1));
        let mut poses: Vec<(Point2, f64)> = (t..=end).filter_map(|k| ego.pose(k)).collect();
        let path_length_m: f64 = poses.windows(2).map(|w| dist(w[0].0, w[1].0)).sum();
        let standing = path_length_m < self.config.min_path_m;
        if standing {
            let start = poses
                .first()
                .copied()
                .or_else(|| (0..self.scenario.num_steps).rev().find_map(|k| ego.pose(k)));
            poses = match start {
                Some(s) => self.route_ahead(s),
                None => Vec::new(),
            };
        }
        self.classify(&poses, path_length_m, standing)
    }

    /// The label of the whole scenario (at [`SCENARIO_LABEL_STEP`], or step 0 for very short
    /// scenarios): what the generator's per-type cap counts.
    pub fn label_scenario(&self) -> SceneLabel {
        let t = if self.scenario.num_steps > SCENARIO_LABEL_STEP + 10 {
            SCENARIO_LABEL_STEP
        } else {
            0
        };
        self.label(t)
    }

    /// Poses every metre along the route for `standing_lookahead_m` from the ego's projection.
    fn route_ahead(&self, start: (Point2, f64)) -> Vec<(Point2, f64)> {
        let Some(proj) = project_onto_polyline(&self.route_line, start.0) else {
            return vec![start];
        };
        let n = self.config.standing_lookahead_m.ceil() as usize;
        (0..=n)
            .filter_map(|k| polyline_point_at(&self.route_line, proj.arc_length_m + k as f64))
            .collect()
    }

    fn classify(&self, poses: &[(Point2, f64)], path_length_m: f64, standing: bool) -> SceneLabel {
        let c = &self.config;
        let mut net = 0.0;
        let mut total = 0.0;
        let mut last_heading: Option<f64> = None;
        for w in poses.windows(2) {
            // Heading jitter of a crawling car is noise, not a turn.
            if dist(w[0].0, w[1].0) < 0.02 {
                continue;
            }
            let h0 = last_heading.unwrap_or(w[0].1);
            let d = wrap_angle(w[1].1 - h0);
            net += d;
            total += d.abs();
            last_heading = Some(w[1].1);
        }
        let mut in_junction = false;
        let mut in_roundabout = false;
        let mut off_lane = false;
        let mut merge_or_split = false;
        let mut prev_lane: Option<usize> = None;
        let kinds = [LaneKind::Vehicle, LaneKind::Bus];
        for &(p, h) in poses.iter().step_by(2) {
            let m = self.graph.nearest_lane(
                p,
                Some(h),
                c.lane_heading_tolerance_rad,
                c.off_lane_m,
                &kinds,
            );
            let Some(m) = m else {
                off_lane = true;
                continue;
            };
            let i = m.lane_index;
            in_junction |= self.graph.is_intersection(i);
            in_roundabout |= self.is_roundabout_lane(i);
            if let Some(prev) = prev_lane
                && prev != i
                && self.graph.is_successor(prev, i)
                && !self.graph.is_intersection(prev)
                && !self.graph.is_intersection(i)
            {
                // A merge: the lane entered is joined by another; a split: the lane left forks.
                let merge = self.graph.predecessors(i).count() > 1;
                let split = self.graph.successors(prev).count() > 1;
                merge_or_split |= merge || split;
            }
            prev_lane = Some(i);
        }
        let scene = if poses.len() < 2 {
            SceneType::Other
        } else if in_roundabout {
            SceneType::Roundabout
        } else if net.abs() > c.u_turn_threshold_rad {
            SceneType::UTurn
        } else if in_junction {
            if net > c.turn_threshold_rad {
                SceneType::LeftTurnJunction
            } else if net < -c.turn_threshold_rad {
                SceneType::RightTurnJunction
            } else {
                SceneType::StraightJunction
            }
        } else if off_lane
            || merge_or_split
            || net.abs() > c.turn_threshold_rad
            || total > c.straight_total_heading_rad
        {
            SceneType::Other
        } else {
            SceneType::Straight
        };
        SceneLabel {
            scene,
            net_heading_change_rad: net,
            total_heading_change_rad: total,
            path_length_m,
            standing,
            in_junction,
            in_roundabout,
            off_lane,
            merge_or_split,
        }
    }
}

/// Roundabout lanes: the flag where the map has one, else lanes on a short directed loop of
/// the lane graph that turns one full circle and is round (points at a near-constant distance
/// from the loop's centroid), which tells a roundabout from a city block driven around.
fn roundabout_lanes(graph: &LaneGraph<'_>) -> Vec<bool> {
    let lanes = graph.lanes();
    let mut out: Vec<bool> = lanes
        .iter()
        .map(|l| l.is_roundabout == Some(true))
        .collect();
    let mut on_loop = vec![false; lanes.len()];
    for start in 0..lanes.len() {
        if lanes[start].is_roundabout.is_some() || on_loop[start] {
            continue;
        }
        if let Some(cycle) = find_round_loop(graph, start) {
            for i in cycle {
                on_loop[i] = true;
            }
        }
    }
    for (i, flag) in out.iter_mut().enumerate() {
        if lanes[i].is_roundabout.is_none() && on_loop[i] {
            *flag = true;
        }
    }
    out
}

const LOOP_MAX_LENGTH_M: f64 = 260.0;
const LOOP_MAX_LANES: usize = 16;
const LOOP_SEARCH_BUDGET: usize = 4000;

fn find_round_loop(graph: &LaneGraph<'_>, start: usize) -> Option<Vec<usize>> {
    // Depth-first over successors, bounded by length and lane count.
    let mut stack: Vec<(usize, Vec<usize>, f64)> = vec![(start, vec![start], 0.0)];
    // Dense junctions have many short connectors; the budget keeps the search linear-ish.
    let mut budget = LOOP_SEARCH_BUDGET;
    while let Some((node, path, len)) = stack.pop() {
        budget = budget.checked_sub(1)?;
        for s in graph.successors(node) {
            if s == start {
                if is_round(graph, &path) {
                    return Some(path.clone());
                }
                continue;
            }
            if path.contains(&s) || path.len() >= LOOP_MAX_LANES {
                continue;
            }
            let l = len + graph.lanes()[s].length_m();
            if l > LOOP_MAX_LENGTH_M {
                continue;
            }
            let mut p = path.clone();
            p.push(s);
            stack.push((s, p, l));
        }
    }
    None
}

fn is_round(graph: &LaneGraph<'_>, cycle: &[usize]) -> bool {
    let pts: Vec<Point2> = cycle
        .iter()
        .flat_map(|&i| graph.lanes()[i].centerline.iter().copied())
        .collect();
    if pts.len() < 6 {
        return false;
    }
    let mut turn = 0.0;
    for w in pts.windows(3) {
        let h0 = (w[1][1] - w[0][1]).atan2(w[1][0] - w[0][0]);
        let h1 = (w[2][1] - w[1][1]).atan2(w[2][0] - w[1][0]);
        if dist(w[0], w[1]) > 1e-6 && dist(w[1], w[2]) > 1e-6 {
            turn += wrap_angle(h1 - h0);
        }
    }
    let n = pts.len() as f64;
    let cx = pts.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = pts.iter().map(|p| p[1]).sum::<f64>() / n;
    let radii: Vec<f64> = pts.iter().map(|p| (p[0] - cx).hypot(p[1] - cy)).collect();
    let mean = radii.iter().sum::<f64>() / n;
    let var = radii.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
    turn.abs() > 1.5 * PI && mean > 5.0 && var.sqrt() / mean < 0.25
}
