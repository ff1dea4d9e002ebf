//! Path following with IDM longitudinal control that yields at conflicts, using the whole
//! future of the obstacles it is given.
//!
//! Agents are driven one after another in priority order, each seeing the finished tracks of
//! those before it, so a lower-priority driver yields to a higher-priority one with exact
//! knowledge of where it will be. The expert ego is one such driver with comfort limits; the
//! agents that must react to the ego (those behind it, those that give way to it) come after.

use crate::geom::{self, dist};
use scenario::{AgentType, Point2};
use std::collections::HashMap;

/// Path sampling step, metres.
pub const PATH_STEP_M: f64 = 0.5;
const GRID_CELL_M: f64 = 4.0;

/// A drivable path: resampled at [`PATH_STEP_M`], with heading, curvature and speed limit per
/// point, and a grid for fast projection.
#[derive(Debug, Clone)]
pub struct Path {
    pub points: Vec<Point2>,
    pub heading: Vec<f64>,
    pub curvature: Vec<f64>,
    pub speed_limit_mps: Vec<f64>,
    grid: HashMap<(i32, i32), Vec<u32>>,
}

impl Path {
    /// Builds a path from pieces, each with its speed limit; `smooth` rounds curvature jumps
    /// (vehicles), pedestrians keep sharp corners.
    pub fn new(pieces: &[(Vec<Point2>, f64)], smooth: bool) -> Path {
        let mut raw: Vec<Point2> = Vec::new();
        let mut marks: Vec<(f64, f64)> = Vec::new();
        let mut s_acc = 0.0;
        for (pts, limit) in pieces {
            marks.push((s_acc, *limit));
            for p in pts {
                if let Some(q) = raw.last() {
                    let d = dist(*q, *p);
                    if d < 1e-3 {
                        continue;
                    }
                    s_acc += d;
                }
                raw.push(*p);
            }
        }
        let mut points = geom::resample(&raw, PATH_STEP_M);
        if smooth {
            points = geom::smooth(&points, 6, 3);
        }
        let heading = geom::headings(&points);
        let n = points.len();
        let mut curvature = vec![0.0; n];
        for i in 1..n.saturating_sub(1) {
            let ds = dist(points[i - 1], points[i]).max(1e-6);
            curvature[i] = scenario::wrap_angle(heading[i] - heading[i - 1]) / ds;
        }
        let speed_limit_mps = (0..n)
            .map(|i| {
                let s = i as f64 * PATH_STEP_M;
                marks
                    .iter()
                    .rev()
                    .find(|(s0, _)| *s0 <= s + 1e-6)
                    .map_or(13.9, |m| m.1)
            })
            .collect();
        let mut grid: HashMap<(i32, i32), Vec<u32>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            grid.entry(cell(*p)).or_default().push(i as u32);
        }
        Path {
            points,
            heading,
            curvature,
            speed_limit_mps,
            grid,
        }
    }

    pub fn length_m(&self) -> f64 {
        self.points.len().saturating_sub(1) as f64 * PATH_STEP_M
    }

    /// Pose at arc length `s_m` (clamped).
    pub fn pose_at(&self, s_m: f64) -> (Point2, f64) {
        let n = self.points.len();
        if n == 0 {
            return ([0.0, 0.0], 0.0);
        }
        let f = (s_m / PATH_STEP_M).clamp(0.0, (n - 1) as f64);
        let i = (f.floor() as usize).min(n.saturating_sub(2));
        let t = f - i as f64;
        if n == 1 {
            return (self.points[0], self.heading[0]);
        }
        let (a, b) = (self.points[i], self.points[i + 1]);
        // Heading blended from this segment's to the next one's, so yaw changes smoothly.
        let h0 = self.heading[i];
        let h1 = self.heading[(i + 1).min(n - 1)];
        let h = scenario::wrap_angle(h0 + t * scenario::wrap_angle(h1 - h0));
        ([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])], h)
    }

    fn index_at(&self, s_m: f64) -> usize {
        ((s_m / PATH_STEP_M).round().max(0.0) as usize).min(self.points.len().saturating_sub(1))
    }

    /// Projects `p` onto the path if it is within `radius_m`: (arc length, lateral offset
    /// positive left, path heading).
    pub fn project(&self, p: Point2, radius_m: f64) -> Option<(f64, f64, f64)> {
        let (cx, cy) = cell(p);
        let r = (radius_m / GRID_CELL_M).ceil() as i32;
        let mut best: Option<(f64, usize)> = None;
        for dx in -r..=r {
            for dy in -r..=r {
                let Some(ids) = self.grid.get(&(cx + dx, cy + dy)) else {
                    continue;
                };
                for &i in ids {
                    let d = dist(self.points[i as usize], p);
                    if d <= radius_m + PATH_STEP_M && best.is_none_or(|b| d < b.0) {
                        best = Some((d, i as usize));
                    }
                }
            }
        }
        let (_, i) = best?;
        let h = self.heading[i];
        let q = self.points[i];
        let rel = [p[0] - q[0], p[1] - q[1]];
        let along = rel[0] * h.cos() + rel[1] * h.sin();
        let lat = -rel[0] * h.sin() + rel[1] * h.cos();
        if lat.abs() > radius_m {
            return None;
        }
        Some((
            i as f64 * PATH_STEP_M + along.clamp(-PATH_STEP_M, PATH_STEP_M),
            lat,
            h,
        ))
    }
}

