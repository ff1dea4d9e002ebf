//! Building a lane map: lanes with boundaries from a width, connectivity, roads of several
//! lanes with their edges.

use crate::geom;
use scenario::{Lane, LaneKind, Point2};
use std::collections::HashMap;

/// Lanes, edges and crosswalks of a map under construction.
#[derive(Debug, Clone, Default)]
pub struct MapBuilder {
    pub lanes: Vec<Lane>,
    index: HashMap<String, usize>,
    widths: HashMap<String, f64>,
    pub road_edges: Vec<Vec<Point2>>,
    /// Closed road-surface polygons (scenario `drivable_areas`).
    pub drivable_areas: Vec<Vec<Point2>>,
    pub crosswalks: Vec<Vec<Point2>>,
}

/// Longest stretch of road one drivable-area polygon covers, metres (the simulator indexes
/// areas on a grid by their bounding boxes; short pieces keep those boxes tight on curves).
const AREA_PIECE_M: f64 = 25.0;

/// The road surface between two edges offset from the same line (equal point counts), as
/// closed polygons of at most [`AREA_PIECE_M`] each.
pub fn surface_between(right: &[Point2], left: &[Point2]) -> Vec<Vec<Point2>> {
    let n = right.len().min(left.len());
    let mut out = Vec::new();
    let mut i0 = 0;
    while i0 + 1 < n {
        let mut i1 = i0 + 1;
        let mut len = 0.0;
        while i1 + 1 < n && len < AREA_PIECE_M {
            len += geom::dist(right[i1], right[i1 + 1]).max(geom::dist(left[i1], left[i1 + 1]));
            i1 += 1;
        }
        let mut poly: Vec<Point2> = right[i0..=i1].to_vec();
        poly.extend(left[i0..=i1].iter().rev());
        poly.push(right[i0]);
        out.push(poly);
        i0 = i1;
    }
    out
}

/// The lane ids of one road: `forward` along the reference line, `backward` against it;
/// index 0 is the lane next to the reference line (the innermost), the last the kerb lane.
#[derive(Debug, Clone, Default)]
pub struct Road {
    pub forward: Vec<String>,
    pub backward: Vec<String>,
}

/// Flags of a lane.
#[derive(Debug, Clone, Copy, Default)]
pub struct LaneFlags {
    pub intersection: bool,
    pub roundabout: bool,
}

impl MapBuilder {
    pub fn add_lane(
        &mut self,
        id: &str,
        centerline: Vec<Point2>,
        width_m: f64,
        speed_limit_mps: f64,
        flags: LaneFlags,
    ) {
        self.add_lane_asym(
            id,
            centerline,
            0.5 * width_m,
            0.5 * width_m,
            speed_limit_mps,
            flags,
        );
    }

    /// A lane whose boundaries lie `left_m` and `right_m` from the centreline: turning
    /// connectors are paved wider on the inside of the turn, where a car's swept path (and a
    /// tracker's corner cutting) goes.
    pub fn add_lane_asym(
        &mut self,
        id: &str,
        centerline: Vec<Point2>,
        left_m: f64,
        right_m: f64,
        speed_limit_mps: f64,
        flags: LaneFlags,
    ) {
        let width_m = left_m + right_m;
        let left = geom::offset(&centerline, left_m);
        let right = geom::offset(&centerline, -right_m);
        self.index.insert(id.to_string(), self.lanes.len());
        self.widths.insert(id.to_string(), width_m);
        self.lanes.push(Lane {
            id: id.to_string(),
            kind: LaneKind::Vehicle,
            centerline,
            left_boundary: Some(left),
            right_boundary: Some(right),
            successors: Vec::new(),
            predecessors: Vec::new(),
            left_neighbors: Vec::new(),
            right_neighbors: Vec::new(),
            speed_limit_mps: Some(speed_limit_mps),
            is_intersection: Some(flags.intersection),
            is_roundabout: Some(flags.roundabout),
        });
    }

    fn lane_mut(&mut self, id: &str) -> Option<&mut Lane> {
        let i = *self.index.get(id)?;
        self.lanes.get_mut(i)
    }

    pub fn lane(&self, id: &str) -> Option<&Lane> {
        self.index.get(id).and_then(|&i| self.lanes.get(i))
    }

