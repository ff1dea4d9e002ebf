//! Map queries over a scenario's lanes: lookup by id, nearest lane to a pose, projection onto
//! a lane, intersection membership derived from the graph where the source does not say.
//!
//! Geometric searches go through a [`LaneIndex`] (a grid over the centrelines' boxes), so a
//! query costs what is near it, not what is on the map; each has a `_brute_force` twin, the
//! definition by scanning every lane, that the tests hold the index to.

use crate::geometry::{Projection, project_onto_polyline, wrap_angle};
use crate::spatial::{Aabb, BoxGrid, aabb_of};
use crate::types::{Lane, LaneKind, Point2, Scenario};
use std::collections::HashMap;
use std::sync::Arc;

/// Grid cell of the lane index: a few cells per straight lane, a junction's connectors in one
/// or two.
const LANE_CELL_M: f64 = 25.0;

/// Half the width of a lane whose map draws no boundary on a side and has no neighbour there
/// (a 3.6 m lane: inside the 3.2-3.9 m inter-quartile range of the lane widths on the five
/// real Argoverse 2 maps, median 3.4 m); see [`LaneGraph::boundaries`].
pub const DEFAULT_HALF_LANE_WIDTH_M: f64 = 1.8;
/// Farthest centreline spacing at which two lanes are taken as side by side, sharing a
/// boundary (two 3.25 m lanes); wider gaps (medians, verges) are left out.
pub const SHARED_BOUNDARY_MAX_SPACING_M: f64 = 6.5;
/// Closest spacing that counts: nearer centrelines belong to merging or overlapping lanes.
const SHARED_BOUNDARY_MIN_SPACING_M: f64 = 2.0;
const SHARED_BOUNDARY_MAX_ANGLE_RAD: f64 = 30.0 * std::f64::consts::PI / 180.0;

/// The per-map work on a scenario's lanes, done once and owned (no borrow of the lanes), so
/// it can be kept and shared (`Arc`) by everything that queries the same map: a grid over the
/// centrelines' boxes and the intersection flags. Every query takes the lanes it was built
/// from.
#[derive(Debug, Clone, Default)]
pub struct LaneIndex {
    grid: BoxGrid,
    /// Per lane: whether it lies in an intersection (given, or derived from the graph).
    intersection: Vec<bool>,
}

impl LaneIndex {
    /// The index of `lanes`: [`LaneGraph::from_lanes`]'s.
    pub fn new(lanes: &[Lane]) -> Self {
        let graph = LaneGraph::from_lanes(lanes);
        Arc::unwrap_or_clone(graph.index)
    }

    /// Lanes indexed.
    pub fn len(&self) -> usize {
        self.grid.len()
    }

    pub fn is_empty(&self) -> bool {
        self.grid.is_empty()
    }

    /// Whether lane `i` lies in an intersection (see [`LaneGraph::is_intersection`]).
    pub fn is_intersection(&self, i: usize) -> bool {
        self.intersection.get(i).copied().unwrap_or(false)
    }

    /// Lanes whose centreline box overlaps `query`, ascending, into `out`.
    pub fn lanes_in(&self, query: Aabb, out: &mut Vec<usize>) {
        self.grid.query(query, out);
    }

    /// [`LaneGraph::nearest_lane`] over `lanes`, the lanes this index was built from.
    pub fn nearest_lane(
        &self,
        lanes: &[Lane],
        p: Point2,
        heading_rad: Option<f64>,
        max_heading_error_rad: f64,
        max_distance_m: f64,
        kinds: &[LaneKind],
    ) -> Option<LaneMatch> {
        let mut candidates = Vec::new();
        self.nearest_lane_with(
            lanes,
            p,
            heading_rad,
            max_heading_error_rad,
            max_distance_m,
            kinds,
            &mut candidates,
        )
    }

