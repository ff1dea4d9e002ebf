//! The safety checks of a candidate that both post-processors share: the obstacles over the
//! horizon (the model's predicted futures, the frame's tracks at constant velocity, the static
//! objects), the collision of the ego's box along a trajectory with them (oriented boxes,
//! parry2d's cuboid test through [`kinematics::OrientedBox`]), the drivable area (the union of the
//! frame's lane polygons), and the time to collision along the ego's current motion.
//!
//! Collisions are counted nuPlan's way, as at-fault only: the ego must be moving (a stopped ego
//! hit by someone is not refusing anything), and the obstacle's centre must be ahead of the
//! ego's rear axle (being run into from behind is not the plan's fault).
//!
//! Memory: [`Obstacles::with_capacity`] and [`DrivableArea::new`] size every buffer from the
//! contract's capacities, so a frame's checks allocate nothing (`tests/no_alloc.rs`).

use crate::transform::ego_to_map;
use ipc_types::prelude::*;
use kinematics::{OrientedBox, Pose2, VehicleParams};

/// Box of an agent whose size the stage does not know (no frame), m.
pub(crate) const DEFAULT_AGENT_SIZE: (f64, f64) = (4.5, 2.0);
/// At or below this speed (m/s) the ego is standing: a contact is not its fault.
const STANDING_MPS: f64 = 0.05;

/// Thresholds of the checks the default post-processor runs on every candidate it would
/// publish (`[safety]` keys of the same names; see `config/planner.toml`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckConfig {
    /// How far ahead a candidate is checked for collisions, s (default 4.0, PDM-Closed's
    /// horizon: constant-velocity futures of other agents say little beyond it).
    pub collision_horizon_s: f64,
    /// How far ahead a candidate must stay on the drivable area, s (default 4.0: the frame's
    /// lanes are those within 120 m, so farther ahead the map may simply end).
    pub drivable_horizon_s: f64,
    /// The drivable area is checked every this many seconds along the candidate (default 0.5:
    /// at 15 m/s a box moves 7.5 m, more than its length, so a departure of more than half a
    /// second is always seen).
    pub drivable_interval_s: f64,
    /// When no candidate passes and the ego, moving on as it does now (constant speed and yaw
    /// rate), hits an obstacle within this time, s, the post-processor publishes an emergency
    /// brake instead of leaving the comfortable fallback to the supervisor (default 1.5).
    pub emergency_ttc_s: f64,
    /// Deceleration of that emergency brake, m/s^2 (default 7.0: hard, under the kinematic
    /// limit of 8).
    pub emergency_decel_mps2: f64,
    /// Red lights: a route lane whose light is red in the frame is closed at its entry by a
    /// stop line (an obstacle of both post-processors, for collisions only, not for the time to
    /// collision) while the ego can still stop before it at this deceleration, m/s^2 (default
    /// 3.0: the world's drivers stop where 0.8 x their 3.8 m/s^2 does, and go on past that, as
    /// at an amber light). 0: lights are not looked at.
    pub red_light_max_decel_mps2: f64,
}

impl Default for CheckConfig {
    fn default() -> Self {
        CheckConfig {
            collision_horizon_s: 4.0,
            drivable_horizon_s: 4.0,
            drivable_interval_s: 0.5,
            emergency_ttc_s: 1.5,
            emergency_decel_mps2: 7.0,
            red_light_max_decel_mps2: 3.0,
        }
    }
}

impl CheckConfig {
    /// Checks the thresholds are usable.
    pub fn validate(&self) -> Result<(), &'static str> {
        let horizon = T_F as f64 * DT_S;
        let in_horizon = |v: f64| v >= DT_S && v <= horizon;
        if !in_horizon(self.collision_horizon_s) {
            return Err("collision_horizon_s must be in [0.1, 8] s");
        }
        if !in_horizon(self.drivable_horizon_s) {
            return Err("drivable_horizon_s must be in [0.1, 8] s");
        }
        if !(self.drivable_interval_s >= DT_S && self.drivable_interval_s <= horizon) {
            return Err("drivable_interval_s must be in [0.1, 8] s");
        }
        if !(self.emergency_ttc_s >= 0.0 && self.emergency_ttc_s <= horizon) {
            return Err("emergency_ttc_s must be in [0, 8] s (0: never)");
        }
        if !(self.emergency_decel_mps2 > 0.0 && self.emergency_decel_mps2 <= 9.8) {
            return Err("emergency_decel_mps2 must be in (0, 9.8] m/s^2");
        }
        if !(self.red_light_max_decel_mps2 >= 0.0 && self.red_light_max_decel_mps2 <= 9.8) {
            return Err("red_light_max_decel_mps2 must be in [0, 9.8] m/s^2 (0: lights ignored)");
        }
        Ok(())
    }

    /// A duration as a number of 0.1 s steps, at least 1 and at most T_F.
    pub(crate) fn steps(s: f64) -> usize {
        ((s / DT_S).round() as usize).clamp(1, T_F)
    }
}

/// The ego's box about a trajectory point (box centre): its size and where its rear axle is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EgoShape {
    pub length_m: f64,
    pub width_m: f64,
    /// Box centre to rear axle, m (the at-fault test is about the rear axle, as nuPlan's).
    pub rear_axle_to_center_m: f64,
}

impl EgoShape {
    /// The frame's ego size where it gives one, else nuPlan's Pacifica (the simulator's ego).
    pub fn of(frame: Option<&PerceptionFrame>) -> EgoShape {
        let pacifica = VehicleParams::pacifica();
        let valid = |v: f64| v.is_finite() && v > 0.5 && v < 30.0;
        let (l, w) = frame
            .map(|f| (f.ego.length_m, f.ego.width_m))
            .filter(|&(l, w)| valid(l) && valid(w))
            .unwrap_or((pacifica.length_m(), pacifica.width_m));
        EgoShape {
            length_m: l,
            width_m: w,
            rear_axle_to_center_m: pacifica.rear_axle_to_center_m(),
        }
    }

    /// The box at a map-frame point `[x, y, heading, v]`.
    pub fn at(&self, p: &[f64; TRAJ_CH]) -> OrientedBox {
        OrientedBox::new(Pose2::new(p[0], p[1], p[2]), self.length_m, self.width_m)
    }

    fn radius_m(&self) -> f64 {
        0.5 * (self.length_m * self.length_m + self.width_m * self.width_m).sqrt()
    }

    /// Whether a contact of the ego at `p` with `other` is the ego's fault: `other`'s centre is
    /// ahead of the rear axle.
    fn at_fault(&self, p: &[f64; TRAJ_CH], other: &OrientedBox) -> bool {
        let (s, c) = p[2].sin_cos();
        let ahead = (other.center.x_m - p[0]) * c + (other.center.y_m - p[1]) * s;
        ahead + self.rear_axle_to_center_m > 0.0
    }
}