    pub fn width(&self, id: &str) -> f64 {
        self.widths.get(id).copied().unwrap_or(3.5)
    }

    pub fn centerline(&self, id: &str) -> &[Point2] {
        self.lane(id).map_or(&[], |l| l.centerline.as_slice())
    }

    pub fn limit(&self, id: &str) -> f64 {
        self.lane(id)
            .and_then(|l| l.speed_limit_mps)
            .unwrap_or(13.9)
    }

    /// Road edges along both sides of one lane (ramps, which no road covers).
    pub fn add_lane_edges(&mut self, id: &str, shoulder_m: f64) {
        let c = self.centerline(id).to_vec();
        let half = 0.5 * self.width(id) + shoulder_m;
        let (left, right) = (geom::offset(&c, half), geom::offset(&c, -half));
        self.drivable_areas.extend(surface_between(&right, &left));
        self.road_edges.push(left);
        self.road_edges.push(right);
    }

    /// Changes the kind of a lane (lanes are added as vehicle lanes).
    pub fn set_kind(&mut self, id: &str, kind: LaneKind) {
        if let Some(l) = self.lane_mut(id) {
            l.kind = kind;
        }
    }

    /// `to` follows `from`.
    pub fn link(&mut self, from: &str, to: &str) {
        if let Some(l) = self.lane_mut(from)
            && !l.successors.iter().any(|s| s == to)
        {
            l.successors.push(to.to_string());
        }
        if let Some(l) = self.lane_mut(to)
            && !l.predecessors.iter().any(|s| s == from)
        {
            l.predecessors.push(from.to_string());
        }
    }

    /// `left` lies left of `right`, same direction.
    pub fn side_by_side(&mut self, left: &str, right: &str) {
        if let Some(l) = self.lane_mut(right) {
            l.left_neighbors.push(left.to_string());
        }
        if let Some(l) = self.lane_mut(left) {
            l.right_neighbors.push(right.to_string());
        }
    }

    /// Path pieces (centreline, limit) along lane ids.
    pub fn pieces(&self, ids: &[String]) -> Vec<(Vec<Point2>, f64)> {
        ids.iter()
            .map(|id| (self.centerline(id).to_vec(), self.limit(id)))
            .collect()
    }

    /// A road along `reference` with `n_forward` lanes to its right and `n_backward` to its
    /// left (right-hand traffic), and its two edges `shoulder_m` beyond the kerb lanes.
    /// `inner_offset_m` is the gap between the reference line and the innermost lanes' edges
    /// (a median).
    #[allow(clippy::too_many_arguments)]
    pub fn add_road(
        &mut self,
        name: &str,
        reference: &[Point2],
        n_forward: usize,
        n_backward: usize,
        width_m: f64,
        inner_offset_m: f64,
        speed_limit_mps: f64,
        shoulder_m: f64,
    ) -> Road {
        let mut road = Road::default();
        let reversed: Vec<Point2> = reference.iter().rev().copied().collect();
        for i in 0..n_forward {
            let id = format!("{name}_f{i}");
            let c = geom::offset(reference, -(inner_offset_m + (i as f64 + 0.5) * width_m));
            self.add_lane(&id, c, width_m, speed_limit_mps, LaneFlags::default());
            road.forward.push(id);
        }
        for i in 0..n_backward {
            let id = format!("{name}_b{i}");
            let c = geom::offset(&reversed, -(inner_offset_m + (i as f64 + 0.5) * width_m));
            self.add_lane(&id, c, width_m, speed_limit_mps, LaneFlags::default());
            road.backward.push(id);
        }
        for lanes in [&road.forward, &road.backward] {
            for w in lanes.windows(2) {
                self.side_by_side(&w[0], &w[1]);
            }
        }
        let right_edge = geom::offset(
            reference,
            -(inner_offset_m + n_forward as f64 * width_m + shoulder_m),
        );
        let left_edge = if n_backward > 0 {
            geom::offset(
                reference,
                inner_offset_m + n_backward as f64 * width_m + shoulder_m,
            )
        } else {
            geom::offset(reference, 0.3)
        };
        self.drivable_areas
            .extend(surface_between(&right_edge, &left_edge));
        self.road_edges.push(right_edge);
        self.road_edges.push(left_edge);
        road
    }
}