    /// [`LaneIndex::nearest_lane`] with the caller's buffer for the grid's candidates, so a
    /// per-frame caller allocates nothing once the buffer has grown.
    #[allow(clippy::too_many_arguments)]
    pub fn nearest_lane_with(
        &self,
        lanes: &[Lane],
        p: Point2,
        heading_rad: Option<f64>,
        max_heading_error_rad: f64,
        max_distance_m: f64,
        kinds: &[LaneKind],
        candidates: &mut Vec<usize>,
    ) -> Option<LaneMatch> {
        debug_assert_eq!(lanes.len(), self.len(), "the index of other lanes");
        self.grid.query_near(p, max_distance_m, candidates);
        nearest_among(
            lanes,
            candidates.iter().copied(),
            p,
            heading_rad,
            max_heading_error_rad,
            max_distance_m,
            kinds,
        )
    }

    /// [`LaneIndex::nearest_lane`] by scanning every lane: the reference the index is held to.
    pub fn nearest_lane_brute_force(
        &self,
        lanes: &[Lane],
        p: Point2,
        heading_rad: Option<f64>,
        max_heading_error_rad: f64,
        max_distance_m: f64,
        kinds: &[LaneKind],
    ) -> Option<LaneMatch> {
        nearest_among(
            lanes,
            0..lanes.len(),
            p,
            heading_rad,
            max_heading_error_rad,
            max_distance_m,
            kinds,
        )
    }
}

/// A scenario's lanes with lookups by id and the [`LaneIndex`]. Building it derives the
/// intersection flags (a grid query per lane); callers build it once per scenario and keep
/// it while they query, or share its index ([`LaneGraph::with_index`]).
#[derive(Debug, Clone)]
pub struct LaneGraph<'a> {
    lanes: &'a [Lane],
    by_id: HashMap<&'a str, usize>,
    index: Arc<LaneIndex>,
}

/// The lane a pose was matched to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneMatch {
    /// Index into `scenario.lanes`.
    pub lane_index: usize,
    pub projection: Projection,
    /// Heading of the pose minus the lane's heading at the foot point, wrapped.
    pub heading_error_rad: f64,
}

impl<'a> LaneGraph<'a> {
    pub fn new(scenario: &'a Scenario) -> Self {
        Self::from_lanes(&scenario.lanes)
    }

    pub fn from_lanes(lanes: &'a [Lane]) -> Self {
        let boxes = lanes
            .iter()
            .map(|l| aabb_of(l.centerline.iter().copied()))
            .collect();
        let mut graph = Self {
            lanes,
            by_id: by_id(lanes),
            index: Arc::new(LaneIndex {
                grid: BoxGrid::new(boxes, LANE_CELL_M),
                intersection: Vec::new(),
            }),
        };
        let mut candidates = Vec::new();
        let flags = (0..lanes.len())
            .map(|i| graph.derive_intersection(i, &mut candidates))
            .collect();
        if let Some(index) = Arc::get_mut(&mut graph.index) {
            index.intersection = flags;
        }
        graph
    }

    /// The graph of `lanes` with an index built from the same lanes earlier (no derivation,
    /// one pass for the ids). `None` when the index is of a different number of lanes.
    pub fn with_index(lanes: &'a [Lane], index: Arc<LaneIndex>) -> Option<Self> {
        (index.len() == lanes.len()).then(|| Self {
            lanes,
            by_id: by_id(lanes),
            index,
        })
    }

    /// The per-map index, to keep or share.
    pub fn index(&self) -> &Arc<LaneIndex> {
        &self.index
    }