/// Which futures of the frame's agents become obstacles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum AgentFutures {
    /// The model's prediction where the candidates carry one for the track; the frame's track
    /// at constant velocity for every other agent (the default post-processor).
    PredictedElseConstantVelocity,
    /// Both, for every agent ("scoring": a rollout must survive either).
    PredictedAndConstantVelocity,
}

/// `[min x, min y, max x, max y]`.
pub(crate) type Aabb = [f64; 4];

fn grow(b: &mut Aabb, x: f64, y: f64, r: f64) {
    b[0] = b[0].min(x - r);
    b[1] = b[1].min(y - r);
    b[2] = b[2].max(x + r);
    b[3] = b[3].max(y + r);
}

const EMPTY: Aabb = [
    f64::INFINITY,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::NEG_INFINITY,
];

fn overlap(a: &Aabb, b: &Aabb) -> bool {
    a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3]
}

fn contains(b: &Aabb, p: [f64; 2]) -> bool {
    p[0] >= b[0] && p[0] <= b[2] && p[1] >= b[1] && p[1] <= b[3]
}

/// The obstacles of one frame over the horizon, every box in one buffer: obstacle `i` is
/// `boxes[spans[i].0..][..spans[i].1]`, one box per step, or a single box for one that stands
/// still; `bounds[i]` holds all its boxes (a cheap first test per trajectory).
#[derive(Debug, Clone, Default)]
pub(crate) struct Obstacles {
    boxes: Vec<OrientedBox>,
    spans: Vec<(usize, usize)>,
    bounds: Vec<Aabb>,
    /// The obstacles that are red lights' stop lines (a range: they are pushed together).
    stop_lines: core::ops::Range<usize>,
    /// The ego's front to the nearest stop line's entry, along its heading, m.
    nearest_stop_line_m: Option<f64>,
}

/// The depth of a red light's stop line (its box, beyond the lane's entry), m.
const STOP_LINE_DEPTH_M: f64 = 1.0;

impl Obstacles {
    /// Room for every obstacle a frame can hold over `horizon_steps`.
    pub fn with_capacity(horizon_steps: usize) -> Self {
        let moving = N_A + FRAME_AGENTS;
        let standing = FRAME_STATICS + FRAME_LANES;
        Obstacles {
            boxes: Vec::with_capacity(moving * horizon_steps + standing),
            spans: Vec::with_capacity(moving + standing),
            bounds: Vec::with_capacity(moving + standing),
            stop_lines: 0..0,
            nearest_stop_line_m: None,
        }
    }

    fn clear(&mut self) {
        self.boxes.clear();
        self.spans.clear();
        self.bounds.clear();
        self.stop_lines = 0..0;
        self.nearest_stop_line_m = None;
    }

    /// The ego's front to the nearest red light's stop line, along its heading (m), where
    /// [`Obstacles::fill`] closed a lane.
    pub fn nearest_stop_line_m(&self) -> Option<f64> {
        self.nearest_stop_line_m
    }

    /// Whether obstacle `i` is a red light's stop line (no road user: no time to collision).
    pub fn is_stop_line(&self, i: usize) -> bool {
        self.stop_lines.contains(&i)
    }

    fn push(&mut self, boxes: impl Iterator<Item = OrientedBox>) {
        let start = self.boxes.len();
        let mut b = EMPTY;
        for o in boxes {
            grow(&mut b, o.center.x_m, o.center.y_m, o.radius_m());
            self.boxes.push(o);
        }
        self.spans.push((start, self.boxes.len() - start));
        self.bounds.push(b);
    }

    /// The number of obstacles.
    #[cfg(test)]
    pub fn len(&self) -> usize {
        self.spans.len()
    }

    /// Appends to `out` (ascending) the obstacles whose boxes over the whole horizon can come
    /// within `area` (`[min x, min y, max x, max y]`): the others are farther from every point
    /// of it than their own radius, at every step.
    pub fn near(&self, area: &Aabb, out: &mut Vec<u16>) {
        out.extend(
            self.bounds
                .iter()
                .enumerate()
                .filter(|(_, b)| overlap(b, area))
                .map(|(i, _)| i as u16),
        );
    }

    /// Obstacle `i`'s box at step `t` (a standing one's single box at any step), as
    /// [`Obstacles::fill`] put it.
    pub fn box_at(&self, i: usize, t: usize) -> Option<&OrientedBox> {
        match self.spans[i] {
            (start, 1) => Some(&self.boxes[start]),
            (start, len) if t < len => Some(&self.boxes[start + t]),
            _ => None,
        }
    }

    /// The number of obstacles a frame can hold (the capacity of [`Obstacles::near`]'s list).
    pub const MAX: usize = N_A + FRAME_AGENTS + FRAME_STATICS + FRAME_LANES;

    /// Fills the obstacles of a frame over `horizon_steps` steps of 0.1 s (t = 0 is 0.1 s
    /// ahead, as the candidates' points): the model's predictions (ego frame -> map frame, with
    /// the frame's box sizes), the frame's tracks at constant velocity as `futures` says, the
    /// static objects standing still, and the stop lines of red lights the ego can still stop
    /// for at `red_light_max_decel_mps2` ([`CheckConfig::red_light_max_decel_mps2`]; 0: none).
    pub fn fill(
        &mut self,
        c: &PlanCandidates,
        frame: Option<&PerceptionFrame>,
        horizon_steps: usize,
        futures: AgentFutures,
        red_light_max_decel_mps2: f64,
    ) {
        let n = horizon_steps;
        self.clear();
        let agents = frame.map_or(&[][..], |f| {
            &f.agents[..(f.agent_count as usize).min(FRAME_AGENTS)]
        });
        let size_of = |track_id: u64| -> (f64, f64) {
            agents
                .iter()
                .find(|a| a.track_id == track_id)
                .map(|a| (f64::from(a.length_m), f64::from(a.width_m)))
                .unwrap_or(DEFAULT_AGENT_SIZE)
        };
        let predicted = |track_id: u64| {
            (0..N_A).any(|a| c.prediction_mask[a] == 1 && c.agent_track_ids[a] == track_id)
        };
        for a in 0..N_A {
            if c.prediction_mask[a] != 1 {
                continue;
            }
            let (l, w) = size_of(c.agent_track_ids[a]);
            self.push((0..n).map(|t| {
                let p = c.predictions[a][t.min(T_F - 1)];
                let m = ego_to_map(c.map_from_ego, [p[0], p[1], p[2], 0.0]);
                OrientedBox::new(Pose2::new(m[0], m[1], m[2]), l, w)
            }));
        }
        let Some(f) = frame else {
            return;
        };
        for a in agents {
            if a.history_valid[T_H - 1] != 1 {
                continue;
            }
            if futures == AgentFutures::PredictedElseConstantVelocity && predicted(a.track_id) {
                continue;
            }
            let s = a.history[T_H - 1];
            let (l, w) = (f64::from(a.length_m), f64::from(a.width_m));
            self.push((0..n).map(|t| {
                let dt = (t + 1) as f64 * DT_S;
                OrientedBox::new(
                    Pose2::new(s.x + s.vx * dt, s.y + s.vy * dt, s.heading),
                    l,
                    w,
                )
            }));
        }
        // moving road users only: a static object touching the ego (a parked car, a barrier)
        // stays an obstacle, driving on through it is never a plan
        let e = &f.ego.history[T_H - 1];
        let dropped = self.drop_touching(&EgoShape::of(frame).at(&[e.x, e.y, e.heading, 0.0]));
        if dropped > 0 {
            tracing::debug!(
                dropped,
                "road users already touching the ego are not checked"
            );
        }
        for s in &f.statics[..(f.static_count as usize).min(FRAME_STATICS)] {
            self.push(std::iter::once(OrientedBox::new(
                Pose2::new(s.x, s.y, s.heading),
                f64::from(s.length_m),
                f64::from(s.width_m),
            )));
        }
        if red_light_max_decel_mps2 > 0.0 {
            let from = self.spans.len();
            self.push_stop_lines(f, red_light_max_decel_mps2);
            self.stop_lines = from..self.spans.len();
        }
    }

