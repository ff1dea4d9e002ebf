//! The route reference line of `FeatureTensors`: the centreline the ego is meant to follow,
//! chained lane by lane from the ego's projection and resampled by arc length.
//!
//! The frame carries lanes without connectivity, so successors are found geometrically: a lane
//! whose first point lies within [`JOIN_DISTANCE_M`] of the chain's end and whose start runs
//! within [`JOIN_ANGLE_RAD`] of the chain's direction there. Route lanes are preferred at every
//! step; when the route ends (or the ego is off it) any drivable lane continues the line, and
//! past the last lane the line goes on straight. Where no lane runs near the ego and its
//! heading, the line is straight ahead along the ego's heading.
//!
//! Lane changes: where the frame gives the route's order (`FrameLane::route_index`) and the
//! route goes on in the lane beside the ego's (lane `k` and lane `k + 1` side by side at the
//! ego), the line is a blend of the two lanes' lines, moving from the first to the second with a
//! smoothstep over the configured length. The blend is picked up where the ego is: its place
//! between the two lanes gives the smoothstep's phase, so the line runs through the ego and is
//! the same curve from one frame to the next while the ego follows it. Once the ego is on the
//! second lane the line is that lane's.
//!
//! Allocation-free after construction: one [`ReferenceBuilder`] per tensorizer.

use crate::polyline::P2;
use ipc_types::{
    FRAME_LANES, FeatureTensors, LANE_POINTS, N_R, PerceptionFrame, REF_ORIGIN_INDEX,
    REF_SPACING_M, lane_kind,
};
use nalgebra::{Isometry2, Point2};

/// A lane starts the line only if its centreline passes this close to the ego.
pub const START_MAX_DISTANCE_M: f64 = 8.0;
/// ... and runs within this angle of the ego's heading there.
pub const START_MAX_ANGLE_RAD: f64 = std::f64::consts::FRAC_PI_3;
/// Weight of the heading difference against the distance when choosing the start lane (m/rad).
const START_ANGLE_WEIGHT_M_PER_RAD: f64 = 4.0;
/// A successor's first point lies this close to the chain's end.
pub const JOIN_DISTANCE_M: f64 = 1.5;
/// A successor starts within this angle of the chain's direction at its end.
pub const JOIN_ANGLE_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// Lanes chained at most (a guard against maps whose lanes form tiny loops).
const MAX_LANES: usize = 64;
/// A lane is beside the ego's where the ego's foot on it lies this far to the side or less ...
pub const BESIDE_MAX_M: f64 = 7.0;
/// ... and at least this far from the foot on the ego's lane (closer: the same road).
pub const BESIDE_MIN_M: f64 = 1.5;
/// ... and no farther ahead or behind than this (a lane that starts ahead is a successor).
const BESIDE_MAX_ALONG_M: f64 = 1.0;
/// The two lanes run within this angle of each other at the ego.
const BESIDE_MAX_ANGLE_RAD: f64 = 0.35;

/// 3u^2 - 2u^3 on [0, 1].
fn smoothstep(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    u * u * (3.0 - 2.0 * u)
}

