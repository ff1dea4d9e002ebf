//! The simulator's view of a scenario: tracks as per-step boxes, and the map indexed for the
//! queries the metrics and planners make (lanes at a point, drivable area, route line).

use kinematics::{IndexedPolygon, OrientedBox, Polyline, Pose2, distance_to_polygon_border};
use scenario::{AgentType, BoxGrid, LaneGraph, LaneIndex, LaneKind, Scenario, aabb_of};
use std::collections::HashMap;
use std::sync::Arc;

/// Half width given to a lane side whose boundary the source does not have.
/// Cell size of the map's spatial hash.
const GRID_CELL_M: f64 = 10.0;
/// How far [`MapIndex::distance_outside_drivable_m`] looks for the drivable area (the lane grid
/// it replaced looked at the 3 x 3 cells of 10 m around the point's, 10-20 m).
const DRIVABLE_SEARCH_M: f64 = 20.0;

/// An agent's state at one step: box centre, heading, velocity in the map frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentState {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
}

impl AgentState {
    pub fn speed_mps(&self) -> f64 {
        (self.vx_mps * self.vx_mps + self.vy_mps * self.vy_mps).sqrt()
    }
}

/// One agent's logged track.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentTrack {
    pub id: String,
    pub kind: AgentType,
    pub length_m: f64,
    pub width_m: f64,
    pub states: Vec<Option<AgentState>>,
}

impl AgentTrack {
    pub fn state(&self, t: usize) -> Option<AgentState> {
        self.states.get(t).copied().flatten()
    }

    /// The observed positions joined into a line (the logged path).
    pub fn path(&self) -> Polyline {
        Polyline::new(self.states.iter().flatten().map(|s| [s.x_m, s.y_m]))
    }
}

/// An object the ego sees at one step (replayed from the log or simulated).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackedObject {
    /// Index into [`World::agents`]: the track's identity across steps.
    pub track: usize,
    pub kind: AgentType,
    pub state: AgentState,
    pub length_m: f64,
    pub width_m: f64,
}

impl TrackedObject {
    pub fn oriented_box(&self) -> OrientedBox {
        OrientedBox::new(
            Pose2::new(self.state.x_m, self.state.y_m, self.state.heading_rad),
            self.length_m,
            self.width_m,
        )
    }

    /// nuPlan's `Agent` (moving kinds) as opposed to its `StaticObject`.
    pub fn is_agent(&self) -> bool {
        matches!(
            self.kind,
            AgentType::Vehicle | AgentType::Pedestrian | AgentType::Cyclist
        )
    }

    /// Speed as nuPlan reads it: the velocity magnitude of agents, zero for static objects.
    pub fn speed_mps(&self) -> f64 {
        if self.is_agent() {
            self.state.speed_mps()
        } else {
            0.0
        }
    }
}

/// One lane prepared for geometric queries.
#[derive(Debug, Clone)]
pub struct MapLane {
    pub id: String,
    pub kind: LaneKind,
    pub centerline: Polyline,
    /// Lane area: left boundary then the right boundary reversed.
    pub polygon: Vec<[f64; 2]>,
    /// min x, min y, max x, max y.
    pub aabb: [f64; 4],
    pub speed_limit_mps: Option<f64>,
    pub is_intersection: bool,
    /// `polygon` indexed for fast point queries.
    pub area: IndexedPolygon,
    pub successors: Vec<usize>,
    pub predecessors: Vec<usize>,
}

impl MapLane {
    /// Lanes for cars (the route, driving direction and speed limits read only these).
    pub fn is_for_cars(&self) -> bool {
        matches!(self.kind, LaneKind::Vehicle | LaneKind::Bus)
    }
}

/// The map with a uniform grid over lane polygons.
#[derive(Debug, Clone, Default)]
pub struct MapIndex {
    pub lanes: Vec<MapLane>,
    pub road_edges: Vec<Polyline>,
    /// Junction areas: the convex hull of each cluster of overlapping intersection lanes. As
    /// nuPlan's intersection polygons, they make the whole junction drivable, not only its
    /// connector lanes (a turning car sweeps beyond a single connector's width).
    pub junctions: Vec<IndexedPolygon>,
    /// The scenario's road-surface polygons (`drivable_areas`: carriageways to the kerb,
    /// circulatory roadways), drivable as nuPlan's roadblock polygons are.
    pub road_areas: Vec<IndexedPolygon>,
    /// Boxes of the lanes by index, then of the junctions as `lanes.len() + j`, then of the
    /// road areas after the junctions.
    grid: BoxGrid,
}

