//! Plane geometry the simulator needs: angle wrapping, oriented boxes (collision tests through
//! parry2d), polylines with arc length and windowed projection, point-in-polygon.

use parry2d::math::{Pose, Vector};
use parry2d::query::details::intersection_test_cuboid_cuboid;
use parry2d::shape::Cuboid;
use std::f64::consts::PI;

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(angle_rad: f64) -> f64 {
    // already wrapped (most calls): `%` would return it unchanged, without the division
    if angle_rad > -PI && angle_rad <= PI {
        return angle_rad;
    }
    if !angle_rad.is_finite() {
        return angle_rad;
    }
    let mut a = angle_rad % (2.0 * PI);
    if a <= -PI {
        a += 2.0 * PI;
    } else if a > PI {
        a -= 2.0 * PI;
    }
    a
}

/// A pose in the map frame: position in metres, heading in radians.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
}

impl Pose2 {
    pub fn new(x_m: f64, y_m: f64, heading_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            heading_rad,
        }
    }

    /// The point `forward_m` ahead and `left_m` to the left of this pose.
    pub fn offset(&self, forward_m: f64, left_m: f64) -> [f64; 2] {
        let (s, c) = self.heading_rad.sin_cos();
        [
            self.x_m + c * forward_m - s * left_m,
            self.y_m + s * forward_m + c * left_m,
        ]
    }
}

/// A rectangle with a centre pose, as nuPlan's `OrientedBox`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedBox {
    pub center: Pose2,
    pub length_m: f64,
    pub width_m: f64,
}

impl OrientedBox {
    pub fn new(center: Pose2, length_m: f64, width_m: f64) -> Self {
        Self {
            center,
            length_m,
            width_m,
        }
    }