    /// A stop line across the entry of every route lane whose light is red, that the ego is not
    /// in yet and can still stop before at `max_decel_mps2` (see
    /// [`CheckConfig::red_light_max_decel_mps2`]): a box [`STOP_LINE_DEPTH_M`] deep from the
    /// entry into the lane, as wide as the lane there.
    fn push_stop_lines(&mut self, f: &PerceptionFrame, max_decel_mps2: f64) {
        let e = f.ego.history[T_H - 1];
        let (hs, hc) = e.heading.sin_cos();
        let half_length_m = 0.5 * EgoShape::of(Some(f)).length_m;
        let v = crate::basic::ego_speed_mps(f);
        for lane in &f.lanes[..(f.lane_count as usize).min(FRAME_LANES)] {
            let n = (lane.centerline.count as usize).min(LANE_POINTS);
            if lane.on_route != 1 || lane.traffic_light != traffic_light::RED || n < 2 {
                continue;
            }
            let (p0, p1) = (pt(lane.centerline.points[0]), pt(lane.centerline.points[1]));
            let heading = (p1[1] - p0[1]).atan2(p1[0] - p0[0]);
            // the ego's front to the entry, along the ego's heading
            let gap_m = (p0[0] - e.x) * hc + (p0[1] - e.y) * hs - half_length_m;
            if gap_m <= 0.0 || lane_polygon_contains([e.x, e.y], lane) {
                continue;
            }
            if v * v > 2.0 * max_decel_mps2 * gap_m {
                continue;
            }
            self.nearest_stop_line_m =
                Some(self.nearest_stop_line_m.map_or(gap_m, |g| g.min(gap_m)));
            let width_m = lane_width_at_entry(lane).unwrap_or(2.0 * DEFAULT_HALF_WIDTH_M);
            let (sh, ch) = heading.sin_cos();
            let d = 0.5 * STOP_LINE_DEPTH_M;
            self.push(std::iter::once(OrientedBox::new(
                Pose2::new(p0[0] + d * ch, p0[1] + d * sh, heading),
                STOP_LINE_DEPTH_M,
                width_m,
            )));
        }
    }

    /// Drops the obstacles pushed so far (the road users) whose first box already touches the
    /// ego's box now, and returns how many: a contact that has happened is no collision a plan
    /// can still avoid (nuPlan counts a contact with a track once), and kept it would make
    /// every plan collide at once, so that the stage would brake hard with a car in its side
    /// for as long as the boxes overlap.
    fn drop_touching(&mut self, ego_now: &OrientedBox) -> usize {
        let mut kept = 0;
        for i in 0..self.spans.len() {
            let (start, len) = self.spans[i];
            if len > 0 && self.boxes[start].intersects(ego_now) {
                continue;
            }
            self.spans[kept] = self.spans[i];
            self.bounds[kept] = self.bounds[i];
            kept += 1;
        }
        let dropped = self.spans.len() - kept;
        self.spans.truncate(kept);
        self.bounds.truncate(kept);
        dropped
    }

    /// The first step (0 = 0.1 s ahead) within `steps` at which the ego's box along `points`
    /// (map frame, box centre) touches an obstacle, at fault (see the module docs).
    pub fn first_collision(
        &self,
        ego: &EgoShape,
        points: &[[f64; TRAJ_CH]; T_F],
        steps: usize,
    ) -> Option<usize> {
        let steps = steps.min(T_F);
        let mut reach = EMPTY;
        for p in &points[..steps] {
            grow(&mut reach, p[0], p[1], ego.radius_m());
        }
        let mut first: Option<usize> = None;
        for (i, &(start, len)) in self.spans.iter().enumerate() {
            if !overlap(&reach, &self.bounds[i]) {
                continue;
            }
            let until = first.unwrap_or(steps);
            for (t, p) in points[..until].iter().enumerate() {
                let o = match len {
                    1 => &self.boxes[start],
                    _ if t < len => &self.boxes[start + t],
                    _ => break,
                };
                if p[3] > STANDING_MPS && ego.at(p).intersects(o) && ego.at_fault(p, o) {
                    first = Some(t);
                    break;
                }
            }
        }
        first
    }
}

/// The ego moving on as it does now, constant speed and yaw rate, from its box centre in the
/// map frame: `[x, y, heading, v]` at t = 0.1 s .. `steps` x 0.1 s into `out`.
pub(crate) fn constant_motion(frame: &PerceptionFrame, out: &mut [[f64; TRAJ_CH]; T_F]) {
    let s = frame.ego.history[T_H - 1];
    let v = s.vx * s.heading.cos() + s.vy * s.heading.sin();
    let w = frame.ego.yaw_rate_radps;
    let w = if w.is_finite() { w } else { 0.0 };
    let (mut x, mut y, mut h) = (s.x, s.y, s.heading);
    for p in out.iter_mut() {
        // midpoint heading: exact enough over 0.1 s
        let hm = h + 0.5 * w * DT_S;
        x += v * DT_S * hm.cos();
        y += v * DT_S * hm.sin();
        h += w * DT_S;
        *p = [x, y, crate::transform::wrap_angle(h), v];
    }
}

/// Squared distance from `p` to the segment a-b (the one definition: kinematics's geometry).
fn segment_distance2(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    kinematics::point_segment_distance2(p, a, b).0
}

/// Half the width of a lane the frame gives no boundaries for, m.
const DEFAULT_HALF_WIDTH_M: f64 = 1.75;

fn pt(q: [f32; 2]) -> [f64; 2] {
    [f64::from(q[0]), f64::from(q[1])]
}

