//! A synthetic grid city of any size, shaped like a nuScenes-style centreline map: straight
//! two-way roads between junctions and one connector per movement in each junction, with no
//! `is_intersection` flags and no lane connectivity (the map queries must derive both), plus
//! crosswalks, kerbs and a few agents around an ego driving through the middle. Map-size
//! benchmarks and the index-versus-brute-force tests build their maps here.

use crate::types::{
    Agent, AgentType, FORMAT_NAME, FORMAT_VERSION, Lane, LaneKind, Point2, Scenario,
};

/// The shape of a grid city.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridCity {
    /// Junctions along x and along y (at least 2 each).
    pub nodes_x: usize,
    pub nodes_y: usize,
    /// Distance between neighbouring junction centres.
    pub block_m: f64,
    /// From a junction centre to where its roads' lanes start.
    pub junction_half_m: f64,
    /// Centreline point spacing on the straight lanes.
    pub point_spacing_m: f64,
    /// Log length at 0.1 s.
    pub num_steps: usize,
}

impl Default for GridCity {
    fn default() -> Self {
        GridCity {
            nodes_x: 3,
            nodes_y: 3,
            block_m: 100.0,
            junction_half_m: 12.0,
            point_spacing_m: 5.0,
            num_steps: 80,
        }
    }
}

const HALF_LANE_M: f64 = 1.75;
const KERB_M: f64 = 3.5;
const SPEED_MPS: f64 = 8.0;

/// The four sides of a junction, each with the lane that arrives from it and the lane that
/// leaves towards it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    West,
    East,
    South,
    North,
}

const SIDES: [Side; 4] = [Side::West, Side::East, Side::South, Side::North];

impl Side {
    /// Unit vector from the junction centre towards this side.
    fn dir(self) -> Point2 {
        match self {
            Side::West => [-1.0, 0.0],
            Side::East => [1.0, 0.0],
            Side::South => [0.0, -1.0],
            Side::North => [0.0, 1.0],
        }
    }
}

impl GridCity {
    /// The grid whose lane count is nearest `lanes` (square or one node longer in y).
    pub fn with_lanes(lanes: usize) -> Self {
        let mut best = GridCity::default();
        let mut best_err = usize::MAX;
        for n in 2..=400 {
            for (nx, ny) in [(n, n), (n, n + 1)] {
                let g = GridCity {
                    nodes_x: nx,
                    nodes_y: ny,
                    ..GridCity::default()
                };
                let err = g.lane_count().abs_diff(lanes);
                if err < best_err {
                    best_err = err;
                    best = g;
                }
            }
            let square = GridCity {
                nodes_x: n,
                nodes_y: n,
                ..GridCity::default()
            };
            if square.lane_count() > 2 * lanes {
                break;
            }
        }
        best
    }

    /// Lanes the map will have: two per road, `d (d - 1)` connectors per junction of degree d.
    pub fn lane_count(&self) -> usize {
        let (nx, ny) = (self.nodes_x, self.nodes_y);
        let roads = nx.saturating_sub(1) * ny + nx * ny.saturating_sub(1);
        let connectors: usize = (0..nx)
            .flat_map(|i| (0..ny).map(move |j| (i, j)))
            .map(|(i, j)| {
                let d = self.degree(i, j);
                d * d.saturating_sub(1)
            })
            .sum();
        2 * roads + connectors
    }

    fn has_road(&self, i: usize, j: usize, side: Side) -> bool {
        match side {
            Side::West => i > 0,
            Side::East => i + 1 < self.nodes_x,
            Side::South => j > 0,
            Side::North => j + 1 < self.nodes_y,
        }
    }

    fn degree(&self, i: usize, j: usize) -> usize {
        SIDES.iter().filter(|&&s| self.has_road(i, j, s)).count()
    }

    fn centre(&self, i: usize, j: usize) -> Point2 {
        [i as f64 * self.block_m, j as f64 * self.block_m]
    }

    /// Where the lane arriving from `side` ends, and its heading (towards the centre).
    fn entry(&self, c: Point2, side: Side) -> (Point2, Point2) {
        let d = side.dir();
        // driving towards the centre, the lane keeps to its right
        let heading = [-d[0], -d[1]];
        let right = [heading[1], -heading[0]];
        let p = [
            c[0] + d[0] * self.junction_half_m + right[0] * HALF_LANE_M,
            c[1] + d[1] * self.junction_half_m + right[1] * HALF_LANE_M,
        ];
        (p, heading)
    }