    pub fn lanes(&self) -> &'a [Lane] {
        self.lanes
    }

    /// Index of the lane with this id.
    pub fn index_of(&self, id: &str) -> Option<usize> {
        self.by_id.get(id).copied()
    }

    /// The lane with this id.
    pub fn lane(&self, id: &str) -> Option<&'a Lane> {
        self.index_of(id).map(|i| &self.lanes[i])
    }

    /// Indices of the successors of lane `i` that exist in the map.
    pub fn successors(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        self.lanes[i]
            .successors
            .iter()
            .filter_map(|id| self.index_of(id))
    }

    /// Indices of the predecessors of lane `i` that exist in the map.
    pub fn predecessors(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        self.lanes[i]
            .predecessors
            .iter()
            .filter_map(|id| self.index_of(id))
    }

    /// Indices of the left and right neighbours of lane `i` that exist in the map.
    pub fn neighbors(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        let l = &self.lanes[i];
        l.left_neighbors
            .iter()
            .chain(l.right_neighbors.iter())
            .filter_map(|id| self.index_of(id))
    }

    /// Whether lane `j` follows lane `i` directly.
    pub fn is_successor(&self, i: usize, j: usize) -> bool {
        let target = self.lanes[j].id.as_str();
        self.lanes[i].successors.iter().any(|s| s == target)
            || self.lanes[j]
                .predecessors
                .iter()
                .any(|p| p == self.lanes[i].id.as_str())
    }

    /// Whether lanes `i` and `j` are side by side (a lane change links them).
    pub fn is_neighbor(&self, i: usize, j: usize) -> bool {
        let (a, b) = (&self.lanes[i], &self.lanes[j]);
        a.left_neighbors
            .iter()
            .chain(a.right_neighbors.iter())
            .any(|n| *n == b.id)
            || b.left_neighbors
                .iter()
                .chain(b.right_neighbors.iter())
                .any(|n| *n == a.id)
    }

    /// Whether lane `i` lies in an intersection: the source's flag, or where it is null, the
    /// graph's shape (see `derive_intersection`).
    pub fn is_intersection(&self, i: usize) -> bool {
        self.index.is_intersection(i)
    }

    /// A lane without a flag is taken as an intersection connector when it leaves a fork
    /// (its predecessor has several successors) and enters a join (its successor has several
    /// predecessors), or when its centreline crosses the centreline of a lane it is not
    /// connected to: both happen in junctions and rarely elsewhere. Crossing lanes have
    /// overlapping boxes, so only the grid's candidates are tested.
    fn derive_intersection(&self, i: usize, candidates: &mut Vec<usize>) -> bool {
        if let Some(flag) = self.fork_join_flag(i) {
            return flag;
        }
        self.index.grid.query(self.index.grid.aabb(i), candidates);
        candidates.iter().any(|&j| self.crosses_unconnected(i, j))
    }

    /// [`LaneGraph::is_intersection`] by its definition, testing lane `i` against every lane:
    /// the reference the index is held to.
    pub fn derive_intersection_brute_force(&self, i: usize) -> bool {
        if let Some(flag) = self.fork_join_flag(i) {
            return flag;
        }
        (0..self.lanes.len()).any(|j| self.crosses_unconnected(i, j))
    }

    /// The source's flag, or `true` for a fork-to-join connector; `None`: decided by crossings.
    fn fork_join_flag(&self, i: usize) -> Option<bool> {
        if let Some(flag) = self.lanes[i].is_intersection {
            return Some(flag);
        }
        let from_fork = self.predecessors(i).any(|p| self.successors(p).count() > 1);
        let into_join = self.successors(i).any(|s| self.predecessors(s).count() > 1);
        (from_fork && into_join).then_some(true)
    }

    fn crosses_unconnected(&self, i: usize, j: usize) -> bool {
        let (lane, other) = (&self.lanes[i], &self.lanes[j]);
        j != i
            && other.kind == lane.kind
            && !self.is_successor(i, j)
            && !self.is_successor(j, i)
            && !self.is_neighbor(i, j)
            && polylines_cross(&lane.centerline, &other.centerline)
    }

    /// Lane `i`'s left and right boundaries: the map's own where it draws them (two points or
    /// more); else derived from the centreline, point by point, as a map-maker would draw
    /// them. Side by side lanes share a boundary, so a side's offset is half the distance to
    /// the nearest centreline of another lane of the same kind on that side, when one runs
    /// within [`SHARED_BOUNDARY_MAX_SPACING_M`] at that point, parallel or antiparallel
    /// (within 30 degrees) and not past its ends; elsewhere, and never narrower than it, the
    /// documented default [`DEFAULT_HALF_LANE_WIDTH_M`]. Centreline-only maps (nuScenes- or
    /// Lyft-style) thereby get lanes that meet their neighbours, with no strip between them
    /// left out of the drivable area, and kerb-side edges at the default.
    pub fn boundaries(&self, i: usize) -> (Vec<Point2>, Vec<Point2>) {
        let lane = &self.lanes[i];
        let given = |b: &Option<Vec<Point2>>| b.as_ref().filter(|b| b.len() >= 2).cloned();
        let (left, right) = match (given(&lane.left_boundary), given(&lane.right_boundary)) {
            (Some(l), Some(r)) => return (l, r),
            sides => sides,
        };
        let points = &lane.centerline;
        let n = points.len();
        let mut near = Vec::new();
        let mut derived_left = Vec::with_capacity(n);
        let mut derived_right = Vec::with_capacity(n);
        for k in 0..n {
            let p = points[k];
            let (a, b) = (points[k.saturating_sub(1)], points[(k + 1).min(n - 1)]);
            let h = (b[1] - a[1]).atan2(b[0] - a[0]);
            let (mut to_left, mut to_right) = (f64::INFINITY, f64::INFINITY);
            self.index
                .grid
                .query_near(p, SHARED_BOUNDARY_MAX_SPACING_M, &mut near);
            for &j in near.iter().filter(|&&j| j != i) {
                if self.lanes[j].kind != lane.kind {
                    continue;
                }
                let Some(q) = project_onto_polyline(&self.lanes[j].centerline, p) else {
                    continue;
                };
                let dh = wrap_angle(q.heading_rad - h).abs();
                let parallel = dh < SHARED_BOUNDARY_MAX_ANGLE_RAD;
                if q.overshoot_m != 0.0
                    || !(parallel || dh > std::f64::consts::PI - SHARED_BOUNDARY_MAX_ANGLE_RAD)
                    || q.distance_m < SHARED_BOUNDARY_MIN_SPACING_M
                {
                    continue;
                }
                // Lane j lies to lane i's left when p lies to j's right (same direction) or
                // to j's left (opposite direction).
                let j_on_left = (q.lateral_offset_m < 0.0) == parallel;
                let d = if j_on_left {
                    &mut to_left
                } else {
                    &mut to_right
                };
                *d = d.min(q.distance_m);
            }
            let half = |d: f64| {
                if d <= SHARED_BOUNDARY_MAX_SPACING_M {
                    (0.5 * d).max(DEFAULT_HALF_LANE_WIDTH_M)
                } else {
                    DEFAULT_HALF_LANE_WIDTH_M
                }
            };
            let (s, c) = h.sin_cos();
            let (hl, hr) = (half(to_left), half(to_right));
            derived_left.push([p[0] - s * hl, p[1] + c * hl]);
            derived_right.push([p[0] + s * hr, p[1] - c * hr]);
        }
        (left.unwrap_or(derived_left), right.unwrap_or(derived_right))
    }

    /// Projection of `p` onto lane `i`'s centreline.
    pub fn project(&self, i: usize, p: Point2) -> Option<Projection> {
        project_onto_polyline(&self.lanes.get(i)?.centerline, p)
    }

    /// The lane nearest to a pose whose direction agrees with `heading_rad` within
    /// `max_heading_error_rad`, among lanes of the given kinds (all kinds if empty), no
    /// farther than `max_distance_m`. Points past a lane's ends count by their distance to the
    /// end point, so a lane that merely points at the pose does not win.
    pub fn nearest_lane(
        &self,
        p: Point2,
        heading_rad: Option<f64>,
        max_heading_error_rad: f64,
        max_distance_m: f64,
        kinds: &[LaneKind],
    ) -> Option<LaneMatch> {
        self.index.nearest_lane(
            self.lanes,
            p,
            heading_rad,
            max_heading_error_rad,
            max_distance_m,
            kinds,
        )
    }

    /// [`LaneGraph::nearest_lane`] by scanning every lane: the reference the index is held to.
    pub fn nearest_lane_brute_force(
        &self,
        p: Point2,
        heading_rad: Option<f64>,
        max_heading_error_rad: f64,
        max_distance_m: f64,
        kinds: &[LaneKind],
    ) -> Option<LaneMatch> {
        self.index.nearest_lane_brute_force(
            self.lanes,
            p,
            heading_rad,
            max_heading_error_rad,
            max_distance_m,
            kinds,
        )
    }
}