fn cell(p: Point2) -> (i32, i32) {
    (
        (p[0] / GRID_CELL_M).floor() as i32,
        (p[1] / GRID_CELL_M).floor() as i32,
    )
}

/// One step of a track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    pub pos: Point2,
    pub heading_rad: f64,
    pub speed_mps: f64,
    pub accel_mps2: f64,
    /// Arc length on the driver's own path.
    pub s_m: f64,
}

/// A finished track: what later drivers see.
#[derive(Debug, Clone)]
pub struct Track {
    pub id: String,
    pub agent_type: AgentType,
    pub length_m: f64,
    pub width_m: f64,
    pub states: Vec<Option<State>>,
}

/// Longitudinal behaviour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveParams {
    pub accel_max_mps2: f64,
    /// IDM's comfortable deceleration.
    pub decel_comfort_mps2: f64,
    /// Hard limit of braking.
    pub decel_max_mps2: f64,
    pub jerk_max_mps3: f64,
    pub headway_s: f64,
    pub min_gap_m: f64,
    pub lat_accel_max_mps2: f64,
    /// How far ahead (steps) the futures of obstacles are read.
    pub horizon_steps: usize,
    /// Extra time margin for passing a conflict before the other arrives, seconds.
    pub go_first_margin_s: f64,
    /// Distance kept to a conflict area when waiting for it to clear, metres.
    pub standoff_m: f64,
    /// Extra lateral clearance counted as a conflict, metres.
    pub lateral_margin_m: f64,
}

impl DriveParams {
    /// The expert ego: comfortable and cautious (inside nuPlan's comfort bounds).
    pub fn expert() -> Self {
        Self {
            accel_max_mps2: 1.4,
            decel_comfort_mps2: 1.8,
            decel_max_mps2: 3.8,
            jerk_max_mps3: 3.0,
            headway_s: 1.4,
            min_gap_m: 2.5,
            lat_accel_max_mps2: 2.2,
            horizon_steps: 80,
            go_first_margin_s: 1.5,
            standoff_m: 1.5,
            lateral_margin_m: 0.5,
        }
    }

    /// Other vehicles: a bit more assertive.
    pub fn vehicle() -> Self {
        Self {
            accel_max_mps2: 1.8,
            decel_comfort_mps2: 2.2,
            decel_max_mps2: 6.0,
            jerk_max_mps3: 8.0,
            headway_s: 1.2,
            min_gap_m: 2.0,
            lat_accel_max_mps2: 2.8,
            horizon_steps: 60,
            go_first_margin_s: 1.2,
            standoff_m: 1.0,
            lateral_margin_m: 0.3,
        }
    }