    /// Where the lane leaving towards `side` starts, and its heading (away from the centre).
    fn exit(&self, c: Point2, side: Side) -> (Point2, Point2) {
        let heading = side.dir();
        let right = [heading[1], -heading[0]];
        let p = [
            c[0] + heading[0] * self.junction_half_m + right[0] * HALF_LANE_M,
            c[1] + heading[1] * self.junction_half_m + right[1] * HALF_LANE_M,
        ];
        (p, heading)
    }

    /// The y of the road the ego drives along (eastbound) and the x it starts at.
    fn ego_start(&self) -> (Point2, usize) {
        let j = self.nodes_y / 2;
        let i = (self.nodes_x / 2).saturating_sub(1);
        let c = self.centre(i, j);
        ([c[0] + self.junction_half_m + 5.0, c[1] - HALF_LANE_M], j)
    }

    /// The scenario: lanes, crosswalks at every junction arm, kerbs along every road, and an
    /// ego with traffic around it (a leader, an oncoming car, a crossing car, a parked car, a
    /// pedestrian, a barrier).
    pub fn build(&self, id: &str) -> Scenario {
        let mut lanes = Vec::with_capacity(self.lane_count());
        let mut crosswalks = Vec::new();
        let mut road_edges = Vec::new();
        let lane = |id: String, centerline: Vec<Point2>| Lane {
            id,
            kind: LaneKind::Vehicle,
            centerline,
            left_boundary: None,
            right_boundary: None,
            successors: Vec::new(),
            predecessors: Vec::new(),
            left_neighbors: Vec::new(),
            right_neighbors: Vec::new(),
            speed_limit_mps: None,
            is_intersection: None,
            is_roundabout: None,
        };
        for j in 0..self.nodes_y {
            for i in 0..self.nodes_x {
                let c = self.centre(i, j);
                // the roads to the east and to the north, one lane each way, and their kerbs
                for (side, ni, nj) in [(Side::East, i + 1, j), (Side::North, i, j + 1)] {
                    if !self.has_road(i, j, side) {
                        continue;
                    }
                    let far = self.centre(ni, nj);
                    let opposite = if side == Side::East {
                        Side::West
                    } else {
                        Side::South
                    };
                    let (a, _) = self.exit(c, side);
                    let (b, _) = self.entry(far, opposite);
                    lanes.push(lane(format!("road_{i}_{j}_{side:?}_out"), self.line(a, b)));
                    let (a, _) = self.exit(far, opposite);
                    let (b, _) = self.entry(c, side);
                    lanes.push(lane(format!("road_{i}_{j}_{side:?}_back"), self.line(a, b)));
                    let d = side.dir();
                    let left = [-d[1], d[0]];
                    for s in [KERB_M, -KERB_M] {
                        let off = |p: Point2| [p[0] + left[0] * s, p[1] + left[1] * s];
                        let from = [
                            c[0] + d[0] * self.junction_half_m,
                            c[1] + d[1] * self.junction_half_m,
                        ];
                        let to = [
                            far[0] - d[0] * self.junction_half_m,
                            far[1] - d[1] * self.junction_half_m,
                        ];
                        road_edges.push(self.line(off(from), off(to)));
                    }
                }
                // connectors: every movement but the U-turn, and a crosswalk on every arm
                for s_in in SIDES {
                    if !self.has_road(i, j, s_in) {
                        continue;
                    }
                    let d = s_in.dir();
                    let across = [-d[1], d[0]];
                    let mid = self.junction_half_m - 2.0;
                    let corner = |u: f64, v: f64| {
                        [
                            c[0] + d[0] * (mid + u) + across[0] * v,
                            c[1] + d[1] * (mid + u) + across[1] * v,
                        ]
                    };
                    crosswalks.push(vec![
                        corner(-1.5, -KERB_M),
                        corner(1.5, -KERB_M),
                        corner(1.5, KERB_M),
                        corner(-1.5, KERB_M),
                    ]);
                    for s_out in SIDES {
                        if s_out == s_in || !self.has_road(i, j, s_out) {
                            continue;
                        }
                        let (a, ha) = self.entry(c, s_in);
                        let (b, hb) = self.exit(c, s_out);
                        lanes.push(lane(
                            format!("conn_{i}_{j}_{s_in:?}_{s_out:?}"),
                            bezier(a, ha, b, hb, 8),
                        ));
                    }
                }
            }
        }
        let agents = self.agents();
        Scenario {
            format: FORMAT_NAME.into(),
            version: FORMAT_VERSION,
            id: id.into(),
            source: "synthetic grid city (scenario::GridCity)".into(),
            license: "Apache-2.0".into(),
            dt_s: 0.1,
            num_steps: self.num_steps,
            ego_index: 0,
            agents,
            lanes,
            road_edges,
            drivable_areas: Vec::new(),
            crosswalks,
            route: None,
            traffic_lights: Vec::new(),
        }
    }