/// Whether `p` is on `lane`: inside the polygon of its left boundary forward and its right
/// boundary backward (ray casting: a ray from `p` towards +x crosses the border an odd number
/// of times exactly when `p` is inside), or, without boundaries, within 1.75 m of its
/// centreline.
pub(crate) fn lane_polygon_contains(p: [f64; 2], lane: &FrameLane) -> bool {
    let (l, r) = (&lane.left_boundary, &lane.right_boundary);
    let (nl, nr) = (
        (l.count as usize).min(LANE_POINTS),
        (r.count as usize).min(LANE_POINTS),
    );
    if nl >= 2 && nr >= 2 {
        let n = nl + nr;
        let at = |i: usize| {
            if i < nl {
                pt(l.points[i])
            } else {
                pt(r.points[nr - 1 - (i - nl)])
            }
        };
        let mut inside = false;
        let mut a = at(n - 1);
        for i in 0..n {
            let b = at(i);
            if (a[1] > p[1]) != (b[1] > p[1]) {
                let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                if p[0] < x {
                    inside = !inside;
                }
            }
            a = b;
        }
        return inside;
    }
    let c = &lane.centerline;
    let n = (c.count as usize).min(LANE_POINTS);
    c.points[..n].windows(2).any(|w| {
        segment_distance2(p, pt(w[0]), pt(w[1])) <= DEFAULT_HALF_WIDTH_M * DEFAULT_HALF_WIDTH_M
    })
}

/// The distance between a lane's two boundaries at its first points, where it has both.
fn lane_width_at_entry(lane: &FrameLane) -> Option<f64> {
    let (l, r) = (&lane.left_boundary, &lane.right_boundary);
    if l.count < 1 || r.count < 1 {
        return None;
    }
    let (a, b) = (pt(l.points[0]), pt(r.points[0]));
    let w = (a[0] - b[0]).hypot(a[1] - b[1]);
    (w.is_finite() && w > 0.5).then_some(w)
}

/// Whether `p` is on any of the frame's lanes (no index: the tests' reference).
#[cfg(test)]
pub(crate) fn on_a_lane(p: [f64; 2], f: &PerceptionFrame) -> bool {
    f.lanes[..(f.lane_count as usize).min(FRAME_LANES)]
        .iter()
        .any(|l| lane_polygon_contains(p, l))
}

/// A lane and the unit direction of its centreline's segment nearest to a point.
pub(crate) type LaneAt<'a> = (&'a FrameLane, [f64; 2]);

/// Segments of a centreline per box of [`Centerlines`] (64 points: 8 boxes a lane).
const CHUNK_SEGMENTS: usize = 8;
const CHUNKS_PER_LANE: usize = (LANE_POINTS - 1).div_ceil(CHUNK_SEGMENTS);

/// The boxes of a frame's centrelines (each lane's, and each run of [`CHUNK_SEGMENTS`] segments'),
/// so that the per-step lane look-ups of the scoring post-processor skip what cannot be near
/// (built once per frame into storage sized by [`Centerlines::new`]: no allocation per frame).
#[derive(Debug, Clone, Default)]
pub(crate) struct Centerlines {
    bounds: Vec<Aabb>,
    /// Lane `i`'s run `c` is `chunks[i * CHUNKS_PER_LANE + c]`.
    chunks: Vec<Aabb>,
}

/// An area and the lanes of a [`Centerlines`] index that can be near a point in it, ascending
/// ([`Centerlines::focus`]): the look-ups of one rollout, each scoring thread its own.
#[derive(Debug, Clone)]
pub(crate) struct LaneFocus {
    area: Aabb,
    lanes: Vec<u16>,
}

impl LaneFocus {
    /// Room for a frame's lanes, and no area (a look-up scans every lane).
    pub(crate) fn new() -> Self {
        LaneFocus {
            area: EMPTY,
            lanes: Vec::with_capacity(FRAME_LANES),
        }
    }
}

impl Default for LaneFocus {
    /// No area and no room (taken out of a buffer without allocating).
    fn default() -> Self {
        LaneFocus {
            area: EMPTY,
            lanes: Vec::new(),
        }
    }
}

impl Centerlines {
    /// Room for a frame's lanes.
    pub(crate) fn new() -> Self {
        Centerlines {
            bounds: Vec::with_capacity(FRAME_LANES),
            chunks: Vec::with_capacity(FRAME_LANES * CHUNKS_PER_LANE),
        }
    }

    /// The farthest a lane can be and still be a look-up's answer (the route radius of the
    /// scoring post-processor is below it; a margin for the box tests' rounding).
    const REACH_M: f64 = 12.0;

    /// Indexes the centrelines of `f`.
    pub(crate) fn build(&mut self, f: &PerceptionFrame) {
        self.clear();
        for lane in &f.lanes[..(f.lane_count as usize).min(FRAME_LANES)] {
            let c = &lane.centerline;
            let pts = &c.points[..(c.count as usize).min(LANE_POINTS)];
            let mut b = EMPTY;
            for q in pts {
                grow(&mut b, f64::from(q[0]), f64::from(q[1]), 0.0);
            }
            self.bounds.push(b);
            for k in 0..CHUNKS_PER_LANE {
                let mut cb = EMPTY;
                let from = k * CHUNK_SEGMENTS;
                for q in pts.iter().skip(from).take(CHUNK_SEGMENTS + 1) {
                    grow(&mut cb, f64::from(q[0]), f64::from(q[1]), 0.0);
                }
                self.chunks.push(cb);
            }
        }
    }

    /// Forgets the frame (no lanes).
    pub(crate) fn clear(&mut self) {
        self.bounds.clear();
        self.chunks.clear();
    }

    /// Narrows the look-ups at points within `area` (a rollout's box) to the lanes that can be
    /// near them, into `focus`; a look-up outside it scans every lane's box.
    pub(crate) fn focus(&self, area: Aabb, focus: &mut LaneFocus) {
        focus.area = area;
        focus.lanes.clear();
        let reach = Self::REACH_M;
        for (i, b) in self.bounds.iter().enumerate() {
            if b[0] <= area[2] + reach
                && area[0] <= b[2] + reach
                && b[1] <= area[3] + reach
                && area[1] <= b[3] + reach
            {
                focus.lanes.push(i as u16);
            }
        }
    }