    /// Cyclists and pedestrians: slow and gentle.
    pub fn vulnerable() -> Self {
        Self {
            accel_max_mps2: 1.0,
            decel_comfort_mps2: 1.5,
            decel_max_mps2: 4.0,
            jerk_max_mps3: 8.0,
            headway_s: 1.0,
            min_gap_m: 1.0,
            lat_accel_max_mps2: 2.0,
            horizon_steps: 40,
            go_first_margin_s: 1.0,
            standoff_m: 0.8,
            lateral_margin_m: 0.3,
        }
    }
}

/// A stop line active over a window of steps (a red light): the driver stops before `s_m`
/// unless it could not stop comfortably any more.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stop {
    pub s_m: f64,
    pub from_step: usize,
    pub to_step: usize,
}

/// Everything needed to drive one agent.
#[derive(Debug, Clone)]
pub struct DriverSpec {
    pub id: String,
    pub agent_type: AgentType,
    pub length_m: f64,
    pub width_m: f64,
    pub path: Path,
    pub start_s_m: f64,
    pub start_speed_mps: f64,
    /// Desired speed as a fraction of the limit.
    pub speed_factor: f64,
    /// An upper bound on the desired speed (cyclists, pedestrians, slow trucks).
    pub max_speed_mps: f64,
    pub stops: Vec<Stop>,
    /// Stop at the path's end (ego, pull-over) instead of leaving the map there.
    pub stop_at_end: bool,
    /// Obstacles of these types are not yielded to (a pedestrian does not queue behind one).
    pub ignore_types: Vec<AgentType>,
    /// When positive, the rear axle (this far behind the box centre) follows the path and the
    /// box centre is logged ahead of it along the heading, as a kinematic bicycle moves; the
    /// ego's log then tracks cleanly in closed loop. Zero logs the centre on the path.
    pub rear_axle_to_center_m: f64,
    pub params: DriveParams,
}

#[derive(Debug, Clone, Copy)]
struct Occ {
    s: f64,
    ext: f64,
    heading_error: f64,
    v_along: f64,
}