    /// A straight line sampled every `point_spacing_m`.
    fn line(&self, a: Point2, b: Point2) -> Vec<Point2> {
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let n = ((len / self.point_spacing_m).ceil() as usize).max(1);
        (0..=n)
            .map(|k| {
                let u = k as f64 / n as f64;
                [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])]
            })
            .collect()
    }

    fn agents(&self) -> Vec<Agent> {
        let n = self.num_steps;
        let (start, j) = self.ego_start();
        let moving = |id: &str, p: Point2, v: Point2, agent_type: AgentType| {
            let heading = if v[0] == 0.0 && v[1] == 0.0 {
                0.0
            } else {
                v[1].atan2(v[0])
            };
            let (length_m, width_m) = match agent_type {
                AgentType::Pedestrian => (0.6, 0.6),
                AgentType::Static => (1.0, 2.0),
                _ => (4.6, 1.9),
            };
            Agent {
                id: id.into(),
                agent_type,
                length_m,
                width_m,
                size_is_default: false,
                x: (0..n).map(|t| p[0] + v[0] * t as f64 * 0.1).collect(),
                y: (0..n).map(|t| p[1] + v[1] * t as f64 * 0.1).collect(),
                heading: vec![heading; n],
                vx: vec![v[0]; n],
                vy: vec![v[1]; n],
                valid: vec![true; n],
            }
        };
        let road_y = j as f64 * self.block_m;
        let cross = self.centre(self.nodes_x / 2, j);
        vec![
            moving("ego", start, [SPEED_MPS, 0.0], AgentType::Vehicle),
            moving(
                "leader",
                [start[0] + 20.0, start[1]],
                [SPEED_MPS, 0.0],
                AgentType::Vehicle,
            ),
            moving(
                "oncoming",
                [start[0] + 60.0, road_y + HALF_LANE_M],
                [-SPEED_MPS, 0.0],
                AgentType::Vehicle,
            ),
            moving(
                "crossing",
                [cross[0] + HALF_LANE_M, cross[1] - 60.0],
                [0.0, SPEED_MPS],
                AgentType::Vehicle,
            ),
            moving(
                "parked",
                [start[0] + 35.0, road_y - KERB_M - 1.5],
                [0.0, 0.0],
                AgentType::Vehicle,
            ),
            moving(
                "pedestrian",
                [start[0] + 10.0, road_y + KERB_M + 1.0],
                [1.2, 0.0],
                AgentType::Pedestrian,
            ),
            moving(
                "barrier",
                [start[0] + 45.0, road_y - KERB_M - 0.5],
                [0.0, 0.0],
                AgentType::Static,
            ),
        ]
    }
}

/// A cubic Bezier from `a` (heading `ha`) to `b` (heading `hb`), `n` segments; a straight line
/// where the headings agree.
fn bezier(a: Point2, ha: Point2, b: Point2, hb: Point2, n: usize) -> Vec<Point2> {
    let chord = (b[0] - a[0]).hypot(b[1] - a[1]);
    let k = chord * 0.4;
    let p1 = [a[0] + ha[0] * k, a[1] + ha[1] * k];
    let p2 = [b[0] - hb[0] * k, b[1] - hb[1] * k];
    (0..=n)
        .map(|s| {
            let t = s as f64 / n as f64;
            let u = 1.0 - t;
            let (w0, w1, w2, w3) = (u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t);
            [
                w0 * a[0] + w1 * p1[0] + w2 * p2[0] + w3 * b[0],
                w0 * a[1] + w1 * p1[1] + w2 * p2[1] + w3 * b[1],
            ]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_count_matches_the_built_map_and_the_target() {
        for target in [100, 1000, 10_000] {
            let g = GridCity::with_lanes(target);
            let s = g.build("grid");
            assert_eq!(s.lanes.len(), g.lane_count());
            let err = s.lanes.len().abs_diff(target) as f64 / target as f64;
            assert!(err < 0.1, "{target}: {} lanes", s.lanes.len());
            s.validate().expect("a valid scenario");
            assert!(s.lanes.iter().all(|l| l.is_intersection.is_none()
                && l.successors.is_empty()
                && l.predecessors.is_empty()));
        }
    }
}