    /// The lane nearest to `p` (within 5 m) and the route's lane (`on_route`) nearest to it
    /// (within `route_max_m`), each with its direction there, among the lanes of `f` (the frame
    /// indexed by [`Centerlines::build`]; `focus` from [`Centerlines::focus`], or none). The
    /// same answer as a scan of every segment of every lane in order
    /// ([`nearest_lane_and_route`]): a lane, or a run of segments, whose box is farther than what
    /// it could still improve is skipped.
    pub(crate) fn nearest_lane_and_route<'f>(
        &self,
        p: [f64; 2],
        f: &'f PerceptionFrame,
        route_max_m: f64,
        focus: &LaneFocus,
    ) -> (Option<LaneAt<'f>>, Option<LaneAt<'f>>) {
        let lanes = &f.lanes[..self.bounds.len().min(FRAME_LANES)];
        let mut best = Nearest::new(route_max_m);
        let reach = NEAREST_LANE_M.max(route_max_m);
        let a = &focus.area;
        let focused =
            reach <= Self::REACH_M && a[0] <= p[0] && p[0] <= a[2] && a[1] <= p[1] && p[1] <= a[3];
        let mut scan = |i: usize| {
            let lane = &lanes[i];
            let on_route = lane.on_route == 1;
            if !best.could_improve(box_distance2(&self.bounds[i], p), on_route) {
                return;
            }
            let c = &lane.centerline;
            let n = (c.count as usize).min(LANE_POINTS);
            for k in 0..n.saturating_sub(1).div_ceil(CHUNK_SEGMENTS) {
                let chunk = &self.chunks[i * CHUNKS_PER_LANE + k];
                if !best.could_improve(box_distance2(chunk, p), on_route) {
                    continue;
                }
                let from = k * CHUNK_SEGMENTS;
                let to = (from + CHUNK_SEGMENTS + 1).min(n);
                for w in c.points[from..to].windows(2) {
                    best.offer(p, lane, w);
                }
            }
        };
        if focused {
            focus.lanes.iter().for_each(|&i| scan(i as usize));
        } else {
            (0..lanes.len()).for_each(scan);
        }
        best.finish()
    }
}

/// The squared distance from `p` to a box (0 inside it; infinite for an empty box).
fn box_distance2(b: &Aabb, p: [f64; 2]) -> f64 {
    if !(b[0] <= b[2] && b[1] <= b[3]) {
        return f64::INFINITY;
    }
    let dx = (b[0] - p[0]).max(p[0] - b[2]).max(0.0);
    let dy = (b[1] - p[1]).max(p[1] - b[3]).max(0.0);
    dx * dx + dy * dy
}

/// How far the nearest lane of [`nearest_lane_and_route`] may be.
const NEAREST_LANE_M: f64 = 5.0;

/// The running answer of a nearest-lane scan: segments offered in lane and segment order, the
/// first of equally near ones kept.
struct Nearest<'f> {
    route_max2: f64,
    any: Option<(f64, &'f FrameLane, [f64; 2])>,
    route: Option<(f64, &'f FrameLane, [f64; 2])>,
}

impl<'f> Nearest<'f> {
    fn new(route_max_m: f64) -> Self {
        Nearest {
            route_max2: route_max_m * route_max_m,
            any: None,
            route: None,
        }
    }

    /// Whether a segment at squared distance `lower2` or more (a box's) could change the
    /// answer; a margin, since the box and the segment distances round differently.
    fn could_improve(&self, lower2: f64, on_route: bool) -> bool {
        let bound = |thr: f64| lower2 <= thr + 1e-9 * (1.0 + thr);
        let any_thr = self
            .any
            .map_or(NEAREST_LANE_M * NEAREST_LANE_M, |(d2, _, _)| d2);
        let route_thr = self.route.map_or(self.route_max2, |(d2, _, _)| d2);
        bound(any_thr) || (on_route && bound(route_thr))
    }

    /// The segment `w` of `lane`'s centreline.
    fn offer(&mut self, p: [f64; 2], lane: &'f FrameLane, w: &[[f32; 2]]) {
        let (a, b) = (pt(w[0]), pt(w[1]));
        let (ux, uy) = (b[0] - a[0], b[1] - a[1]);
        if ux * ux + uy * uy <= 1e-18 {
            return;
        }
        let d2 = segment_distance2(p, a, b);
        if d2 <= NEAREST_LANE_M * NEAREST_LANE_M && self.any.is_none_or(|(bd2, _, _)| d2 < bd2) {
            self.any = Some((d2, lane, [ux, uy]));
        }
        if lane.on_route == 1
            && d2 <= self.route_max2
            && self.route.is_none_or(|(bd2, _, _)| d2 < bd2)
        {
            self.route = Some((d2, lane, [ux, uy]));
        }
    }

    fn finish(self) -> (Option<LaneAt<'f>>, Option<LaneAt<'f>>) {
        (self.any.map(unit_direction), self.route.map(unit_direction))
    }
}

/// In one pass over the frame's centrelines: the lane nearest to `p` (within 5 m) and the
/// route's lane (`on_route`) nearest to it (within `route_max_m`), each with its direction
/// there. The plain scan: [`Centerlines::nearest_lane_and_route`] gives the same answer faster.
#[cfg(test)]
pub(crate) fn nearest_lane_and_route(
    p: [f64; 2],
    f: &PerceptionFrame,
    route_max_m: f64,
) -> (Option<LaneAt<'_>>, Option<LaneAt<'_>>) {
    let mut best = Nearest::new(route_max_m);
    for lane in &f.lanes[..(f.lane_count as usize).min(FRAME_LANES)] {
        let c = &lane.centerline;
        for w in c.points[..(c.count as usize).min(LANE_POINTS)].windows(2) {
            best.offer(p, lane, w);
        }
    }
    best.finish()
}

/// The lane and its segment's direction made unit (one root, for the segment chosen).
fn unit_direction((_, l, [ux, uy]): (f64, &FrameLane, [f64; 2])) -> LaneAt<'_> {
    let len = (ux * ux + uy * uy).sqrt();
    (l, [ux / len, uy / len])
}

/// Whether the frame has any lane on the route.
pub(crate) fn has_route_lanes(f: &PerceptionFrame) -> bool {
    f.lanes[..(f.lane_count as usize).min(FRAME_LANES)]
        .iter()
        .any(|l| l.on_route == 1)
}

/// Whether the segments a-b and c-d meet (touching counts).
fn segments_cross(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let orient = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    };
    let (d1, d2) = (orient(c, d, a), orient(c, d, b));
    let (d3, d4) = (orient(a, b, c), orient(a, b, d));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    let on = |p: [f64; 2], q: [f64; 2], r: [f64; 2], o: f64| {
        o == 0.0
            && r[0] >= p[0].min(q[0])
            && r[0] <= p[0].max(q[0])
            && r[1] >= p[1].min(q[1])
            && r[1] <= p[1].max(q[1])
    };
    on(c, d, a, d1) || on(c, d, b, d2) || on(a, b, c, d3) || on(a, b, d, d4)
}