/// Drives `spec` for `num_steps` among the finished `obstacles`.
pub fn drive(spec: &DriverSpec, obstacles: &[&Track], num_steps: usize, dt_s: f64) -> Track {
    let p = &spec.params;
    let path = &spec.path;
    let relevant: Vec<&Track> = obstacles
        .iter()
        .copied()
        .filter(|o| !spec.ignore_types.contains(&o.agent_type))
        .collect();
    // Where each obstacle occupies this path, per step.
    let occ: Vec<Vec<Option<Occ>>> = relevant
        .iter()
        .map(|o| {
            let radius = 0.5 * (spec.width_m + o.width_m) + p.lateral_margin_m;
            o.states
                .iter()
                .map(|st| {
                    let st = st.as_ref()?;
                    let (s, _lat, h) = path.project(st.pos, radius)?;
                    // Near the path is not on it: only a box overlap with ours (grown by the
                    // margin) at that point counts, so near-miss geometry does not deadlock.
                    let (q, hq) = path.pose_at(s);
                    let ours = geom::oriented_box(
                        q,
                        hq,
                        spec.length_m + 2.0 * p.lateral_margin_m,
                        spec.width_m + 2.0 * p.lateral_margin_m,
                    );
                    let theirs = geom::oriented_box(st.pos, st.heading_rad, o.length_m, o.width_m);
                    if !ours.intersects(&theirs) {
                        return None;
                    }
                    let dh = scenario::wrap_angle(st.heading_rad - h);
                    let ext = 0.5 * (dh.cos().abs() * o.length_m + dh.sin().abs() * o.width_m);
                    Some(Occ {
                        s,
                        ext,
                        heading_error: dh,
                        v_along: st.speed_mps * dh.cos(),
                    })
                })
                .collect()
        })
        .collect();
    let v_lim: Vec<f64> = (0..path.points.len())
        .map(|i| {
            let k = path.curvature[i].abs().max(1e-4);
            (path.speed_limit_mps[i] * spec.speed_factor)
                .min(spec.max_speed_mps)
                .min((p.lat_accel_max_mps2 / k).sqrt())
        })
        .collect();
    let mut yielding = vec![false; relevant.len()];
    let mut states = Vec::with_capacity(num_steps);
    let (mut s, mut v, mut a) = (spec.start_s_m, spec.start_speed_mps, 0.0f64);
    let half = 0.5 * spec.length_m;
    let length = path.length_m();
    for k in 0..num_steps {
        if s > length && !spec.stop_at_end {
            states.push(None);
            continue;
        }
        let (pos, heading_rad) = logged_pose(path, s, spec.rear_axle_to_center_m);
        states.push(Some(State {
            pos,
            heading_rad,
            speed_mps: v,
            accel_mps2: a,
            s_m: s,
        }));
        // Desired speed: the lowest limit ahead reachable with comfortable braking.
        let i0 = path.index_at(s);
        let i1 = (i0 + (80.0 / PATH_STEP_M) as usize).min(v_lim.len().saturating_sub(1));
        let mut v0 = f64::INFINITY;
        for (j, lim) in v_lim.iter().enumerate().take(i1 + 1).skip(i0) {
            let ds = (j as f64 * PATH_STEP_M - s).max(0.0);
            v0 = v0.min((lim * lim + 2.0 * p.decel_comfort_mps2 * ds).sqrt());
        }
        let v0 = v0.max(0.1);
        let mut a_des = p.accel_max_mps2 * (1.0 - (v / v0).powi(4));
        let mut why: &str = "free";
        let mut why_id: &str = "";
        let idm = |gap: f64, v_lead: f64| -> f64 {
            let s_star = p.min_gap_m
                + (v * p.headway_s
                    + v * (v - v_lead) / (2.0 * (p.accel_max_mps2 * p.decel_comfort_mps2).sqrt()))
                .max(0.0);
            p.accel_max_mps2 * (1.0 - (v / v0).powi(4) - (s_star / gap.max(0.1)).powi(2))
        };
        for (o, occ_o) in occ.iter().enumerate() {
            let cur = occ_o.get(k).copied().flatten();
            if let Some(c) = cur
                && c.s > s
                && c.heading_error.abs() < std::f64::consts::FRAC_PI_3
            {
                let a_f = idm(c.s - s - half - c.ext, c.v_along.max(0.0));
                if a_f < a_des {
                    (a_des, why, why_id) = (a_f, "follow", relevant[o].id.as_str());
                }
                continue;
            }
            // The first future step at which the obstacle is on the path ahead of our front.
            let end = (k + p.horizon_steps).min(occ_o.len().saturating_sub(1));
            let mut first: Option<(usize, f64, f64)> = None;
            for (kk, entry) in occ_o.iter().enumerate().take(end + 1).skip(k) {
                let Some(e) = entry else {
                    if first.is_some() {
                        break;
                    }
                    continue;
                };
                if e.s + e.ext < s - half {
                    if first.is_some() {
                        break;
                    }
                    continue;
                }
                first = Some(match first {
                    None => (kk, e.s - e.ext, e.s + e.ext),
                    Some((k0, lo, hi)) => (k0, lo.min(e.s - e.ext), hi.max(e.s + e.ext)),
                });
            }
            let Some((k_in, s_lo, s_hi)) = first else {
                yielding[o] = false;
                continue;
            };
            if s_lo < s + half - 0.3 {
                // Our front is already in the conflict area: clearing it is the safe choice.
                continue;
            }
            if !yielding[o] {
                // Time to clear the area accelerating from the current speed (a standing
                // driver needs a while, a moving one less), plus the reaction to start.
                let d_clear = s_hi - (s - half) + 1.0;
                let acc = 0.7 * p.accel_max_mps2;
                let t_clear = (-v + (v * v + 2.0 * acc * d_clear).sqrt()) / acc + 0.5;
                let t_arrive = (k_in - k) as f64 * dt_s;
                if t_arrive > t_clear + p.go_first_margin_s {
                    continue;
                }
                // Too late to stop comfortably: going on is the safer of the two.
                let gap = s_lo - s - half - p.standoff_m;
                if v * v / (2.0 * gap.max(0.1)) > 1.4 * p.decel_comfort_mps2 {
                    continue;
                }
                yielding[o] = true;
            }
            let a_y = idm(s_lo - s - half - p.standoff_m + p.min_gap_m, 0.0);
            if a_y < a_des {
                (a_des, why, why_id) = (a_y, "yield", relevant[o].id.as_str());
            }
        }
        for stop in &spec.stops {
            if k >= stop.from_step && k < stop.to_step && s + half < stop.s_m + 0.5 {
                let gap = stop.s_m - (s + half);
                // Past the point of a comfortable stop, going on is safer (amber light).
                if v * v / (2.0 * gap.max(0.1)) < p.decel_max_mps2 * 0.8 {
                    let a_s = idm(gap + p.min_gap_m, 0.0);
                    if a_s < a_des {
                        (a_des, why) = (a_s, "stop line");
                    }
                }
            }
        }
        if spec.stop_at_end {
            a_des = a_des.min(idm(length - 0.5 - s + p.min_gap_m, 0.0));
        }
        tracing::trace!(driver = %spec.id, step = k, s, v, a_des, why, why_id);
        let a_clamped = a_des.clamp(-p.decel_max_mps2, p.accel_max_mps2);
        let jerk_step = p.jerk_max_mps3 * dt_s;
        a = a_clamped.clamp(a - jerk_step, a + jerk_step);
        let mut v_next = v + a * dt_s;
        if v_next < 0.0 {
            v_next = 0.0;
            a = -v / dt_s;
        }
        s += 0.5 * (v + v_next) * dt_s;
        if spec.stop_at_end {
            s = s.min(length);
        }
        v = v_next;
    }
    Track {
        id: spec.id.clone(),
        agent_type: spec.agent_type,
        length_m: spec.length_m,
        width_m: spec.width_m,
        states,
    }
}