    /// Corners in nuPlan's order: front-left, rear-left, rear-right, front-right.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let hl = 0.5 * self.length_m;
        let hw = 0.5 * self.width_m;
        let (s, c) = self.center.heading_rad.sin_cos();
        let at = |f: f64, l: f64| {
            [
                self.center.x_m + c * f - s * l,
                self.center.y_m + s * f + c * l,
            ]
        };
        [at(hl, hw), at(-hl, hw), at(-hl, -hw), at(hl, -hw)]
    }

    /// Radius of the circumscribed circle, for cheap rejection before the exact test.
    pub fn radius_m(&self) -> f64 {
        // sqrt, not hypot: libm's overflow-safe hypot dominated collision checking.
        0.5 * (self.length_m * self.length_m + self.width_m * self.width_m).sqrt()
    }

    /// Whether the two boxes overlap (touching counts), by parry2d's cuboid-cuboid test.
    pub fn intersects(&self, other: &OrientedBox) -> bool {
        let dx = other.center.x_m - self.center.x_m;
        let dy = other.center.y_m - self.center.y_m;
        let reach = self.radius_m() + other.radius_m();
        if dx * dx + dy * dy > reach * reach {
            return false;
        }
        // The relative pose is formed in f64 so parry's f32 sees small numbers even far from
        // the map origin.
        let (s, c) = self.center.heading_rad.sin_cos();
        let local_x = c * dx + s * dy;
        let local_y = -s * dx + c * dy;
        let rel_heading = wrap_angle(other.center.heading_rad - self.center.heading_rad);
        let pos12 = Pose::new(
            Vector::new(local_x as f32, local_y as f32),
            rel_heading as f32,
        );
        let c1 = Cuboid::new(Vector::new(
            (0.5 * self.length_m) as f32,
            (0.5 * self.width_m) as f32,
        ));
        let c2 = Cuboid::new(Vector::new(
            (0.5 * other.length_m) as f32,
            (0.5 * other.width_m) as f32,
        ));
        intersection_test_cuboid_cuboid(&pos12, &c1, &c2)
    }

    /// Whether the segment a-b touches the box.
    pub fn intersects_segment(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let to_local = |p: [f64; 2]| {
            let (s, c) = self.center.heading_rad.sin_cos();
            let dx = p[0] - self.center.x_m;
            let dy = p[1] - self.center.y_m;
            [c * dx + s * dy, -s * dx + c * dy]
        };
        let (la, lb) = (to_local(a), to_local(b));
        let hl = 0.5 * self.length_m;
        let hw = 0.5 * self.width_m;
        // Liang-Barsky clipping of the segment against the axis-aligned local box.
        let d = [lb[0] - la[0], lb[1] - la[1]];
        let mut t0 = 0.0_f64;
        let mut t1 = 1.0_f64;
        for (p, q) in [
            (-d[0], la[0] + hl),
            (d[0], hl - la[0]),
            (-d[1], la[1] + hw),
            (d[1], hw - la[1]),
        ] {
            if p.abs() < 1e-12 {
                if q < 0.0 {
                    return false;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }
}

/// Distance from point `p` to segment a-b, and the segment parameter of the closest point.
pub fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> (f64, f64) {
    let (d2, t) = point_segment_distance2(p, a, b);
    (d2.sqrt(), t)
}

/// [`point_segment_distance`] squared, for callers that only compare distances (a root per
/// segment is what the safety stage's lane look-ups spent most of a frame on).
pub fn point_segment_distance2(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> (f64, f64) {
    let abx = b[0] - a[0];
    let aby = b[1] - a[1];
    let len2 = abx * abx + aby * aby;
    let t = if len2 <= 1e-18 {
        0.0
    } else {
        (((p[0] - a[0]) * abx + (p[1] - a[1]) * aby) / len2).clamp(0.0, 1.0)
    };
    let dx = p[0] - (a[0] + t * abx);
    let dy = p[1] - (a[1] + t * aby);
    (dx * dx + dy * dy, t)
}

/// Even-odd point-in-polygon test (the polygon is implicitly closed).
pub fn point_in_polygon(p: [f64; 2], polygon: &[[f64; 2]]) -> bool {
    let n = polygon.len();
    if n < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (pi, pj) = (polygon[i], polygon[j]);
        if (pi[1] > p[1]) != (pj[1] > p[1]) {
            let x_cross = pj[0] + (p[1] - pj[1]) / (pi[1] - pj[1]) * (pi[0] - pj[0]);
            if p[0] < x_cross {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Distance from `p` to the border of the (closed) polygon.
pub fn distance_to_polygon_border(p: [f64; 2], polygon: &[[f64; 2]]) -> f64 {
    let n = polygon.len();
    let mut best = f64::INFINITY;
    for i in 0..n {
        let a = polygon[i];
        let b = polygon[(i + 1) % n];
        best = best.min(point_segment_distance(p, a, b).0);
    }
    best
}

/// Height of the horizontal bands of an [`IndexedPolygon`].
const BAND_M: f64 = 2.0;

/// A closed polygon with its edges bucketed into horizontal bands, so containment and
/// near-border tests only look at the edges around the query point's y (lane polygons have
/// a few hundred vertices; the tests run for every footprint corner of every candidate).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IndexedPolygon {
    pub points: Vec<[f64; 2]>,
    /// min x, min y, max x, max y.
    pub aabb: [f64; 4],
    bands: Vec<Vec<u32>>,
}

impl IndexedPolygon {
    pub fn new(points: Vec<[f64; 2]>) -> Self {
        let mut aabb = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for p in &points {
            aabb[0] = aabb[0].min(p[0]);
            aabb[1] = aabb[1].min(p[1]);
            aabb[2] = aabb[2].max(p[0]);
            aabb[3] = aabb[3].max(p[1]);
        }
        let n = points.len();
        let mut bands: Vec<Vec<u32>> = Vec::new();
        if n >= 3 && aabb.iter().all(|v| v.is_finite()) {
            let count = (((aabb[3] - aabb[1]) / BAND_M).floor() as usize + 1).min(100_000);
            bands = vec![Vec::new(); count];
            for i in 0..n {
                let (a, b) = (points[i], points[(i + 1) % n]);
                let lo = (((a[1].min(b[1]) - aabb[1]) / BAND_M).floor() as usize).min(count - 1);
                let hi = (((a[1].max(b[1]) - aabb[1]) / BAND_M).floor() as usize).min(count - 1);
                for band in &mut bands[lo..=hi] {
                    band.push(i as u32);
                }
            }
        }
        Self {
            points,
            aabb,
            bands,
        }
    }

    fn band_range(&self, y_lo: f64, y_hi: f64) -> std::ops::Range<usize> {
        if self.bands.is_empty() || y_hi < self.aabb[1] || y_lo > self.aabb[3] {
            return 0..0;
        }
        let last = self.bands.len() - 1;
        let lo = (((y_lo - self.aabb[1]) / BAND_M).floor().max(0.0) as usize).min(last);
        let hi = (((y_hi - self.aabb[1]) / BAND_M).floor().max(0.0) as usize).min(last);
        lo..hi + 1
    }

    fn edge(&self, i: u32) -> ([f64; 2], [f64; 2]) {
        let i = i as usize;
        (self.points[i], self.points[(i + 1) % self.points.len()])
    }

    /// Even-odd containment, as [`point_in_polygon`].
    pub fn contains(&self, p: [f64; 2]) -> bool {
        if p[0] < self.aabb[0] || p[0] > self.aabb[2] || p[1] < self.aabb[1] || p[1] > self.aabb[3]
        {
            return false;
        }
        let mut inside = false;
        for band in self.band_range(p[1], p[1]) {
            for &e in &self.bands[band] {
                let (pj, pi) = self.edge(e);
                if (pi[1] > p[1]) != (pj[1] > p[1]) {
                    let x_cross = pj[0] + (p[1] - pj[1]) / (pi[1] - pj[1]) * (pi[0] - pj[0]);
                    if p[0] < x_cross {
                        inside = !inside;
                    }
                }
            }
        }
        inside
    }

    /// Whether `p` is within `margin_m` of the border.
    pub fn near_border(&self, p: [f64; 2], margin_m: f64) -> bool {
        for band in self.band_range(p[1] - margin_m, p[1] + margin_m) {
            for &e in &self.bands[band] {
                let (a, b) = self.edge(e);
                if p[0] < a[0].min(b[0]) - margin_m
                    || p[0] > a[0].max(b[0]) + margin_m
                    || p[1] < a[1].min(b[1]) - margin_m
                    || p[1] > a[1].max(b[1]) + margin_m
                {
                    continue;
                }
                if point_segment_distance(p, a, b).0 <= margin_m {
                    return true;
                }
            }
        }
        false
    }
}

/// A polyline with cumulative arc length, for projections and sampling by distance.
#[derive(Debug, Clone, Default)]
pub struct Polyline {
    pub points: Vec<[f64; 2]>,
    /// Arc length at each point, metres; `s_m[0] = 0`.
    pub s_m: Vec<f64>,
}

/// Projection of a point onto a [`Polyline`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolylineProjection {
    /// Arc length of the closest point, metres.
    pub s_m: f64,
    /// Signed lateral offset, positive to the left of the direction of travel, metres.
    pub lateral_m: f64,
    /// Heading of the polyline at the closest point, radians.
    pub heading_rad: f64,
}

impl Polyline {
    /// Builds a polyline, dropping consecutive duplicate points and non-finite ones.
    pub fn new(points: impl IntoIterator<Item = [f64; 2]>) -> Self {
        let mut pts: Vec<[f64; 2]> = Vec::new();
        for p in points {
            if !(p[0].is_finite() && p[1].is_finite()) {
                continue;
            }
            if let Some(last) = pts.last()
                && (last[0] - p[0]).hypot(last[1] - p[1]) < 1e-6
            {
                continue;
            }
            pts.push(p);
        }
        let mut s = Vec::with_capacity(pts.len());
        let mut acc = 0.0;
        for (i, p) in pts.iter().enumerate() {
            if i > 0 {
                acc += (p[0] - pts[i - 1][0]).hypot(p[1] - pts[i - 1][1]);
            }
            s.push(acc);
        }
        Self {
            points: pts,
            s_m: s,
        }
    }

    pub fn len_m(&self) -> f64 {
        self.s_m.last().copied().unwrap_or(0.0)
    }

    pub fn is_empty(&self) -> bool {
        self.points.len() < 2
    }

    fn segment_heading(&self, i: usize) -> f64 {
        let a = self.points[i];
        let b = self.points[i + 1];
        (b[1] - a[1]).atan2(b[0] - a[0])
    }

    /// Pose at arc length `s_m`; beyond the ends the end segments are extended straight.
    pub fn pose_at(&self, s_m: f64) -> Option<Pose2> {
        if self.is_empty() {
            return None;
        }
        let n = self.points.len();
        let i = match self.s_m.partition_point(|&v| v <= s_m) {
            0 => 0,
            k if k >= n => n - 2,
            k => k - 1,
        };
        let seg_len = (self.s_m[i + 1] - self.s_m[i]).max(1e-9);
        let t = (s_m - self.s_m[i]) / seg_len;
        let a = self.points[i];
        let b = self.points[i + 1];
        Some(Pose2::new(
            a[0] + t * (b[0] - a[0]),
            a[1] + t * (b[1] - a[1]),
            self.segment_heading(i),
        ))
    }

    /// Projection onto the whole polyline.
    pub fn project(&self, p: [f64; 2]) -> Option<PolylineProjection> {
        self.project_window(p, f64::NEG_INFINITY, f64::INFINITY)
    }

    /// Projection onto the part of the polyline with arc length in [s_min, s_max]; this keeps
    /// a projection from jumping to another leg of a folded route (U-turns, loops).
    pub fn project_window(
        &self,
        p: [f64; 2],
        s_min_m: f64,
        s_max_m: f64,
    ) -> Option<PolylineProjection> {
        if self.is_empty() {
            return None;
        }
        let mut best: Option<(f64, usize, f64)> = None;
        // Segments overlapping [s_min, s_max], found by bisection on the arc lengths.
        let first = self.s_m.partition_point(|&v| v < s_min_m).saturating_sub(1);
        let last = self
            .s_m
            .partition_point(|&v| v <= s_max_m)
            .min(self.points.len() - 1);
        for i in first..last {
            if self.s_m[i + 1] < s_min_m || self.s_m[i] > s_max_m {
                continue;
            }
            let (d, t) = point_segment_distance(p, self.points[i], self.points[i + 1]);
            if best.is_none_or(|(bd, _, _)| d < bd) {
                best = Some((d, i, t));
            }
        }
        let (_, i, t) = best?;
        let a = self.points[i];
        let b = self.points[i + 1];
        let heading = self.segment_heading(i);
        let s_m = self.s_m[i] + t * (self.s_m[i + 1] - self.s_m[i]);
        let (sn, cs) = heading.sin_cos();
        let lateral_m = -(p[0] - a[0]) * sn + (p[1] - a[1]) * cs;
        // Before the start / past the end the along-track distance is extended linearly, so
        // progress keeps counting on the straight continuation.
        let s_m = if t <= 0.0 && i == 0 {
            (p[0] - a[0]) * cs + (p[1] - a[1]) * sn
        } else if t >= 1.0 && i + 2 == self.points.len() {
            self.s_m[i + 1] + (p[0] - b[0]) * cs + (p[1] - b[1]) * sn
        } else {
            s_m
        };
        Some(PolylineProjection {
            s_m,
            lateral_m,
            heading_rad: heading,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_is_in_half_open_interval() {
        assert!((wrap_angle(PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
        assert!(wrap_angle(f64::NAN).is_nan());
        assert_eq!(wrap_angle(f64::INFINITY), f64::INFINITY);
    }

    #[test]
    fn a_wrapped_angle_comes_back_bit_for_bit() {
        // the early return gives what `%` gives inside (-pi, pi]: the angle itself
        for i in 1..=6283 {
            let a = -PI + f64::from(i) * 1e-3;
            assert_eq!((a % (2.0 * PI)).to_bits(), a.to_bits());
            assert_eq!(wrap_angle(a).to_bits(), a.to_bits());
        }
        assert_eq!(wrap_angle(PI).to_bits(), PI.to_bits());
        let below = f64::from_bits((-PI).to_bits() - 1); // the f64 just above -pi
        assert_eq!(wrap_angle(below).to_bits(), below.to_bits());
    }

    #[test]
    fn boxes_overlap_only_when_they_touch() {
        let a = OrientedBox::new(Pose2::new(0.0, 0.0, 0.0), 4.0, 2.0);
        let b = OrientedBox::new(Pose2::new(3.9, 0.0, 0.0), 4.0, 2.0);
        let c = OrientedBox::new(Pose2::new(4.2, 0.0, 0.0), 4.0, 2.0);
        // Rotated by 45 degrees: its corner reaches 2.12 m, so at 3.1 m it overlaps a's 2 m face.
        let d = OrientedBox::new(Pose2::new(3.1, 0.0, PI / 4.0), 2.0, 2.0);
        let e = OrientedBox::new(Pose2::new(3.5, 0.0, PI / 4.0), 2.0, 2.0);
        assert!(a.intersects(&b));
        assert!(!a.intersects(&c));
        assert!(a.intersects(&d));
        assert!(!a.intersects(&e));
        // Far from the origin the f64 relative pose keeps precision.
        let f = OrientedBox::new(Pose2::new(1.0e6, 2.0e6, 1.0), 4.0, 2.0);
        let g = OrientedBox::new(Pose2::new(1.0e6 + 0.01, 2.0e6, 1.0), 4.0, 2.0);
        assert!(f.intersects(&g));
    }

    #[test]
    fn segment_box_test() {
        let a = OrientedBox::new(Pose2::new(0.0, 0.0, 0.0), 4.0, 2.0);
        assert!(a.intersects_segment([2.5, -3.0], [1.5, 3.0]));
        assert!(!a.intersects_segment([2.5, -3.0], [2.5, 3.0]));
    }

    #[test]
    fn polyline_projection_and_pose() {
        let pl = Polyline::new([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]);
        assert!((pl.len_m() - 20.0).abs() < 1e-12);
        let pr = pl.project([5.0, 1.0]).expect("projection");
        assert!((pr.s_m - 5.0).abs() < 1e-12 && (pr.lateral_m - 1.0).abs() < 1e-12);
        let pr = pl.project([11.0, 5.0]).expect("projection");
        assert!((pr.s_m - 15.0).abs() < 1e-12 && (pr.lateral_m + 1.0).abs() < 1e-12);
        let pose = pl.pose_at(12.0).expect("pose");
        assert!((pose.x_m - 10.0).abs() < 1e-12 && (pose.y_m - 2.0).abs() < 1e-12);
        assert!((pose.heading_rad - PI / 2.0).abs() < 1e-12);
        // Past the end: extended straight.
        let pose = pl.pose_at(25.0).expect("pose");
        assert!((pose.y_m - 15.0).abs() < 1e-12);
        let pr = pl.project([10.0, 14.0]).expect("projection");
        assert!((pr.s_m - 24.0).abs() < 1e-12);
    }

    #[test]
    fn indexed_polygon_agrees_with_the_plain_tests() {
        // A long, bent lane-like polygon with many vertices.
        let mut pts: Vec<[f64; 2]> = (0..=40)
            .map(|i| [i as f64, 0.1 * (i as f64).powi(2) / 4.0])
            .collect();
        pts.extend(
            (0..=40)
                .rev()
                .map(|i| [i as f64, 0.1 * (i as f64).powi(2) / 4.0 + 3.5]),
        );
        let indexed = IndexedPolygon::new(pts.clone());
        for xi in -2..44 {
            for yi in -4..50 {
                let p = [xi as f64 + 0.37, yi as f64 * 1.13 + 0.21];
                assert_eq!(indexed.contains(p), point_in_polygon(p, &pts), "{p:?}");
                let near = distance_to_polygon_border(p, &pts) <= 0.3;
                assert_eq!(indexed.near_border(p, 0.3), near, "{p:?}");
            }
        }
    }

    #[test]
    fn polygon_membership_and_distance() {
        let sq = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        assert!(point_in_polygon([1.0, 1.0], &sq));
        assert!(!point_in_polygon([3.0, 1.0], &sq));
        assert!((distance_to_polygon_border([3.0, 1.0], &sq) - 1.0).abs() < 1e-12);
    }
}