/// Convex hull (Andrew's monotone chain), counter-clockwise.
fn convex_hull(mut points: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    points.retain(|p| p[0].is_finite() && p[1].is_finite());
    points.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    points.dedup();
    if points.len() < 3 {
        return points;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(points.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(points.iter())
        } else {
            Box::new(points.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Clusters of intersection lanes whose boxes overlap, each as the hull of their areas.
fn junction_hulls(lanes: &[MapLane]) -> Vec<IndexedPolygon> {
    let ids: Vec<usize> = (0..lanes.len())
        .filter(|&i| {
            lanes[i].is_intersection
                && lanes[i].polygon.len() >= 3
                && lanes[i].aabb.iter().all(|v| v.is_finite())
        })
        .collect();
    let mut parent: Vec<usize> = (0..ids.len()).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    // Pairs of overlapping boxes from a grid (not every pair), merged in the order of the
    // pairs scan (a ascending, then b), so the clusters and their roots are the same.
    let grid = BoxGrid::new(ids.iter().map(|&i| lanes[i].aabb).collect(), 25.0);
    let mut near = Vec::new();
    for a in 0..ids.len() {
        grid.query(lanes[ids[a]].aabb, &mut near);
        for &b in near.iter().filter(|&&b| b > a) {
            let (p, q) = (&lanes[ids[a]].aabb, &lanes[ids[b]].aabb);
            if p[0] <= q[2] && q[0] <= p[2] && p[1] <= q[3] && q[1] <= p[3] {
                let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                parent[ra] = rb;
            }
        }
    }
    let mut groups: HashMap<usize, Vec<[f64; 2]>> = HashMap::new();
    for k in 0..ids.len() {
        let root = find(&mut parent, k);
        groups
            .entry(root)
            .or_default()
            .extend(lanes[ids[k]].polygon.iter().copied());
    }
    let mut roots: Vec<usize> = groups.keys().copied().collect();
    roots.sort_unstable();
    roots
        .into_iter()
        .filter_map(|r| groups.remove(&r))
        .map(convex_hull)
        .filter(|h| h.len() >= 3)
        .map(IndexedPolygon::new)
        .collect()
}

/// Distance from `p` to an axis-aligned box (0 inside).
fn aabb_distance(p: [f64; 2], aabb: &[f64; 4]) -> f64 {
    let dx = (aabb[0] - p[0]).max(p[0] - aabb[2]).max(0.0);
    let dy = (aabb[1] - p[1]).max(p[1] - aabb[3]).max(0.0);
    (dx * dx + dy * dy).sqrt()
}

impl MapIndex {
    pub fn new(scenario: &Scenario) -> Self {
        Self::with_graph(scenario, &LaneGraph::new(scenario))
    }

    /// The index over a lane graph of `scenario` built already (its junction flags).
    pub fn with_graph(scenario: &Scenario, graph: &LaneGraph<'_>) -> Self {
        let ids: HashMap<&str, usize> = scenario
            .lanes
            .iter()
            .enumerate()
            .map(|(i, l)| (l.id.as_str(), i))
            .collect();
        let mut lanes = Vec::with_capacity(scenario.lanes.len());
        for (i, lane) in scenario.lanes.iter().enumerate() {
            let centerline = Polyline::new(lane.centerline.iter().copied());
            let (left, right) = graph.boundaries(i);
            let mut polygon: Vec<[f64; 2]> = left
                .iter()
                .copied()
                .filter(|p| p[0].is_finite() && p[1].is_finite())
                .collect();
            polygon.extend(
                right
                    .iter()
                    .rev()
                    .copied()
                    .filter(|p| p[0].is_finite() && p[1].is_finite()),
            );
            let mut aabb = [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ];
            for p in &polygon {
                aabb[0] = aabb[0].min(p[0]);
                aabb[1] = aabb[1].min(p[1]);
                aabb[2] = aabb[2].max(p[0]);
                aabb[3] = aabb[3].max(p[1]);
            }
            let link = |names: &[String]| {
                names
                    .iter()
                    .filter_map(|n| ids.get(n.as_str()).copied())
                    .collect()
            };
            lanes.push(MapLane {
                id: lane.id.clone(),
                kind: lane.kind,
                centerline,
                area: IndexedPolygon::new(polygon.clone()),
                polygon,
                aabb,
                speed_limit_mps: lane.speed_limit_mps.filter(|v| v.is_finite() && *v > 0.0),
                is_intersection: graph.is_intersection(i),
                successors: link(&lane.successors),
                predecessors: link(&lane.predecessors),
            });
        }
        let junctions = junction_hulls(&lanes);
        let road_areas: Vec<IndexedPolygon> = scenario
            .drivable_areas
            .iter()
            .filter(|a| a.len() >= 3)
            .map(|a| IndexedPolygon::new(a.clone()))
            .collect();
        // one box per grid entry; an area with fewer than three points or a non-finite box is
        // left out (an empty box is not indexed), as nothing can lie in it
        let boxes = lanes
            .iter()
            .map(|l| &l.area)
            .chain(junctions.iter())
            .chain(road_areas.iter())
            .map(|area| {
                if area.points.len() < 3 || !area.aabb.iter().all(|v| v.is_finite()) {
                    aabb_of(std::iter::empty())
                } else {
                    area.aabb
                }
            })
            .collect();
        let grid = BoxGrid::new(boxes, GRID_CELL_M);
        let road_edges = scenario
            .road_edges
            .iter()
            .map(|e| Polyline::new(e.iter().copied()))
            .collect();
        Self {
            lanes,
            road_edges,
            junctions,
            road_areas,
            grid,
        }
    }

    /// Grid entries whose box may hold `p`.
    fn candidates(&self, p: [f64; 2]) -> impl Iterator<Item = usize> + '_ {
        self.grid.at(p)
    }

    /// The area and box of grid entry `i` (a lane, or a junction after the lanes).
    fn area(&self, i: usize) -> &IndexedPolygon {
        match self.lanes.get(i) {
            Some(l) => &l.area,
            None => {
                let j = i - self.lanes.len();
                self.junctions
                    .get(j)
                    .unwrap_or_else(|| &self.road_areas[j - self.junctions.len()])
            }
        }
    }

    /// Car lanes whose area contains `p`, in map order.
    pub fn car_lanes_at(&self, p: [f64; 2]) -> Vec<usize> {
        let mut lanes: Vec<usize> = self
            .candidates(p)
            .filter(|&i| {
                let Some(l) = self.lanes.get(i) else {
                    return false;
                };
                l.is_for_cars()
                    && p[0] >= l.aabb[0]
                    && p[0] <= l.aabb[2]
                    && p[1] >= l.aabb[1]
                    && p[1] <= l.aabb[3]
                    && l.area.contains(p)
            })
            .collect();
        // the cell's entries come first, then the grid's overflow list: map order again
        lanes.sort_unstable();
        lanes
    }

    /// The one lane the ego at `p` with `heading_rad` drives in, as nuPlan's route extraction
    /// picks it among overlapping lanes: the previous lane while it still contains the point,
    /// else one connected to it, else the lane whose direction agrees best with the heading.
    pub fn driven_lane(
        &self,
        p: [f64; 2],
        heading_rad: f64,
        previous: Option<usize>,
    ) -> Option<usize> {
        let lanes = self.car_lanes_at(p);
        if let Some(prev) = previous {
            if lanes.contains(&prev) {
                return Some(prev);
            }
            if let Some(&next) = lanes.iter().find(|&&l| self.connected(prev, l)) {
                return Some(next);
            }
        }
        lanes.into_iter().min_by(|&a, &b| {
            let mismatch = |l: usize| {
                self.lanes[l]
                    .centerline
                    .project(p)
                    .map(|pr| kinematics::wrap_angle(pr.heading_rad - heading_rad).abs())
                    .unwrap_or(f64::INFINITY)
            };
            mismatch(a).total_cmp(&mismatch(b))
        })
    }

    /// Whether `p` is in the drivable area (any lane's area or junction).
    pub fn is_drivable(&self, p: [f64; 2]) -> bool {
        self.candidates(p).any(|i| self.area(i).contains(p))
    }

    /// Distance from `p` to the drivable area: 0 inside; outside, the distance to the nearest
    /// area whose box comes within [`DRIVABLE_SEARCH_M`] of `p` (infinite when none is that
    /// close, which is far beyond any threshold the metrics use).
    pub fn distance_outside_drivable_m(&self, p: [f64; 2]) -> f64 {
        if self.is_drivable(p) {
            return 0.0;
        }
        let mut near = Vec::new();
        self.grid.query_near(p, DRIVABLE_SEARCH_M, &mut near);
        let mut best = f64::INFINITY;
        for i in near {
            // The box is never farther than the polygon: skip areas it rules out.
            let area = self.area(i);
            if aabb_distance(p, &area.aabb) >= best {
                continue;
            }
            best = best.min(distance_to_polygon_border(p, &area.points));
        }
        best
    }

    /// Whether `p` lies more than `margin_m` outside the drivable area (cheaper than
    /// [`MapIndex::distance_outside_drivable_m`] when only the threshold matters).
    pub fn outside_drivable_by_more_than(&self, p: [f64; 2], margin_m: f64) -> bool {
        if self.is_drivable(p) {
            return false;
        }
        !self.grid.listed_near(p, margin_m).any(|i| {
            let area = self.area(i);
            aabb_distance(p, &area.aabb) <= margin_m && area.near_border(p, margin_m)
        })
    }

    /// Whether lane `b` directly follows or precedes lane `a`.
    pub fn connected(&self, a: usize, b: usize) -> bool {
        self.lanes
            .get(a)
            .is_some_and(|l| l.successors.contains(&b) || l.predecessors.contains(&b))
    }

    /// The speed limit nuPlan applies at a point in lanes `lanes`: a normal lane's own limit;
    /// for intersection connectors the largest limit of the lanes entering and leaving them;
    /// `None` where any of those limits is unknown.
    pub fn speed_limit_at(&self, lanes: &[usize]) -> Option<f64> {
        let first = *lanes.first()?;
        if !self.lanes[first].is_intersection {
            return self.lanes[first].speed_limit_mps;
        }
        let mut limits = Vec::new();
        for &i in lanes {
            let l = &self.lanes[i];
            for &j in l.successors.iter().chain(l.predecessors.iter()) {
                limits.push(self.lanes[j].speed_limit_mps);
            }
        }
        if limits.is_empty() || limits.iter().any(Option::is_none) {
            return None;
        }
        limits.into_iter().flatten().reduce(f64::max)
    }
}

/// A scenario prepared for simulation.
#[derive(Debug, Clone)]
pub struct World {
    /// The scenario itself, for planners that build their own input from it (the learned
    /// planner through the perception adapter's `FrameBuilder`).
    pub scenario: Scenario,
    pub dt_s: f64,
    pub num_steps: usize,
    /// The logged ego (box centre, as every track).
    /// First step with a valid logged ego: closed loop starts there at the earliest.
    pub first_ego_step: usize,
    pub ego_log: AgentTrack,
    /// All tracks except the ego.
    pub agents: Vec<AgentTrack>,
    pub map: MapIndex,
    /// The scenario crate's lane index (junction flags, nearest lanes), built once here and
    /// shared with the planners that prepare their own view of the map (the frame builder).
    pub lane_index: Arc<LaneIndex>,
    /// Indices of the route's lanes (the scenario's route, else derived from the ego's log).
    pub route_lanes: Vec<usize>,
    /// The route's centrelines joined into one line: the reference for progress and the
    /// baselines' path.
    pub route_line: Polyline,
    /// Scene type name from the labeller.
    pub scene_type: String,
}

/// Why a scenario cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    #[error("scenario {id}: ego_index {index} is out of range ({count} agents)")]
    NoEgo {
        id: String,
        index: usize,
        count: usize,
    },
    #[error("scenario {id}: the ego is valid at no step before the last")]
    EgoNeverValid { id: String },
    #[error("scenario {id}: dt {dt_s} s; the simulator runs at 0.1 s")]
    UnsupportedTimeStep { id: String, dt_s: f64 },
    #[error("scenario {id}: only {steps} steps")]
    TooShort { id: String, steps: usize },
}

fn track_of(agent: &scenario::Agent, num_steps: usize) -> AgentTrack {
    let states = (0..num_steps)
        .map(|t| {
            if !agent.is_valid(t) {
                return None;
            }
            let get = |v: &Vec<f64>| v.get(t).copied().filter(|x| x.is_finite());
            Some(AgentState {
                x_m: get(&agent.x)?,
                y_m: get(&agent.y)?,
                heading_rad: kinematics::wrap_angle(get(&agent.heading)?),
                vx_mps: get(&agent.vx).unwrap_or(0.0),
                vy_mps: get(&agent.vy).unwrap_or(0.0),
            })
        })
        .collect();
    AgentTrack {
        id: agent.id.clone(),
        kind: agent.agent_type,
        length_m: agent.length_m,
        width_m: agent.width_m,
        states,
    }
}

impl World {
    /// Prepares `scenario`; the scene type comes from the scenario crate's labeller.
    pub fn new(scenario: Scenario) -> Result<Self, WorldError> {
        let id = scenario.id.clone();
        if (scenario.dt_s - 0.1).abs() > 1e-6 {
            return Err(WorldError::UnsupportedTimeStep {
                id,
                dt_s: scenario.dt_s,
            });
        }
        if scenario.num_steps < 2 {
            return Err(WorldError::TooShort {
                id,
                steps: scenario.num_steps,
            });
        }
        let Some(ego) = scenario.agents.get(scenario.ego_index) else {
            return Err(WorldError::NoEgo {
                id,
                index: scenario.ego_index,
                count: scenario.agents.len(),
            });
        };
        let n = scenario.num_steps;
        let ego_log = track_of(ego, n);
        // Real logs often start before the ego is tracked (Waymo-style 1.1 s of history):
        // simulation starts at the first step with a valid ego, the frame builder masks the
        // missing history.
        let Some(first_ego_step) = (0..n.saturating_sub(1)).find(|&t| ego_log.state(t).is_some())
        else {
            return Err(WorldError::EgoNeverValid { id });
        };
        let agents = scenario
            .agents
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != scenario.ego_index)
            .map(|(_, a)| track_of(a, n))
            .collect();
        // one lane graph (one derivation of the junction flags) for the map, the route and the
        // scene label
        let graph = LaneGraph::new(&scenario);
        let map = MapIndex::with_graph(&scenario, &graph);
        let index_of: HashMap<&str, usize> = map
            .lanes
            .iter()
            .enumerate()
            .map(|(i, l)| (l.id.as_str(), i))
            .collect();
        let route_lanes: Vec<usize> = scenario
            .route_or_derived_with(&graph)
            .iter()
            .filter_map(|id| index_of.get(id.as_str()).copied())
            .collect();
        let mut route_line = Polyline::new(
            route_lanes
                .iter()
                .flat_map(|&i| map.lanes[i].centerline.points.iter().copied()),
        );
        if route_line.is_empty() {
            // No usable route: the logged ego path stands in for it.
            route_line = ego_log.path();
        }
        let lane_index = Arc::clone(graph.index());
        let scene_type =
            scenario::SceneLabeller::with_graph(&scenario, graph, scenario::LabelConfig::default())
                .label_scenario()
                .scene
                .name()
                .to_string();
        Ok(Self {
            scenario,
            dt_s: 0.1,
            num_steps: n,
            first_ego_step,
            ego_log,
            agents,
            map,
            lane_index,
            route_lanes,
            route_line,
            scene_type,
        })
    }

    /// The logged objects at step `t` (non-reactive agents).
    pub fn logged_objects(&self, t: usize) -> Vec<TrackedObject> {
        self.agents
            .iter()
            .enumerate()
            .filter_map(|(i, a)| {
                a.state(t).map(|state| TrackedObject {
                    track: i,
                    kind: a.kind,
                    state,
                    length_m: a.length_m,
                    width_m: a.width_m,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::two_lane_road;

    /// The junction clusters by testing every pair of intersection lanes (the definition).
    fn junction_hulls_all_pairs(lanes: &[MapLane]) -> Vec<Vec<[f64; 2]>> {
        let ids: Vec<usize> = (0..lanes.len())
            .filter(|&i| {
                lanes[i].is_intersection
                    && lanes[i].polygon.len() >= 3
                    && lanes[i].aabb.iter().all(|v| v.is_finite())
            })
            .collect();
        let mut parent: Vec<usize> = (0..ids.len()).collect();
        fn find(parent: &mut [usize], mut i: usize) -> usize {
            while parent[i] != i {
                i = parent[i];
            }
            i
        }
        for a in 0..ids.len() {
            for b in a + 1..ids.len() {
                let (p, q) = (&lanes[ids[a]].aabb, &lanes[ids[b]].aabb);
                if p[0] <= q[2] && q[0] <= p[2] && p[1] <= q[3] && q[1] <= p[3] {
                    let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                    parent[ra] = rb;
                }
            }
        }
        let mut groups: std::collections::BTreeMap<usize, Vec<[f64; 2]>> = Default::default();
        for k in 0..ids.len() {
            let root = find(&mut parent, k);
            groups
                .entry(root)
                .or_default()
                .extend(lanes[ids[k]].polygon.iter().copied());
        }
        groups
            .into_values()
            .map(convex_hull)
            .filter(|h| h.len() >= 3)
            .collect()
    }

    #[test]
    fn junction_clusters_from_grid_pairs_are_the_all_pairs_clusters() {
        let real = test_support::real_scenario_dir();
        let mut scenarios = vec![scenario::GridCity::with_lanes(1000).build("grid")];
        for f in scenario::scenario_files(&[real]).expect("the real recordings") {
            let mut s = Scenario::load(&f).expect("a real recording");
            scenarios.push(s.clone());
            // derived flags: more, and larger, clusters
            for l in &mut s.lanes {
                l.is_intersection = None;
            }
            scenarios.push(s);
        }
        assert_eq!(
            scenarios.len(),
            11,
            "the grid city and the five real recordings twice"
        );
        for s in &scenarios {
            let map = MapIndex::new(s);
            let expected = junction_hulls_all_pairs(&map.lanes);
            let got: Vec<Vec<[f64; 2]>> = map.junctions.iter().map(|j| j.points.clone()).collect();
            assert_eq!(got, expected, "{}", s.id);
            if s.id == "grid" {
                assert!(got.len() > 40, "one cluster per junction: {}", got.len());
            }
        }
    }

    /// The five real recordings as centreline-only maps deliver them (no boundaries, no
    /// connectivity, no flags, no road edges: `scripts/real_variants.py`): log replay stays
    /// inside the area derived from the centrelines. With a fixed 3.6 m lane the strip between
    /// an exit lane and its opposite neighbour (4.1-5.5 m apart) was left out, and the logged
    /// human failed DAC by 0.6 m on one of them.
    #[test]
    fn log_replay_passes_drivable_area_on_centreline_only_real_maps() {
        let real = test_support::real_scenario_dir();
        let files = scenario::scenario_files(&[real]).expect("the real recordings");
        assert_eq!(files.len(), 5, "the five real recordings: {files:?}");
        for f in files {
            let mut s = Scenario::load(&f).expect("a real recording");
            for l in &mut s.lanes {
                l.left_boundary = None;
                l.right_boundary = None;
                l.successors.clear();
                l.predecessors.clear();
                l.left_neighbors.clear();
                l.right_neighbors.clear();
                l.is_intersection = None;
            }
            s.road_edges.clear();
            let world = World::new(s).expect("world");
            let mut planner = crate::planners::baseline("log_replay").expect("log replay");
            let cfg = crate::SimConfig::default();
            let result = crate::simulate(&world, planner.as_mut(), &cfg).expect("simulated");
            let report = crate::metrics::evaluate(
                &world,
                &result.history,
                &cfg.params,
                &crate::MetricConfig::default(),
            );
            assert_eq!(
                report.drivable_area_compliance,
                1.0,
                "{}: a corner {:.2} m outside",
                f.display(),
                report.max_drivable_violation_m
            );
        }
    }

    #[test]
    fn map_queries_on_a_two_lane_road() {
        let world = World::new(two_lane_road(20, 5.0, Some(13.9), vec![])).expect("world");
        assert_eq!(world.agents.len(), 0);
        assert_eq!(world.route_lanes, vec![0]);
        assert_eq!(world.map.car_lanes_at([10.0, 0.5]), vec![0]);
        assert_eq!(world.map.car_lanes_at([10.0, 4.0]), vec![1]);
        assert!(world.map.car_lanes_at([10.0, 9.0]).is_empty());
        assert_eq!(world.map.distance_outside_drivable_m([10.0, 1.0]), 0.0);
        assert!((world.map.distance_outside_drivable_m([10.0, -2.3]) - 0.5).abs() < 1e-9);
        assert!(world.map.outside_drivable_by_more_than([10.0, -2.3], 0.3));
        assert!(!world.map.outside_drivable_by_more_than([10.0, -2.0], 0.3));
        assert_eq!(world.map.speed_limit_at(&[0]), Some(13.9));
        assert_eq!(world.map.driven_lane([10.0, 0.0], 0.0, None), Some(0));
    }

    #[test]
    fn junction_hull_covers_the_inside_of_a_turn() {
        // An L-shaped pair of intersection connectors: the corner between them is no lane's,
        // but it is the junction's.
        let mut s = two_lane_road(20, 5.0, None, vec![]);
        let mut a = crate::testutil::straight_lane("a", 100.0, 0.0, 10.0, None);
        a.is_intersection = Some(true);
        let mut b = crate::testutil::straight_lane("b", 0.0, 0.0, 10.0, None);
        // Turn b to run along +y at x = 10 from y = 100 to 110.
        for line in [&mut b.centerline]
            .into_iter()
            .chain(b.left_boundary.iter_mut())
            .chain(b.right_boundary.iter_mut())
        {
            for p in line.iter_mut() {
                *p = [10.0 - p[1], 100.0 + p[0]];
            }
        }
        b.is_intersection = Some(true);
        s.lanes.push(a);
        s.lanes.push(b);
        let world = World::new(s).expect("world");
        assert_eq!(world.map.junctions.len(), 1);
        let corner = [7.0, 104.0];
        assert!(world.map.car_lanes_at(corner).is_empty());
        assert!(world.map.is_drivable(corner));
        assert_eq!(world.map.distance_outside_drivable_m(corner), 0.0);
    }

    #[test]
    fn rejects_scenarios_it_cannot_simulate() {
        let mut s = two_lane_road(20, 5.0, None, vec![]);
        s.dt_s = 0.05;
        assert!(matches!(
            World::new(s),
            Err(WorldError::UnsupportedTimeStep { .. })
        ));
        let mut s = two_lane_road(20, 5.0, None, vec![]);
        s.ego_index = 7;
        assert!(matches!(World::new(s), Err(WorldError::NoEgo { .. })));
        let mut s = two_lane_road(20, 5.0, None, vec![]);
        s.agents[0].valid.iter_mut().for_each(|v| *v = false);
        assert!(matches!(
            World::new(s),
            Err(WorldError::EgoNeverValid { .. })
        ));
    }

    #[test]
    fn a_log_whose_ego_appears_late_starts_where_it_appears() {
        let mut s = two_lane_road(40, 5.0, None, vec![]);
        for t in 0..4 {
            s.agents[0].valid[t] = false;
        }
        let world = World::new(s).expect("a late ego is simulated");
        assert_eq!(world.first_ego_step, 4);
        let mut planner = crate::planners::LogReplay;
        let result = crate::simulate(&world, &mut planner, &crate::SimConfig::default())
            .expect("simulated from step 4");
        assert_eq!(result.history.start_step, 4);
        assert_eq!(result.history.ego.len(), 36);
        let report = crate::evaluate(
            &world,
            &result.history,
            &crate::SimConfig::default().params,
            &crate::MetricConfig::default(),
        );
        assert!(
            report.score > 0.9,
            "log replay of a late ego scores {}",
            report.score
        );
    }
}