/// The logged box pose for path arc length `s_m` (the box centre's distance along the path).
fn logged_pose(path: &Path, s_m: f64, rear_axle_to_center_m: f64) -> (Point2, f64) {
    if rear_axle_to_center_m <= 0.0 {
        return path.pose_at(s_m);
    }
    let (rear, h) = path.pose_at(s_m - rear_axle_to_center_m);
    (
        geom::add(rear, geom::scale(geom::dir(h), rear_axle_to_center_m)),
        h,
    )
}

/// A track that stands still at one pose (parked cars, cones).
pub fn static_track(
    id: &str,
    t: AgentType,
    pos: Point2,
    heading_rad: f64,
    length_m: f64,
    width_m: f64,
    num_steps: usize,
) -> Track {
    let st = State {
        pos,
        heading_rad,
        speed_mps: 0.0,
        accel_mps2: 0.0,
        s_m: 0.0,
    };
    Track {
        id: id.to_string(),
        agent_type: t,
        length_m,
        width_m,
        states: vec![Some(st); num_steps],
    }
}

/// The first step at which the boxes of two tracks overlap.
pub fn first_collision(a: &Track, b: &Track) -> Option<usize> {
    a.states.iter().zip(b.states.iter()).position(|(x, y)| {
        let (Some(x), Some(y)) = (x, y) else {
            return false;
        };
        if dist(x.pos, y.pos) > 0.5 * (a.length_m + b.length_m + a.width_m + b.width_m) {
            return false;
        }
        let ca = geom::oriented_box(x.pos, x.heading_rad, a.length_m, a.width_m);
        let cb = geom::oriented_box(y.pos, y.heading_rad, b.length_m, b.width_m);
        ca.intersects(&cb)
    })
}