/// The frame's drivable area, indexed once per frame: the lanes with their bounding boxes, so
/// that a point is tested against the polygons of the few lanes whose box holds it (the last
/// lane that held a point first: consecutive corners are mostly on the same lane), and the road
/// edges (the drivable area's borders) with theirs.
///
/// A corner on no lane is not yet off the road: lane polygons leave gaps (junctions, merges,
/// shoulders) that are drivable. Where the frame has road edges, a corner on no lane is off the
/// road only when the way to it crosses one: the path of the box centre from the ego's current
/// position, then the line from the centre to the corner. Without road edges the lanes decide.
#[derive(Debug, Clone, Default)]
pub(crate) struct DrivableArea {
    bounds: Vec<Aabb>,
    edge_bounds: Vec<Aabb>,
}

impl DrivableArea {
    pub fn new() -> Self {
        DrivableArea {
            bounds: Vec::with_capacity(FRAME_LANES),
            edge_bounds: Vec::with_capacity(FRAME_ROAD_EDGES),
        }
    }

    /// No lanes: the drivable area is unknown (no frame).
    pub fn clear(&mut self) {
        self.bounds.clear();
        self.edge_bounds.clear();
    }

    /// Whether the segment a-b crosses one of the road edges of `f` (indexed by `build`).
    fn crosses_an_edge(&self, a: [f64; 2], b: [f64; 2], f: &PerceptionFrame) -> bool {
        let mut seg = EMPTY;
        grow(&mut seg, a[0], a[1], 0.0);
        grow(&mut seg, b[0], b[1], 0.0);
        self.edge_bounds.iter().zip(&f.road_edges).any(|(eb, e)| {
            overlap(eb, &seg)
                && e.points[..(e.count as usize).min(ROAD_EDGE_POINTS)]
                    .windows(2)
                    .any(|w| segments_cross(a, b, pt(w[0]), pt(w[1])))
        })
    }

    /// Indexes the lanes and road edges of `f`.
    pub fn build(&mut self, f: &PerceptionFrame) {
        self.clear();
        for e in &f.road_edges[..(f.road_edge_count as usize).min(FRAME_ROAD_EDGES)] {
            let mut b = EMPTY;
            for q in &e.points[..(e.count as usize).min(ROAD_EDGE_POINTS)] {
                grow(&mut b, f64::from(q[0]), f64::from(q[1]), 0.0);
            }
            self.edge_bounds.push(b);
        }
        for lane in &f.lanes[..(f.lane_count as usize).min(FRAME_LANES)] {
            let mut b = EMPTY;
            let (l, r) = (&lane.left_boundary, &lane.right_boundary);
            if l.count >= 2 && r.count >= 2 {
                for line in [l, r] {
                    for q in &line.points[..(line.count as usize).min(LANE_POINTS)] {
                        grow(&mut b, f64::from(q[0]), f64::from(q[1]), 0.0);
                    }
                }
            } else {
                let c = &lane.centerline;
                for q in &c.points[..(c.count as usize).min(LANE_POINTS)] {
                    grow(
                        &mut b,
                        f64::from(q[0]),
                        f64::from(q[1]),
                        DEFAULT_HALF_WIDTH_M,
                    );
                }
            }
            self.bounds.push(b);
        }
    }

    /// Whether the index holds lanes (without, the drivable area is unknown).
    pub fn is_empty(&self) -> bool {
        self.bounds.is_empty()
    }

    /// Whether `p` is on one of the lanes of `f` (the frame [`DrivableArea::build`] indexed).
    /// `hint`: the lane to try first, set to the lane `p` is found on (the caller's, kept
    /// between look-ups: each scoring thread its own; any value gives the same answer).
    pub fn contains(&self, p: [f64; 2], f: &PerceptionFrame, hint: &mut usize) -> bool {
        let lanes = &f.lanes[..self.bounds.len().min(FRAME_LANES)];
        let h = *hint;
        if h < lanes.len() && contains(&self.bounds[h], p) && lane_polygon_contains(p, &lanes[h]) {
            return true;
        }
        for (i, lane) in lanes.iter().enumerate() {
            if i != h && contains(&self.bounds[i], p) && lane_polygon_contains(p, lane) {
                *hint = i;
                return true;
            }
        }
        false
    }