/// The u in [0, 1] with smoothstep(u) = w (bisection: smoothstep is increasing there).
fn smoothstep_inverse(w: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if smoothstep(mid) < w {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Length of the line ahead of the ego's projection that the contract asks for.
fn needed_ahead_m() -> f64 {
    (N_R - 1 - REF_ORIGIN_INDEX) as f64 * REF_SPACING_M
}

fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}

fn norm(a: P2) -> f64 {
    a[0].hypot(a[1])
}

fn unit(a: P2) -> Option<P2> {
    let n = norm(a);
    (n > 1e-9).then(|| [a[0] / n, a[1] / n])
}

/// Angle between two unit vectors, [0, pi].
fn angle_between(a: P2, b: P2) -> f64 {
    (a[0] * b[1] - a[1] * b[0])
        .atan2(a[0] * b[0] + a[1] * b[1])
        .abs()
}

fn drivable(kind: u8) -> bool {
    kind != lane_kind::BIKE
}

/// Writes `out`'s line from `line` (points by the parameter of its lanes, their own spacing a
/// little longer where it crosses between them) at `REF_SPACING_M` of its own arc length from
/// its `REF_ORIGIN_INDEX` point, as the contract asks; straight on past its ends.
fn resample_by_arc_length(line: &[[f64; 4]; N_R], mask: &[u8; N_R], out: &mut FeatureTensors) {
    let mut cum = [0.0f64; N_R];
    for r in REF_ORIGIN_INDEX + 1..N_R {
        cum[r] = cum[r - 1]
            + norm(sub(
                [line[r][0], line[r][1]],
                [line[r - 1][0], line[r - 1][1]],
            ));
    }
    for r in (0..REF_ORIGIN_INDEX).rev() {
        cum[r] = cum[r + 1]
            - norm(sub(
                [line[r + 1][0], line[r + 1][1]],
                [line[r][0], line[r][1]],
            ));
    }
    let mut j = 0usize;
    for r in 0..N_R {
        let s = (r as f64 - REF_ORIGIN_INDEX as f64) * REF_SPACING_M;
        while j + 2 < N_R && cum[j + 1] < s {
            j += 1;
        }
        let len = cum[j + 1] - cum[j];
        // below the first point or past the last: u outside [0, 1], straight on
        let u = if len > 0.0 { (s - cum[j]) / len } else { 0.0 };
        let (a, b) = (line[j], line[j + 1]);
        let (p, d, m) = if u > 1.0 {
            let e = s - cum[j + 1];
            (
                [b[0] + e * b[2], b[1] + e * b[3]],
                [b[2], b[3]],
                mask[j + 1],
            )
        } else if u < 0.0 {
            let e = s - cum[j];
            ([a[0] + e * a[2], a[1] + e * a[3]], [a[2], a[3]], mask[j])
        } else {
            let d =
                unit([a[2] + u * (b[2] - a[2]), a[3] + u * (b[3] - a[3])]).unwrap_or([b[2], b[3]]);
            let m = if u < 0.5 { mask[j] } else { mask[j + 1] };
            ([a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])], d, m)
        };
        out.reference_line[r] = [p[0] as f32, p[1] as f32, d[0] as f32, d[1] as f32];
        out.reference_mask[r] = m;
    }
}

/// What the builder found; tests and tools read it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReferenceStats {
    /// Lanes chained (0: no lane near the ego, the line is straight ahead).
    pub lanes: u32,
    /// Of them, lanes on the route.
    pub route_lanes: u32,
    /// Length of the chained centreline ahead of the ego's projection, metres.
    pub length_m: f64,
    /// Distance from the ego to the line at its projection, metres.
    pub start_distance_m: f64,
}

/// Builds [`FeatureTensors::reference_line`]; holds the buffers.
pub struct ReferenceBuilder {
    /// every lane's centreline in the ego frame, flat, with `spans[i] = (start, len)`
    points: Vec<P2>,
    spans: Vec<(usize, usize)>,
    used: Vec<bool>,
    chain: Vec<P2>,
    cum: Vec<f64>,
}

impl Default for ReferenceBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl ReferenceBuilder {
    pub fn new() -> Self {
        Self {
            points: Vec::with_capacity(FRAME_LANES * LANE_POINTS),
            spans: Vec::with_capacity(FRAME_LANES),
            used: Vec::with_capacity(FRAME_LANES),
            chain: Vec::with_capacity(MAX_LANES * LANE_POINTS + 1),
            cum: Vec::with_capacity(MAX_LANES * LANE_POINTS + 1),
        }
    }

    fn lane(&self, i: usize) -> &[P2] {
        let (s, n) = self.spans[i];
        &self.points[s..s + n]
    }

