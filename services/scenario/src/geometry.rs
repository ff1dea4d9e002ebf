//! Polyline geometry used by the map queries, the route derivation and the labeller.

use crate::types::Point2;

/// Wraps an angle to (-pi, pi]: the one definition, kinematics's.
pub use kinematics::wrap_angle;

/// Length of a polyline, metres.
pub fn polyline_length_m(points: &[Point2]) -> f64 {
    points.windows(2).map(|w| dist(w[0], w[1])).sum()
}

pub(crate) fn dist(a: Point2, b: Point2) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

/// Where a point falls on a polyline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Arc length from the polyline's start to the foot point, metres (clamped to the ends).
    pub arc_length_m: f64,
    /// Signed distance from the polyline, metres, positive to the left of the driving
    /// direction.
    pub lateral_offset_m: f64,
    /// Unsigned distance from the point to the foot point, metres. Past the ends this is
    /// larger than `|lateral_offset_m|`.
    pub distance_m: f64,
    /// Heading of the polyline at the foot point, radians.
    pub heading_rad: f64,
    /// Index of the segment holding the foot point.
    pub segment_index: usize,
    /// Distance beyond the start (negative) or end (positive) of the polyline along the end
    /// segment's direction, metres; 0 inside.
    pub overshoot_m: f64,
}

/// Projects `p` onto the polyline. `None` for polylines with fewer than two points.
pub fn project_onto_polyline(points: &[Point2], p: Point2) -> Option<Projection> {
    if points.len() < 2 {
        return None;
    }
    let mut best: Option<Projection> = None;
    let mut s_start = 0.0;
    let last = points.len() - 2;
    for (i, w) in points.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let d = [b[0] - a[0], b[1] - a[1]];
        let seg_len = d[0].hypot(d[1]);
        if seg_len < 1e-9 {
            continue;
        }
        let u = [d[0] / seg_len, d[1] / seg_len];
        let rel = [p[0] - a[0], p[1] - a[1]];
        let along = rel[0] * u[0] + rel[1] * u[1];
        let lateral = u[0] * rel[1] - u[1] * rel[0];
        // Only the first and last segments extend past their ends, so the overshoot is reported.
        let lo = if i == 0 { f64::NEG_INFINITY } else { 0.0 };
        let hi = if i == last { f64::INFINITY } else { seg_len };
        let along_c = along.clamp(lo, hi);
        let foot_along = along.clamp(0.0, seg_len);
        let dx = along - foot_along;
        let dist_to_foot = dx.hypot(lateral);
        let overshoot = if along_c < 0.0 {
            along_c
        } else if along_c > seg_len {
            along_c - seg_len
        } else {
            0.0
        };
        let candidate = Projection {
            arc_length_m: s_start + foot_along,
            lateral_offset_m: lateral,
            distance_m: dist_to_foot,
            heading_rad: d[1].atan2(d[0]),
            segment_index: i,
            overshoot_m: overshoot,
        };
        if best.is_none_or(|b| candidate.distance_m < b.distance_m) {
            best = Some(candidate);
        }
        s_start += seg_len;
    }
    best
}

/// Point and heading at arc length `s_m` along the polyline (clamped to its ends).
pub fn polyline_point_at(points: &[Point2], s_m: f64) -> Option<(Point2, f64)> {
    if points.len() < 2 {
        return points.first().map(|p| (*p, 0.0));
    }
    let mut s = s_m.max(0.0);
    let mut last = None;
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let seg = dist(a, b);
        if seg < 1e-9 {
            continue;
        }
        let h = (b[1] - a[1]).atan2(b[0] - a[0]);
        if s <= seg {
            let f = s / seg;
            return Some(([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])], h));
        }
        s -= seg;
        last = Some((b, h));
    }
    last.or_else(|| points.last().map(|p| (*p, 0.0)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn projection_on_l_shape() {
        let line = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        let p = project_onto_polyline(&line, [5.0, 1.0]).expect("projects");
        assert!((p.arc_length_m - 5.0).abs() < 1e-9);
        assert!((p.lateral_offset_m - 1.0).abs() < 1e-9);
        let q = project_onto_polyline(&line, [11.0, 5.0]).expect("projects");
        assert!((q.arc_length_m - 15.0).abs() < 1e-9);
        // Right of the upward segment.
        assert!((q.lateral_offset_m + 1.0).abs() < 1e-9);
        assert!((q.heading_rad - PI / 2.0).abs() < 1e-9);
        let before = project_onto_polyline(&line, [-2.0, 0.5]).expect("projects");
        assert!((before.overshoot_m + 2.0).abs() < 1e-9);
        assert!(before.distance_m > 2.0);
    }

    #[test]
    fn point_at_arc_length() {
        let line = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]];
        let (p, h) = polyline_point_at(&line, 12.0).expect("point");
        assert!((p[0] - 10.0).abs() < 1e-9 && (p[1] - 2.0).abs() < 1e-9);
        assert!((h - PI / 2.0).abs() < 1e-9);
        let (end, _) = polyline_point_at(&line, 100.0).expect("point");
        assert_eq!(end, [10.0, 10.0]);
    }
}
