//! The intelligent driver model and the path-following helpers the baselines and the reactive
//! agents share.

use crate::world::TrackedObject;
use kinematics::{OrientedBox, Polyline};
use kinematics::{Trajectory, TrajectoryPoint};
use serde::{Deserialize, Serialize};

/// Strongest deceleration IDM may ask for.
pub const MAX_BRAKE_MPS2: f64 = 8.0;

/// IDM parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IdmParams {
    pub min_gap_m: f64,
    pub headway_s: f64,
    pub accel_max_mps2: f64,
    pub decel_max_mps2: f64,
    /// Exponent on v / v0.
    pub delta: f64,
}

impl Default for IdmParams {
    /// nuPlan's IDM planner defaults.
    fn default() -> Self {
        Self {
            min_gap_m: 1.0,
            headway_s: 1.5,
            accel_max_mps2: 1.0,
            decel_max_mps2: 3.0,
            delta: 4.0,
        }
    }
}

impl IdmParams {
    /// IDM acceleration at speed `v` towards `v0`, with an optional leader at bumper gap
    /// `gap_m` moving at `leader_v` along the path.
    pub fn accel(&self, v: f64, v0: f64, leader: Option<(f64, f64)>) -> f64 {
        let v = v.max(0.0);
        let free = if v0 > 1e-3 {
            1.0 - (v / v0).powf(self.delta)
        } else {
            -1.0
        };
        let interaction = match leader {
            Some((gap, lv)) => {
                let dv = v - lv;
                let s_star = self.min_gap_m
                    + (v * self.headway_s
                        + v * dv / (2.0 * (self.accel_max_mps2 * self.decel_max_mps2).sqrt()))
                    .max(0.0);
                let gap = gap.max(0.1);
                (s_star / gap).powi(2)
            }
            None => 0.0,
        };
        // The interaction term is unbounded as the gap closes; no car brakes harder than this.
        (self.accel_max_mps2 * (free - interaction)).max(-MAX_BRAKE_MPS2)
    }
}

/// The nearest object ahead on `path` from arc length `s_m` (of the follower's front) within
/// `lookahead_m`, as (bumper gap, speed along the path); an object counts when its box comes
/// within `half_width_m` of the path (the follower's half width plus a margin).
pub fn leader_on_path(
    path: &Polyline,
    s_front_m: f64,
    lateral_offset_m: f64,
    lookahead_m: f64,
    half_width_m: f64,
    objects: &[TrackedObject],
    skip_track: Option<usize>,
) -> Option<(f64, f64)> {
    let mut best: Option<(f64, f64)> = None;
    for o in objects {
        if Some(o.track) == skip_track {
            continue;
        }
        let Some(pr) = path.project_window(
            [o.state.x_m, o.state.y_m],
            s_front_m - 10.0,
            s_front_m + lookahead_m,
        ) else {
            continue;
        };
        let rel_heading = o.state.heading_rad - pr.heading_rad;
        // Extent of the box across and along the path.
        let across =
            0.5 * (o.length_m * rel_heading.sin().abs() + o.width_m * rel_heading.cos().abs());
        let along =
            0.5 * (o.length_m * rel_heading.cos().abs() + o.width_m * rel_heading.sin().abs());
        if (pr.lateral_m - lateral_offset_m).abs() > half_width_m + across {
            continue;
        }
        let gap = pr.s_m - along - s_front_m;
        if gap < -along || gap > lookahead_m {
            continue;
        }
        let (hs, hc) = pr.heading_rad.sin_cos();
        let v_along = o.state.vx_mps * hc + o.state.vy_mps * hs;
        let v_along = if o.is_agent() { v_along } else { 0.0 };
        if best.is_none_or(|(g, _)| gap < g) {
            best = Some((gap.max(0.0), v_along));
        }
    }
    best
}

/// [`leader_on_path`] over the objects' constant-velocity positions `look_s` seconds ahead as
/// well: an object that will be in the corridor soon (crossing traffic, a cut-in) is a leader
/// at where it will be. Returns the nearest such leader.
#[allow(clippy::too_many_arguments)]
pub fn leader_on_path_predictive(
    path: &Polyline,
    s_front_m: f64,
    lateral_offset_m: f64,
    lookahead_m: f64,
    half_width_m: f64,
    objects: &[TrackedObject],
    skip_track: Option<usize>,
    look_s: &[f64],
) -> Option<(f64, f64)> {
    let mut best = leader_on_path(
        path,
        s_front_m,
        lateral_offset_m,
        lookahead_m,
        half_width_m,
        objects,
        skip_track,
    );
    let mut moved: Vec<TrackedObject> = Vec::with_capacity(objects.len());
    for &tau in look_s {
        moved.clear();
        moved.extend(
            objects
                .iter()
                .filter(|o| o.is_agent() && o.state.speed_mps() > 0.5)
                .map(|o| {
                    let mut m = *o;
                    m.state.x_m += o.state.vx_mps * tau;
                    m.state.y_m += o.state.vy_mps * tau;
                    m
                }),
        );
        if let Some(l) = leader_on_path(
            path,
            s_front_m,
            lateral_offset_m,
            lookahead_m,
            half_width_m,
            &moved,
            skip_track,
        ) && best.is_none_or(|b| l.0 < b.0)
        {
            best = Some(l);
        }
    }
    best
}