    /// Writes `out.reference_line` and `out.reference_mask` from the frame's lanes; a lane
    /// change is blended in over `lane_change_m` metres (0: never).
    pub fn build(
        &mut self,
        frame: &PerceptionFrame,
        ego_from_map: &Isometry2<f64>,
        lane_change_m: f64,
        out: &mut FeatureTensors,
    ) -> ReferenceStats {
        let lanes = &frame.lanes[..(frame.lane_count as usize).min(FRAME_LANES)];
        self.points.clear();
        self.spans.clear();
        self.used.clear();
        for lane in lanes {
            let start = self.points.len();
            let n = (lane.centerline.count as usize).min(LANE_POINTS);
            for p in &lane.centerline.points[..n] {
                let q = ego_from_map * Point2::new(f64::from(p[0]), f64::from(p[1]));
                self.points.push([q.x, q.y]);
            }
            self.spans.push((start, n));
            self.used.push(false);
        }

        // the start: route lanes first, then any drivable lane
        let mut start = None;
        for route_only in [true, false] {
            start = self.find_start(lanes, route_only);
            if start.is_some() {
                break;
            }
        }
        let Some((lane_i, seg, foot, dist)) = start else {
            out.set_straight_reference();
            return ReferenceStats::default();
        };
        let mut stats = ReferenceStats {
            lanes: 0,
            route_lanes: 0,
            length_m: 0.0,
            start_distance_m: dist,
        };
        let change = if lane_change_m > 0.0 {
            self.find_lane_change(lanes, (lane_i, seg, foot))
        } else {
            None
        };
        let Some((from, to, w0)) = change else {
            self.chain_from(lanes, (lane_i, seg, foot), &mut stats);
            self.resample(out);
            return stats;
        };
        // both lanes' lines, then the blend
        self.chain_from(lanes, from, &mut stats);
        self.resample(out);
        let first = out.reference_line;
        let first_mask = out.reference_mask;
        let mut second_stats = stats;
        self.chain_from(lanes, to, &mut second_stats);
        self.resample(out);
        stats.length_m = stats.length_m.min(second_stats.length_m);
        let u0 = smoothstep_inverse(w0);
        let mut blend = [[0.0f64; 4]; N_R];
        let mut mask = [0u8; N_R];
        for r in 0..N_R {
            let s = (r as f64 - REF_ORIGIN_INDEX as f64) * REF_SPACING_M;
            let u = u0 + s / lane_change_m;
            let w = smoothstep(u);
            // d w / d s, for the direction across
            let dw = if (0.0..=1.0).contains(&u) {
                6.0 * u * (1.0 - u) / lane_change_m
            } else {
                0.0
            };
            let (a, b) = (first[r], out.reference_line[r]);
            let p = [
                (1.0 - w) * f64::from(a[0]) + w * f64::from(b[0]),
                (1.0 - w) * f64::from(a[1]) + w * f64::from(b[1]),
            ];
            let d = [
                (1.0 - w) * f64::from(a[2]) + w * f64::from(b[2]) + dw * f64::from(b[0] - a[0]),
                (1.0 - w) * f64::from(a[3]) + w * f64::from(b[3]) + dw * f64::from(b[1] - a[1]),
            ];
            let d = unit(d).unwrap_or([f64::from(b[2]), f64::from(b[3])]);
            blend[r] = [p[0], p[1], d[0], d[1]];
            mask[r] = if w <= 0.0 {
                first_mask[r]
            } else if w >= 1.0 {
                out.reference_mask[r]
            } else {
                first_mask[r] & out.reference_mask[r]
            };
        }
        resample_by_arc_length(&blend, &mask, out);
        let o = out.reference_line[REF_ORIGIN_INDEX];
        stats.start_distance_m = f64::from(o[0]).hypot(f64::from(o[1]));
        stats
    }

    /// Chains lanes from `(lane, segment, foot point)` into `self.chain` until the contract's
    /// length ahead is covered; counts them into `stats`.
    fn chain_from(
        &mut self,
        lanes: &[ipc_types::FrameLane],
        (lane_i, seg, foot): (usize, usize, P2),
        stats: &mut ReferenceStats,
    ) {
        self.used.iter_mut().for_each(|u| *u = false);
        stats.lanes = 1;
        stats.route_lanes = u32::from(lanes[lane_i].on_route == 1);
        self.chain.clear();
        self.chain.push(foot);
        let (s, n) = self.spans[lane_i];
        for k in seg + 1..n {
            let p = self.points[s + k];
            self.push_point(p);
        }
        self.used[lane_i] = true;
        let mut current = lane_i;
        let mut length = self.chain_length();
        while length < needed_ahead_m() && (stats.lanes as usize) < MAX_LANES {
            let Some(next) = self.find_successor(lanes, current) else {
                break;
            };
            let (s, n) = self.spans[next];
            for k in 0..n {
                let p = self.points[s + k];
                self.push_point(p);
            }
            self.used[next] = true;
            stats.lanes += 1;
            stats.route_lanes += u32::from(lanes[next].on_route == 1);
            current = next;
            length = self.chain_length();
        }
        stats.length_m = length;
    }