fn by_id(lanes: &[Lane]) -> HashMap<&str, usize> {
    lanes
        .iter()
        .enumerate()
        .map(|(i, l)| (l.id.as_str(), i))
        .collect()
}

/// The nearest-lane rule over `candidates` in ascending order (ties go to the first, as over
/// all lanes in map order).
fn nearest_among(
    lanes: &[Lane],
    candidates: impl Iterator<Item = usize>,
    p: Point2,
    heading_rad: Option<f64>,
    max_heading_error_rad: f64,
    max_distance_m: f64,
    kinds: &[LaneKind],
) -> Option<LaneMatch> {
    let mut best: Option<(f64, LaneMatch)> = None;
    for i in candidates {
        let lane = &lanes[i];
        if !kinds.is_empty() && !kinds.contains(&lane.kind) {
            continue;
        }
        if !near_bbox(&lane.centerline, p, max_distance_m) {
            continue;
        }
        let Some(proj) = project_onto_polyline(&lane.centerline, p) else {
            continue;
        };
        if proj.distance_m > max_distance_m {
            continue;
        }
        let heading_error_rad = heading_rad.map_or(0.0, |h| wrap_angle(h - proj.heading_rad));
        if heading_error_rad.abs() > max_heading_error_rad {
            continue;
        }
        // A small heading term breaks ties between overlapping lanes in junctions.
        let cost = proj.distance_m + 2.0 * heading_error_rad.abs();
        if best.as_ref().is_none_or(|(c, _)| cost < *c) {
            best = Some((
                cost,
                LaneMatch {
                    lane_index: i,
                    projection: proj,
                    heading_error_rad,
                },
            ));
        }
    }
    best.map(|(_, m)| m)
}