    /// The first step checked (every `every` steps within `steps`, the last one included) at
    /// which a corner of the ego's box along `points` leaves the drivable area of `f` (see the
    /// type's docs); `origin` is the ego's box centre now. `None` when the frame has no lanes
    /// (nothing to tell).
    #[allow(clippy::too_many_arguments)]
    pub fn first_off_road(
        &self,
        ego: &EgoShape,
        origin: [f64; 2],
        points: &[[f64; TRAJ_CH]; T_F],
        steps: usize,
        every: usize,
        f: &PerceptionFrame,
        hint: &mut usize,
    ) -> Option<usize> {
        if self.is_empty() {
            return None;
        }
        let steps = steps.min(T_F);
        let every = every.max(1);
        let mut t = (every - 1).min(steps - 1);
        // the centre's path up to here is known not to cross a road edge (checked lazily: only
        // when a corner is on no lane, and each step's segment once)
        let (mut from, mut path_done) = (origin, 0);
        loop {
            let corners = ego.at(&points[t]).corners();
            let off_lane = corners.map(|c| !self.contains(c, f, hint));
            if off_lane.contains(&true) {
                if self.edge_bounds.is_empty() {
                    return Some(t);
                }
                let centre = [points[t][0], points[t][1]];
                let path_crosses = points[path_done..=t].iter().any(|p| {
                    let to = [p[0], p[1]];
                    let crossed = self.crosses_an_edge(from, to, f);
                    from = to;
                    crossed
                });
                path_done = t + 1;
                let corner_beyond = corners
                    .iter()
                    .zip(off_lane)
                    .any(|(&c, off)| off && self.crosses_an_edge(centre, c, f));
                if path_crosses || corner_beyond {
                    return Some(t);
                }
            }
            if t + 1 == steps {
                return None;
            }
            t = (t + every).min(steps - 1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight_lane(f: &mut PerceptionFrame, i: usize, y: f32) {
        let lane = &mut f.lanes[i];
        lane.centerline.count = 2;
        lane.centerline.points[..2].copy_from_slice(&[[-20.0, y], [300.0, y]]);
        lane.left_boundary.count = 2;
        lane.left_boundary.points[..2].copy_from_slice(&[[-20.0, y + 1.75], [300.0, y + 1.75]]);
        lane.right_boundary.count = 2;
        lane.right_boundary.points[..2].copy_from_slice(&[[-20.0, y - 1.75], [300.0, y - 1.75]]);
    }

    #[test]
    fn the_centreline_index_finds_what_the_plain_scan_finds() {
        let mut f = PerceptionFrame::boxed_zeroed();
        f.lane_count = 40;
        for i in 0..40 {
            let lane = &mut f.lanes[i];
            lane.on_route = u8::from(i % 3 == 0);
            let c = &mut lane.centerline;
            // arcs, spirals and lines criss-crossing a 200 m square, some overlapping exactly;
            // every fourth lane as long as a lane can be (all its runs of segments boxed)
            let n = if i % 4 == 0 { LANE_POINTS } else { 12 };
            c.count = n as u32;
            let (x0, y0) = ((i % 7) as f32 * 25.0, (i / 7) as f32 * 30.0);
            let (a, bend) = ((i as f32) * 0.7, if i % 2 == 0 { 0.08 } else { -0.05 });
            let step = if n == LANE_POINTS { 2.0 } else { 8.0 };
            for (k, q) in c.points[..n].iter_mut().enumerate() {
                let s = k as f32 * step;
                let h = a + bend * s;
                *q = [x0 + s * h.cos(), y0 + s * h.sin()];
            }
        }
        f.lanes[39] = f.lanes[38];
        let mut index = Centerlines::new();
        index.build(&f);
        let none = LaneFocus::new();
        let key = |x: Option<LaneAt<'_>>| x.map(|(l, d)| (l as *const FrameLane, d));
        let mut checked = 0;
        for gx in 0..60 {
            for gy in 0..50 {
                let p = [-20.0 + gx as f64 * 4.1, -20.0 + gy as f64 * 4.3];
                for radius in [2.0, 6.0, 12.0] {
                    let (a, b) = index.nearest_lane_and_route(p, &f, radius, &none);
                    let (c, d) = nearest_lane_and_route(p, &f, radius);
                    assert_eq!(key(a), key(c), "{p:?}, radius {radius}");
                    assert_eq!(key(b), key(d), "{p:?}, radius {radius}");
                    checked += usize::from(c.is_some()) + usize::from(d.is_some());
                }
            }
        }
        assert!(checked > 1000, "the points must come near lanes: {checked}");
        // focused on an area: the same answers inside it and outside it
        let mut focus = LaneFocus::new();
        index.focus([30.0, 10.0, 90.0, 60.0], &mut focus);
        for gx in 0..40 {
            for gy in 0..30 {
                let p = [10.0 + gx as f64 * 2.3, -5.0 + gy as f64 * 2.9];
                let (a, b) = index.nearest_lane_and_route(p, &f, 6.0, &focus);
                let (c, d) = nearest_lane_and_route(p, &f, 6.0);
                assert_eq!(key(a), key(c), "focused, {p:?}");
                assert_eq!(key(b), key(d), "focused, {p:?}");
            }
        }
        index.clear();
        assert_eq!(
            index
                .nearest_lane_and_route([10.0, 0.0], &f, 6.0, &none)
                .0
                .map(|x| x.1),
            None
        );
    }

    #[test]
    fn the_index_agrees_with_the_plain_lane_test() {
        let mut f = PerceptionFrame::boxed_zeroed();
        f.lane_count = 3;
        straight_lane(&mut f, 0, 0.0);
        straight_lane(&mut f, 1, 3.5);
        // a lane without boundaries, away from the others
        let c = &mut f.lanes[2].centerline;
        c.count = 2;
        c.points[..2].copy_from_slice(&[[0.0, 20.0], [50.0, 20.0]]);
        let mut index = DrivableArea::new();
        index.build(&f);
        let mut hint = 0;
        for x in [-30.0, -10.0, 0.0, 49.0, 299.0, 301.0] {
            for y in [-2.0, -1.7, 0.0, 1.8, 5.2, 5.3, 18.3, 20.0, 21.7, 22.0] {
                assert_eq!(
                    index.contains([x, y], &f, &mut hint),
                    on_a_lane([x, y], &f),
                    "({x}, {y})"
                );
            }
        }
    }

    #[test]
    fn a_box_that_drives_off_the_side_is_seen_at_the_first_step_checked() {
        let mut f = PerceptionFrame::boxed_zeroed();
        f.lane_count = 1;
        straight_lane(&mut f, 0, 0.0);
        let mut index = DrivableArea::new();
        index.build(&f);
        let ego = EgoShape::of(None);
        let mut pts = [[0.0; TRAJ_CH]; T_F];
        for (t, p) in pts.iter_mut().enumerate() {
            // 1 m to the left per second: the left corners leave the lane (1.75 m) after 0.6 s
            let time = (t + 1) as f64 * DT_S;
            *p = [10.0 * time, 1.0 * time, 0.0, 10.0];
        }
        assert_eq!(
            index.first_off_road(&ego, [0.0, 0.0], &pts, 40, 5, &f, &mut 0),
            Some(9)
        );
        assert_eq!(
            index.first_off_road(&ego, [0.0, 0.0], &pts, 40, 1, &f, &mut 0),
            Some(6)
        );
        assert_eq!(
            index.first_off_road(&ego, [0.0, 0.0], &pts, 5, 5, &f, &mut 0),
            None
        );
    }

    #[test]
    fn a_gap_between_lanes_is_drivable_inside_the_road_edges() {
        // two lanes along x with a 3 m gap between them (y 1.75 .. 4.75), road edges at
        // y = -1.75 and y = 8.25: a box driving 1 m/s to the left crosses the gap, still on the
        // road; one that keeps going crosses the left edge
        let mut f = PerceptionFrame::boxed_zeroed();
        f.lane_count = 2;
        straight_lane(&mut f, 0, 0.0);
        straight_lane(&mut f, 1, 6.5);
        f.road_edge_count = 2;
        for (e, y) in f.road_edges.iter_mut().zip([-1.8f32, 8.3]) {
            e.count = 2;
            e.points[..2].copy_from_slice(&[[-20.0, y], [300.0, y]]);
        }
        let mut index = DrivableArea::new();
        index.build(&f);
        let ego = EgoShape::of(None);
        let mut pts = [[0.0; TRAJ_CH]; T_F];
        for (t, p) in pts.iter_mut().enumerate() {
            let time = (t + 1) as f64 * DT_S;
            *p = [10.0 * time, 1.0 * time, 0.0, 10.0];
        }
        // the left corners pass 8.3 m when the centre is at 7.15 m: after 7.2 s
        assert_eq!(
            index.first_off_road(&ego, [0.0, 0.0], &pts, 80, 1, &f, &mut 0),
            Some(71)
        );
        assert_eq!(
            index.first_off_road(&ego, [0.0, 0.0], &pts, 60, 5, &f, &mut 0),
            None
        );
        // without the edges the gap is off the road
        f.road_edge_count = 0;
        index.build(&f);
        assert_eq!(
            index.first_off_road(&ego, [0.0, 0.0], &pts, 60, 1, &f, &mut 0),
            Some(6)
        );
    }

    /// The ego at the origin heading +x at `v` m/s on route lane 0 (x -20..30); route lane 1
    /// (x 30..300) behind a light `light`.
    fn before_a_light(v: f64, light: u8) -> Box<PerceptionFrame> {
        let mut f = PerceptionFrame::boxed_zeroed();
        f.ego.history_valid = [1; T_H];
        f.ego.history[T_H - 1] = MapState {
            x: 0.0,
            y: 0.0,
            heading: 0.0,
            vx: v,
            vy: 0.0,
        };
        f.lane_count = 2;
        for (i, (x0, x1)) in [(-20.0f32, 30.0f32), (30.0, 300.0)].into_iter().enumerate() {
            let lane = &mut f.lanes[i];
            lane.centerline.count = 2;
            lane.centerline.points[..2].copy_from_slice(&[[x0, 0.0], [x1, 0.0]]);
            lane.left_boundary.count = 2;
            lane.left_boundary.points[..2].copy_from_slice(&[[x0, 1.75], [x1, 1.75]]);
            lane.right_boundary.count = 2;
            lane.right_boundary.points[..2].copy_from_slice(&[[x0, -1.75], [x1, -1.75]]);
            lane.on_route = 1;
            lane.route_index = i as u8 + 1;
        }
        f.lanes[1].traffic_light = light;
        f
    }

    #[test]
    fn a_red_light_closes_its_route_lane_while_the_ego_can_stop_before_it() {
        let c = PlanCandidates::boxed_zeroed();
        let ego = EgoShape::of(None);
        let mut o = Obstacles::with_capacity(40);
        // fills `o` from frame `f` with lights stopped for at `decel`: the stop lines it holds
        let stop_lines = |o: &mut Obstacles, f: &PerceptionFrame, decel: f64| {
            o.fill(
                &c,
                Some(f),
                40,
                AgentFutures::PredictedElseConstantVelocity,
                decel,
            );
            (0..o.len()).filter(|&i| o.is_stop_line(i)).count()
        };
        // 10 m/s, the front 30 - 2.588 = 27.4 m from the entry: 1.8 m/s^2 stops it
        let f = before_a_light(10.0, traffic_light::RED);
        assert_eq!(stop_lines(&mut o, &f, 3.0), 1);
        // driving on at 10 m/s meets it when the front reaches x = 30: step 27 (2.8 s)
        let mut pts = [[0.0; TRAJ_CH]; T_F];
        for (t, p) in pts.iter_mut().enumerate() {
            *p = [10.0 * (t + 1) as f64 * DT_S, 0.0, 0.0, 10.0];
        }
        assert_eq!(o.first_collision(&ego, &pts, 40), Some(27));
        // standing before it: no contact
        pts.fill([25.0, 0.0, 0.0, 0.0]);
        assert_eq!(o.first_collision(&ego, &pts, 40), None);
        // lights not looked at, a green light, a lane off the route: open
        assert_eq!(stop_lines(&mut o, &f, 0.0), 0);
        let green = before_a_light(10.0, traffic_light::GREEN);
        assert_eq!(stop_lines(&mut o, &green, 3.0), 0);
        let mut off_route = before_a_light(10.0, traffic_light::RED);
        off_route.lanes[1].on_route = 0;
        assert_eq!(stop_lines(&mut o, &off_route, 3.0), 0);
        // 15 m/s needs 4.1 m/s^2: past the point of a comfortable stop, it drives on
        let fast = before_a_light(15.0, traffic_light::RED);
        assert_eq!(stop_lines(&mut o, &fast, 3.0), 0);
        assert_eq!(stop_lines(&mut o, &fast, 4.5), 1);
        // already in the lane (its front past the entry): nothing to stop for
        let mut inside = before_a_light(5.0, traffic_light::RED);
        inside.ego.history[T_H - 1].x = 29.0;
        assert_eq!(stop_lines(&mut o, &inside, 3.0), 0);
    }

    #[test]
    fn contacts_are_at_fault_only_when_moving_into_something_ahead() {
        let mut o = Obstacles::with_capacity(40);
        let c = PlanCandidates::boxed_zeroed();
        o.fill(
            &c,
            None,
            40,
            AgentFutures::PredictedElseConstantVelocity,
            0.0,
        );
        assert_eq!(o.len(), 0);
        // a box standing 20 m ahead
        o.push(std::iter::once(OrientedBox::new(
            Pose2::new(20.0, 0.0, 0.0),
            4.5,
            2.0,
        )));
        let ego = EgoShape::of(None);
        let mut pts = [[0.0; TRAJ_CH]; T_F];
        for (t, p) in pts.iter_mut().enumerate() {
            *p = [10.0 * (t + 1) as f64 * DT_S, 0.0, 0.0, 10.0];
        }
        // the fronts meet when the ego's centre is 20 - 2.25 - 2.588 = 15.16 m on: step 15
        assert_eq!(o.first_collision(&ego, &pts, 40), Some(15));
        assert_eq!(o.first_collision(&ego, &pts, 15), None);
        // standing still on top of it: not at fault
        pts.fill([18.0, 0.0, 0.0, 0.0]);
        assert_eq!(o.first_collision(&ego, &pts, 40), None);
        // driving away from a box behind: the contact is the other's fault
        for (t, p) in pts.iter_mut().enumerate() {
            *p = [24.0 + (t + 1) as f64 * DT_S, 0.0, 0.0, 1.0];
        }
        assert_eq!(o.first_collision(&ego, &pts, 40), None);
    }

    #[test]
    fn near_lists_the_obstacles_whose_horizon_reaches_the_area_in_order() {
        let mut o = Obstacles::with_capacity(40);
        let c = PlanCandidates::boxed_zeroed();
        o.fill(
            &c,
            None,
            40,
            AgentFutures::PredictedElseConstantVelocity,
            0.0,
        );
        // 0: standing 30 m ahead; 1: driving from 100 m towards the area, its last box at
        // 61 m; 2: standing far to the side
        o.push(std::iter::once(OrientedBox::new(
            Pose2::new(30.0, 0.0, 0.0),
            4.5,
            2.0,
        )));
        o.push((0..40).map(|t| OrientedBox::new(Pose2::new(100.0 - t as f64, 0.0, 0.0), 4.5, 2.0)));
        o.push(std::iter::once(OrientedBox::new(
            Pose2::new(30.0, 50.0, 0.0),
            4.5,
            2.0,
        )));
        let mut near = Vec::new();
        o.near(&[0.0, -2.0, 40.0, 2.0], &mut near);
        assert_eq!(near, [0]);
        near.clear();
        // the second's circle at its last step (61 m, radius 2.46) reaches 58.6 m
        o.near(&[0.0, -2.0, 58.0, 2.0], &mut near);
        assert_eq!(near, [0]);
        near.clear();
        o.near(&[0.0, -2.0, 59.0, 2.0], &mut near);
        assert_eq!(near, [0, 1]);
        near.clear();
        o.near(&[0.0, -2.0, 59.0, 48.0], &mut near);
        assert_eq!(near, [0, 1, 2]);
        assert_eq!(o.box_at(1, 39).map(|b| b.center.x_m), Some(61.0));
        assert_eq!(o.box_at(1, 40), None);
        assert_eq!(o.box_at(0, 39).map(|b| b.center.x_m), Some(30.0));
    }
}