    /// The lane change the route asks for at the ego: the route's lane `k` (the earlier) and
    /// `k + 1` side by side where the ego is, one of them the start lane `lane_i` with its foot
    /// point. Each lane with its segment and the ego's foot on it, and how far over the ego is
    /// (0 at the earlier lane's centre, 1 at the later one's).
    #[allow(clippy::type_complexity)]
    fn find_lane_change(
        &self,
        lanes: &[ipc_types::FrameLane],
        start: (usize, usize, P2),
    ) -> Option<((usize, usize, P2), (usize, usize, P2), f64)> {
        let (lane_i, seg, foot) = start;
        let k = lanes[lane_i].route_index;
        // 0: no order; 255: somewhere past the 254th lane
        if k == 0 || k == u8::MAX {
            return None;
        }
        let start_dir = self.direction_at(lane_i, seg)?;
        for (i, lane) in lanes.iter().enumerate() {
            let earlier = lane.route_index < u8::MAX && lane.route_index + 1 == k;
            let later = lane.route_index == k + 1 && lane.route_index < u8::MAX;
            if !(earlier || later) || i == lane_i || !drivable(lane.kind) {
                continue;
            }
            let Some((_, seg, other, _)) = self.best_foot(i) else {
                continue;
            };
            let Some(dir) = self.direction_at(i, seg) else {
                continue;
            };
            // The ego's offset from the other lane's foot, measured in that lane's own frame, so
            // the test does not depend on the ego's heading: along is 0 where the foot lies inside
            // a segment and grows only where the ego is before or past the lane.
            let along = -(other[0] * dir[0] + other[1] * dir[1]);
            let lateral = (other[0] * dir[1] - other[1] * dir[0]).abs();
            let across = norm(sub(other, foot));
            if along.abs() > BESIDE_MAX_ALONG_M
                || lateral > BESIDE_MAX_M
                || !(BESIDE_MIN_M..=BESIDE_MAX_M).contains(&across)
            {
                continue;
            }
            if angle_between(start_dir, dir) > BESIDE_MAX_ANGLE_RAD {
                continue;
            }
            let beside = (i, seg, other);
            let (a, b) = if later {
                (start, beside)
            } else {
                (beside, start)
            };
            // the ego (the origin) projected onto the segment from a's foot to b's
            let e = sub(b.2, a.2);
            let w0 =
                ((-a.2[0] * e[0] - a.2[1] * e[1]) / (e[0] * e[0] + e[1] * e[1])).clamp(0.0, 1.0);
            return Some((a, b, w0));
        }
        None
    }

    /// Lane `i`'s direction along its segment `j`.
    fn direction_at(&self, i: usize, j: usize) -> Option<P2> {
        let pts = self.lane(i);
        unit(sub(*pts.get(j + 1)?, *pts.get(j)?))
    }

    /// Appends a point unless it repeats the chain's last one.
    fn push_point(&mut self, p: P2) {
        if self.chain.len() < self.chain.capacity()
            && self.chain.last().is_none_or(|&l| norm(sub(p, l)) > 1e-6)
        {
            self.chain.push(p);
        }
    }

    fn chain_length(&mut self) -> f64 {
        self.cum.clear();
        let mut total = 0.0;
        self.cum.push(0.0);
        for w in self.chain.windows(2) {
            total += norm(sub(w[1], w[0]));
            self.cum.push(total);
        }
        total
    }

    /// The lane segment nearest the ego among lanes running with its heading:
    /// (lane, segment, foot point, distance).
    fn find_start(
        &self,
        lanes: &[ipc_types::FrameLane],
        route_only: bool,
    ) -> Option<(usize, usize, P2, f64)> {
        let mut best: Option<(f64, usize, usize, P2, f64)> = None;
        for (i, lane) in lanes.iter().enumerate() {
            if !drivable(lane.kind) || (route_only && lane.on_route != 1) {
                continue;
            }
            if let Some((cost, j, foot, dist)) = self.best_foot(i)
                && best.is_none_or(|b| cost < b.0)
            {
                best = Some((cost, i, j, foot, dist));
            }
        }
        best.map(|(_, i, j, foot, dist)| (i, j, foot, dist))
    }