/// Rolls IDM forward along `path` from arc length `s0_m` (rear axle) at speed `v0_mps`,
/// towards `target_mps`, behind `leader` (gap, speed; moving on at constant speed), and returns
/// the rear-axle trajectory offset `lateral_m` to the left of the path.
#[allow(clippy::too_many_arguments)]
pub fn idm_trajectory(
    path: &Polyline,
    s0_m: f64,
    lateral_m: f64,
    v0_mps: f64,
    target_mps: f64,
    leader: Option<(f64, f64)>,
    idm: &IdmParams,
    steps: usize,
    dt_s: f64,
) -> Trajectory {
    let mut s = s0_m;
    let mut v = v0_mps.max(0.0);
    let mut leader = leader;
    let mut points = Vec::with_capacity(steps);
    for _ in 0..steps {
        let a = idm.accel(v, target_mps, leader);
        let v_next = (v + a * dt_s).max(0.0);
        let ds = 0.5 * (v + v_next) * dt_s;
        s += ds;
        v = v_next;
        if let Some((gap, lv)) = leader.as_mut() {
            *gap += lv.max(0.0) * dt_s - ds;
        }
        let Some(pose) = path.pose_at(s) else { break };
        let p = pose.offset(0.0, lateral_m);
        points.push(TrajectoryPoint {
            x_m: p[0],
            y_m: p[1],
            heading_rad: pose.heading_rad,
            speed_mps: v,
        });
    }
    Trajectory { dt_s, points }
}

/// Objects and their boxes moved on at constant velocity, at every step of a horizon: made
/// once per planning step and shared by every candidate scored against it.
#[derive(Debug, Clone, Default)]
pub struct Forecast {
    pub objects: Vec<TrackedObject>,
    pub dt_s: f64,
    /// boxes[k][i]: object i after k steps.
    pub boxes: Vec<Vec<OrientedBox>>,
    /// Per object, min x, min y, max x, max y of everything its boxes cover over the horizon.
    pub swept_aabb: Vec<[f64; 4]>,
}

impl Forecast {
    pub fn constant_velocity(objects: Vec<TrackedObject>, steps: usize, dt_s: f64) -> Self {
        let boxes: Vec<Vec<OrientedBox>> = (0..=steps)
            .map(|k| forecast_boxes(&objects, k as f64 * dt_s))
            .collect();
        let swept_aabb = (0..objects.len())
            .map(|i| {
                let mut bb = [
                    f64::INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY,
                ];
                for step in &boxes {
                    let b = &step[i];
                    let r = b.radius_m();
                    bb[0] = bb[0].min(b.center.x_m - r);
                    bb[1] = bb[1].min(b.center.y_m - r);
                    bb[2] = bb[2].max(b.center.x_m + r);
                    bb[3] = bb[3].max(b.center.y_m + r);
                }
                bb
            })
            .collect();
        Self {
            objects,
            dt_s,
            boxes,
            swept_aabb,
        }
    }

    /// Boxes after `k` steps (the last forecast step beyond the horizon).
    pub fn at(&self, k: usize) -> &[OrientedBox] {
        match self.boxes.get(k).or(self.boxes.last()) {
            Some(b) => b,
            None => &[],
        }
    }
}

/// The boxes of `objects` moved on at constant velocity by `dt_s`.
pub fn forecast_boxes(objects: &[TrackedObject], dt_s: f64) -> Vec<OrientedBox> {
    objects
        .iter()
        .map(|o| {
            let mut b = o.oriented_box();
            if o.is_agent() {
                b.center.x_m += o.state.vx_mps * dt_s;
                b.center.y_m += o.state.vy_mps * dt_s;
            }
            b
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn idm_free_road_and_close_leader() {
        let idm = IdmParams::default();
        // At rest on a free road: full acceleration.
        assert!((idm.accel(0.0, 10.0, None) - 1.0).abs() < 1e-12);
        // At the desired speed: none.
        assert!(idm.accel(10.0, 10.0, None).abs() < 1e-12);
        // A stopped leader 5 m ahead at 10 m/s: hard braking.
        assert!(idm.accel(10.0, 10.0, Some((5.0, 0.0))) < -3.0);
    }

    #[test]
    fn idm_trajectory_stops_behind_a_stopped_leader() {
        let path = Polyline::new([[0.0, 0.0], [500.0, 0.0]]);
        let traj = idm_trajectory(
            &path,
            0.0,
            0.0,
            8.0,
            10.0,
            Some((30.0, 0.0)),
            &IdmParams::default(),
            150,
            0.1,
        );
        let last = traj.points.last().expect("points");
        assert!(last.speed_mps < 0.1, "{}", last.speed_mps);
        assert!(last.x_m < 30.0 && last.x_m > 20.0, "{}", last.x_m);
        // Offset path.
        let traj = idm_trajectory(
            &path,
            0.0,
            1.0,
            8.0,
            10.0,
            None,
            &IdmParams::default(),
            10,
            0.1,
        );
        assert!(traj.points.iter().all(|p| (p.y_m - 1.0).abs() < 1e-12));
    }
}
