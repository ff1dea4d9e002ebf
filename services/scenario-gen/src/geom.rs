//! Geometry for building maps and paths: polylines, offsets, arcs, Bezier connectors,
//! smoothing, and oriented-box overlap.

use scenario::Point2;
use std::f64::consts::PI;

pub fn dist(a: Point2, b: Point2) -> f64 {
    (b[0] - a[0]).hypot(b[1] - a[1])
}

pub fn add(a: Point2, b: Point2) -> Point2 {
    [a[0] + b[0], a[1] + b[1]]
}

pub fn dir(h: f64) -> Point2 {
    [h.cos(), h.sin()]
}

pub fn scale(a: Point2, k: f64) -> Point2 {
    [a[0] * k, a[1] * k]
}

/// Left normal of heading `h`.
pub fn left(h: f64) -> Point2 {
    [-h.sin(), h.cos()]
}

/// A straight line from `a` to `b` with points every `step_m` or closer.
pub fn line(a: Point2, b: Point2, step_m: f64) -> Vec<Point2> {
    let n = ((dist(a, b) / step_m).ceil() as usize).max(1);
    (0..=n)
        .map(|i| {
            let f = i as f64 / n as f64;
            [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
        })
        .collect()
}

/// A circular arc around `c` of radius `r` from angle `a0` to `a1` (counter-clockwise when
/// `a1 > a0`), points about every `step_m`.
pub fn arc(c: Point2, r: f64, a0: f64, a1: f64, step_m: f64) -> Vec<Point2> {
    let n = (((a1 - a0).abs() * r / step_m).ceil() as usize).max(2);
    (0..=n)
        .map(|i| {
            let a = a0 + (a1 - a0) * i as f64 / n as f64;
            [c[0] + r * a.cos(), c[1] + r * a.sin()]
        })
        .collect()
}

/// A cubic Bezier from pose (p0, h0) to pose (p1, h1): the usual shape of a junction
/// connector, tangent to both lanes it joins.
pub fn bezier(p0: Point2, h0: f64, p1: Point2, h1: f64, step_m: f64) -> Vec<Point2> {
    let d = dist(p0, p1);
    let k = 0.42 * d;
    let c0 = add(p0, scale(dir(h0), k));
    let c1 = add(p1, scale(dir(h1), -k));
    let n = ((d * 1.3 / step_m).ceil() as usize).max(4);
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            let u = 1.0 - t;
            let b = [u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t];
            [
                b[0] * p0[0] + b[1] * c0[0] + b[2] * c1[0] + b[3] * p1[0],
                b[0] * p0[1] + b[1] * c0[1] + b[2] * c1[1] + b[3] * p1[1],
            ]
        })
        .collect()
}

/// Headings of the segments, one per point (the last repeats).
pub fn headings(points: &[Point2]) -> Vec<f64> {
    let mut h: Vec<f64> = points
        .windows(2)
        .map(|w| (w[1][1] - w[0][1]).atan2(w[1][0] - w[0][0]))
        .collect();
    if let Some(&last) = h.last() {
        h.push(last);
    }
    h
}

/// The polyline moved sideways by `offset_m` (positive to the left).
pub fn offset(points: &[Point2], offset_m: f64) -> Vec<Point2> {
    if points.len() < 2 {
        return points.to_vec();
    }
    let h = headings(points);
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            // The bisector of the two segments meeting at p keeps corners parallel.
            let hh = if i == 0 || i + 1 == points.len() {
                h[i.min(h.len() - 1)]
            } else {
                let d = scenario::wrap_angle(h[i] - h[i - 1]);
                h[i - 1] + 0.5 * d
            };
            add(*p, scale(left(hh), offset_m))
        })
        .collect()
}

/// Concatenates polylines, dropping repeated joint points.
pub fn concat(parts: &[&[Point2]]) -> Vec<Point2> {
    let mut out: Vec<Point2> = Vec::new();
    for part in parts {
        for p in part.iter() {
            if out.last().is_none_or(|q| dist(*q, *p) > 1e-3) {
                out.push(*p);
            }
        }
    }
    out
}

/// Resamples a polyline at a constant spacing (the last point kept).
pub fn resample(points: &[Point2], step_m: f64) -> Vec<Point2> {
    let total = scenario::polyline_length_m(points);
    if points.len() < 2 || total < 1e-6 {
        return points.to_vec();
    }
    let n = ((total / step_m).ceil() as usize).max(1);
    (0..=n)
        .filter_map(|i| {
            scenario::polyline_point_at(points, total * i as f64 / n as f64).map(|(p, _)| p)
        })
        .collect()
}

/// Moving-average smoothing with fixed end points: turns curvature jumps (line into arc)
/// into ramps, so yaw acceleration stays comfortable.
pub fn smooth(points: &[Point2], half_window: usize, passes: usize) -> Vec<Point2> {
    let mut cur = points.to_vec();
    let n = cur.len();
    if n < 3 || half_window == 0 {
        return cur;
    }
    for _ in 0..passes {
        let mut next = cur.clone();
        for (i, out) in next.iter_mut().enumerate().take(n - 1).skip(1) {
            let w = half_window.min(i).min(n - 1 - i);
            let (mut sx, mut sy) = (0.0, 0.0);
            for p in &cur[i - w..=i + w] {
                sx += p[0];
                sy += p[1];
            }
            let k = (2 * w + 1) as f64;
            *out = [sx / k, sy / k];
        }
        cur = next;
    }
    cur
}

/// An oriented box (centre, heading, length, width): `kinematics`'s, whose overlap test is
/// parry2d's (the one box test of the tree).
pub fn oriented_box(c: Point2, h: f64, length_m: f64, width_m: f64) -> kinematics::OrientedBox {
    kinematics::OrientedBox::new(kinematics::Pose2::new(c[0], c[1], h), length_m, width_m)
}

/// Rotation by `angle` about the origin.
pub fn rotate(p: Point2, angle: f64) -> Point2 {
    let (s, c) = angle.sin_cos();
    [c * p[0] - s * p[1], s * p[0] + c * p[1]]
}

pub const TAU: f64 = 2.0 * PI;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlap_and_separation() {
        let a = oriented_box([0.0, 0.0], 0.0, 4.0, 2.0);
        let b = oriented_box([3.9, 0.0], 0.3, 4.0, 2.0);
        let c = oriented_box([0.0, 2.5], 0.0, 4.0, 2.0);
        assert!(a.intersects(&b));
        assert!(!a.intersects(&c));
    }

    #[test]
    fn offset_of_a_line_is_parallel() {
        let l = line([0.0, 0.0], [10.0, 0.0], 1.0);
        let o = offset(&l, -2.0);
        assert!(o.iter().all(|p| (p[1] + 2.0).abs() < 1e-9));
    }

    #[test]
    fn bezier_ends_on_its_poses() {
        let b = bezier([0.0, 0.0], 0.0, [10.0, 10.0], PI / 2.0, 0.5);
        assert_eq!(b.first(), Some(&[0.0, 0.0]));
        let last = b.last().copied().unwrap_or([0.0, 0.0]);
        assert!(dist(last, [10.0, 10.0]) < 1e-9);
    }
}