    /// Lane `i`'s segment nearest the ego among those running with its heading, within
    /// [`START_MAX_DISTANCE_M`]: (cost, segment, foot point, distance), the cost weighing the
    /// heading difference against the distance.
    fn best_foot(&self, i: usize) -> Option<(f64, usize, P2, f64)> {
        let mut best: Option<(f64, usize, P2, f64)> = None;
        for (j, w) in self.lane(i).windows(2).enumerate() {
            let Some(d) = unit(sub(w[1], w[0])) else {
                continue;
            };
            let angle = d[1].atan2(d[0]).abs(); // the ego's heading is +x
            if angle > START_MAX_ANGLE_RAD {
                continue;
            }
            let len = norm(sub(w[1], w[0]));
            let u = (-(w[0][0] * d[0] + w[0][1] * d[1])).clamp(0.0, len);
            let foot = [w[0][0] + u * d[0], w[0][1] + u * d[1]];
            let dist = norm(foot);
            if dist > START_MAX_DISTANCE_M {
                continue;
            }
            let cost = dist + START_ANGLE_WEIGHT_M_PER_RAD * angle;
            if best.is_none_or(|b| cost < b.0) {
                best = Some((cost, j, foot, dist));
            }
        }
        best
    }

    /// The lane that continues `current`: starts near the chain's end, in its direction; route
    /// lanes first.
    fn find_successor(&self, lanes: &[ipc_types::FrameLane], current: usize) -> Option<usize> {
        let n = self.chain.len();
        let end = *self.chain.last()?;
        let cur = self.lane(current);
        let end_dir = cur
            .windows(2)
            .rev()
            .find_map(|w| unit(sub(w[1], w[0])))
            .or_else(|| (n >= 2).then(|| unit(sub(self.chain[n - 1], self.chain[n - 2])))?)?;
        let mut best: Option<(f64, usize)> = None;
        for (i, lane) in lanes.iter().enumerate() {
            if self.used[i] || !drivable(lane.kind) {
                continue;
            }
            let pts = self.lane(i);
            let Some(&first) = pts.first() else { continue };
            let gap = norm(sub(first, end));
            if gap > JOIN_DISTANCE_M {
                continue;
            }
            let Some(dir) = pts.windows(2).find_map(|w| unit(sub(w[1], w[0]))) else {
                continue;
            };
            let angle = angle_between(end_dir, dir);
            if angle > JOIN_ANGLE_RAD {
                continue;
            }
            // a route lane beats any other; then the nearest, straightest continuation
            let cost = if lane.on_route == 1 { 0.0 } else { 100.0 } + gap + 2.0 * angle;
            if best.is_none_or(|b| cost < b.0) {
                best = Some((cost, i));
            }
        }
        best.map(|b| b.1)
    }

    /// Samples the chain at `REF_SPACING_M` from `REF_ORIGIN_INDEX` points behind its start,
    /// continuing straight beyond both ends.
    fn resample(&self, out: &mut FeatureTensors) {
        let total = *self.cum.last().unwrap_or(&0.0);
        let first_dir = self
            .chain
            .windows(2)
            .find_map(|w| unit(sub(w[1], w[0])))
            .unwrap_or([1.0, 0.0]);
        let last_dir = self
            .chain
            .windows(2)
            .rev()
            .find_map(|w| unit(sub(w[1], w[0])))
            .unwrap_or(first_dir);
        let start = self.chain[0];
        let end = *self.chain.last().unwrap_or(&start);
        let mut seg = 0usize;
        for (r, point) in out.reference_line.iter_mut().enumerate() {
            let s = (r as f64 - REF_ORIGIN_INDEX as f64) * REF_SPACING_M;
            let (p, d, on_lane) = if s < 0.0 {
                (
                    [start[0] + s * first_dir[0], start[1] + s * first_dir[1]],
                    first_dir,
                    false,
                )
            } else if s > total || self.chain.len() < 2 {
                let e = s - total;
                (
                    [end[0] + e * last_dir[0], end[1] + e * last_dir[1]],
                    last_dir,
                    false,
                )
            } else {
                while seg + 2 < self.cum.len() && self.cum[seg + 1] < s {
                    seg += 1;
                }
                let (a, b) = (self.chain[seg], self.chain[seg + 1]);
                let len = self.cum[seg + 1] - self.cum[seg];
                let u = if len > 0.0 {
                    ((s - self.cum[seg]) / len).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = unit(sub(b, a)).unwrap_or(last_dir);
                (
                    [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])],
                    d,
                    true,
                )
            };
            *point = [p[0] as f32, p[1] as f32, d[0] as f32, d[1] as f32];
            out.reference_mask[r] = u8::from(on_lane);
        }
    }
}