fn near_bbox(points: &[Point2], p: Point2, margin: f64) -> bool {
    let (mut x0, mut y0, mut x1, mut y1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for q in points {
        x0 = x0.min(q[0]);
        y0 = y0.min(q[1]);
        x1 = x1.max(q[0]);
        y1 = y1.max(q[1]);
    }
    p[0] >= x0 - margin && p[0] <= x1 + margin && p[1] >= y0 - margin && p[1] <= y1 + margin
}

fn segments_cross(a: Point2, b: Point2, c: Point2, d: Point2) -> bool {
    let orient = |p: Point2, q: Point2, r: Point2| {
        (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    };
    let (o1, o2, o3, o4) = (
        orient(a, b, c),
        orient(a, b, d),
        orient(c, d, a),
        orient(c, d, b),
    );
    // Strict crossing only: lanes that touch at shared end points are connected, not crossing.
    o1 * o2 < 0.0 && o3 * o4 < 0.0
}

/// Whether two polylines cross each other (strictly, not at shared points).
pub(crate) fn polylines_cross(a: &[Point2], b: &[Point2]) -> bool {
    for s in a.windows(2) {
        for t in b.windows(2) {
            if segments_cross(s[0], s[1], t[0], t[1]) {
                return true;
            }
        }
    }
    false
}
