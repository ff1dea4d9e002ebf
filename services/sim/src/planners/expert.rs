//! The privileged expert as a closed-loop planner (issue 11): it plans from whatever state the
//! closed loop reaches, knowing what no deployed planner knows: the expert's own logged path
//! and progress (which carry the generator's yields, red lights and lane changes) and every
//! agent's logged future. It is the teacher that labels states a learned planner visits.
//!
//! - **Path**: the logged expert's rear-axle path, extended straight past the log's end. From an
//!   offset start it returns to that path along a quintic in arc length (lateral offset and
//!   heading error matched at the start, zero offset, slope and curvature at the join).
//! - **Speed**: the smaller of two accelerations each 0.1 s: one that tracks the logged expert's
//!   progress at the same future time (so it stops where the expert stopped, and never runs
//!   ahead of it), and IDM behind the nearest agent whose *logged* box at that future time is on
//!   the path ahead.

use super::{HORIZON_STEPS, RouteCursor};
use crate::idm::IdmParams;
use crate::planner::{Plan, PlanError, Planner, PlannerInput};
use crate::world::World;
use kinematics::{Polyline, wrap_angle};
use kinematics::{Trajectory, TrajectoryPoint};

/// Tuning of the expert planner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpertConfig {
    /// Seconds of travel over which an offset start returns to the path (at least
    /// `min_return_m`, at most `max_return_m`).
    pub return_s: f64,
    pub min_return_m: f64,
    pub max_return_m: f64,
    /// Extra return length per metre of lateral offset.
    pub return_m_per_offset_m: f64,
    /// Gains of the progress tracker: acceleration = the log's acceleration + speed gain x
    /// speed error + progress gain x progress error (about critically damped, 1 s time scale).
    pub progress_gain_per_s2: f64,
    pub speed_gain_per_s: f64,
    /// Comfortable acceleration and braking limits, m/s^2.
    pub accel_max_mps2: f64,
    pub brake_max_mps2: f64,
    /// Half-width of the corridor in which an agent counts as on the path, beyond the ego's.
    pub corridor_margin_m: f64,
    /// Farther than this from its path (or turned more than `max_heading_error_rad` against
    /// it) the expert has no plan: it knows how to get back from a lane's width, not from
    /// anywhere.
    pub max_offset_m: f64,
    pub max_heading_error_rad: f64,
    pub idm: IdmParams,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            return_s: 1.5,
            min_return_m: 6.0,
            max_return_m: 30.0,
            return_m_per_offset_m: 6.5,
            progress_gain_per_s2: 0.8,
            speed_gain_per_s: 1.6,
            accel_max_mps2: 2.0,
            brake_max_mps2: 4.0,
            corridor_margin_m: 0.3,
            max_offset_m: 4.0,
            max_heading_error_rad: 1.0,
            idm: IdmParams::default(),
        }
    }
}

/// The expert planner (`expert`).
#[derive(Debug, Clone, Default)]
pub struct ExpertPlanner {
    pub config: ExpertConfig,
    /// The logged expert's rear-axle path, extended past the log's end.
    path: Polyline,
    /// Arc length of the logged expert on `path` per step (`None` where not logged).
    s_log: Vec<Option<f64>>,
    /// Logged speed per step.
    v_log: Vec<Option<f64>>,
    /// The place on `path`, so folded paths (U-turns) do not jump legs.
    cursor: RouteCursor,
}

impl ExpertPlanner {
    pub fn new(config: ExpertConfig) -> Self {
        Self {
            config,
            ..Self::default()
        }
    }

    fn prepare(&mut self, world: &World, params: &kinematics::VehicleParams) {
        let mut pts: Vec<[f64; 2]> = Vec::new();
        let mut s_log = Vec::with_capacity(world.num_steps);
        let mut v_log = Vec::with_capacity(world.num_steps);
        let mut s = 0.0;
        let mut last_heading = 0.0;
        for t in 0..world.num_steps {
            let Some(st) = world.ego_log.state(t) else {
                s_log.push(None);
                v_log.push(None);
                continue;
            };
            let rear = params.rear_axle_from_center(kinematics::Pose2::new(
                st.x_m,
                st.y_m,
                st.heading_rad,
            ));
            let p = [rear.x_m, rear.y_m];
            if let Some(q) = pts.last() {
                let d = (p[0] - q[0]).hypot(p[1] - q[1]);
                if d > 0.05 {
                    s += d;
                    pts.push(p);
                }
            } else {
                pts.push(p);
            }
            last_heading = rear.heading_rad;
            s_log.push(Some(s));
            let (sn, cs) = st.heading_rad.sin_cos();
            v_log.push(Some((st.vx_mps * cs + st.vy_mps * sn).max(0.0)));
        }
        if let Some(&end) = pts.last() {
            // carry the path on straight for the planning horizon past the log's end
            let (sn, cs) = last_heading.sin_cos();
            for k in 1..=60 {
                let d = 2.0 * k as f64;
                pts.push([end[0] + cs * d, end[1] + sn * d]);
            }
        }
        self.path = Polyline::new(pts);
        self.s_log = s_log;
        self.v_log = v_log;
        self.cursor.reset();
    }

    /// The logged expert's arc length and speed `t` steps into the scenario, extrapolated at
    /// its last speed past the log's end.
    fn log_at(&self, t: usize, dt: f64) -> Option<(f64, f64)> {
        if let (Some(Some(s)), Some(Some(v))) = (self.s_log.get(t), self.v_log.get(t)) {
            return Some((*s, *v));
        }
        let last = (0..self.s_log.len().min(t + 1))
            .rev()
            .find(|&k| self.s_log[k].is_some())?;
        let (s, v) = (self.s_log[last]?, self.v_log[last]?);
        Some((s + v * (t - last) as f64 * dt, v))
    }
}

/// Quintic d(u) on [0, 1] with d(0) = d0, d'(0) = slope0 (per unit u), d''(0) = 0 and zero
/// value, slope and curvature at 1; returns (d, dd/du).
fn return_profile(d0: f64, slope0: f64, u: f64) -> (f64, f64) {
    if u >= 1.0 {
        return (0.0, 0.0);
    }
    let u = u.max(0.0);
    // d = d0 + s0 u + a u^3 + b u^4 + c u^5 with d(1) = d'(1) = d''(1) = 0
    let a = -10.0 * d0 - 6.0 * slope0;
    let b = 15.0 * d0 + 8.0 * slope0;
    let c = -6.0 * d0 - 3.0 * slope0;
    let (u2, u3) = (u * u, u * u * u);
    (
        d0 + slope0 * u + a * u3 + b * u3 * u + c * u3 * u2,
        slope0 + 3.0 * a * u2 + 4.0 * b * u3 + 5.0 * c * u3 * u,
    )
}

impl Planner for ExpertPlanner {
    fn name(&self) -> &str {
        "expert"
    }

    fn reset(&mut self, _world: &World) {
        // rebuilt from the world at the first plan (it needs the vehicle's parameters)
        self.path = Polyline::default();
        self.s_log.clear();
        self.v_log.clear();
        self.cursor.reset();
    }

    fn plan(&mut self, input: &PlannerInput<'_>) -> Result<Plan, PlanError> {
        let world = input.world;
        if self.s_log.len() != world.num_steps || self.path.is_empty() {
            self.prepare(world, input.params);
        }
        if self.path.is_empty() {
            return Err(PlanError::NoRoute);
        }
        let cfg = self.config;
        let dt = world.dt_s;
        let ego = input.ego();
        let pr = self
            .cursor
            .locate_on(&self.path, ego)
            .ok_or(PlanError::NoRoute)?;
        let s0 = pr.s_m;
        let d0 = pr.lateral_m;
        let heading_error = wrap_angle(ego.pose.heading_rad - pr.heading_rad);
        if d0.abs() > cfg.max_offset_m || heading_error.abs() > cfg.max_heading_error_rad {
            return Err(PlanError::Failed(format!(
                "{:.1} m and {:.2} rad off the expert's path: no way back it knows",
                d0.abs(),
                heading_error
            )));
        }
        let v0 = ego.speed_mps.max(0.0);
        // a larger offset returns over a longer stretch: the tracker overshoots a sharp return
        let return_m = (cfg.return_s * v0)
            .max(cfg.min_return_m + cfg.return_m_per_offset_m * d0.abs())
            .clamp(cfg.min_return_m, cfg.max_return_m);
        let slope0 = heading_error.tan() * return_m;

        // longitudinal rollout
        let half_width = 0.5 * input.params.width_m + cfg.corridor_margin_m;
        let front = input.params.front_length_m;
        let mut s = s0;
        let mut v = v0;
        let mut points = Vec::with_capacity(HORIZON_STEPS);
        for k in 1..=HORIZON_STEPS {
            let t = input.step + k;
            let mut accel = cfg.accel_max_mps2;
            if let (Some((s_ref, v_ref)), Some((_, v_next_ref))) =
                (self.log_at(t, dt), self.log_at(t + 1, dt))
            {
                let a_ref = (v_next_ref - v_ref) / dt;
                accel = accel.min(
                    a_ref
                        + cfg.speed_gain_per_s * (v_ref - v)
                        + cfg.progress_gain_per_s2 * (s_ref - s),
                );
            }
            // the nearest agent whose logged box at t is on the path ahead
            let mut leader: Option<(f64, f64)> = None;
            for a in &world.agents {
                let Some(st) = a.state(t.min(world.num_steps - 1)) else {
                    continue;
                };
                let Some(q) = self.path.project_window([st.x_m, st.y_m], s, s + 60.0) else {
                    continue;
                };
                if q.lateral_m.abs() > half_width + 0.5 * a.width_m {
                    continue;
                }
                let gap = q.s_m - 0.5 * a.length_m - (s + front);
                if gap < -0.5 * a.length_m - front {
                    continue;
                }
                let (sn, cs) = q.heading_rad.sin_cos();
                let v_along = st.vx_mps * cs + st.vy_mps * sn;
                if leader.is_none_or(|(g, _)| gap < g) {
                    leader = Some((gap.max(0.0), v_along));
                }
            }
            if leader.is_some() {
                let v_free = v.max(self.log_at(t, dt).map_or(v, |(_, vr)| vr)).max(1.0);
                accel = accel.min(cfg.idm.accel(v, v_free, leader));
            }
            let accel = accel.clamp(-cfg.brake_max_mps2, cfg.accel_max_mps2);
            let v_next = (v + accel * dt).max(0.0);
            s += 0.5 * (v + v_next) * dt;
            v = v_next;
            let (d, dd_du) = return_profile(d0, slope0, (s - s0) / return_m);
            let base = self
                .path
                .pose_at(s)
                .ok_or(PlanError::Failed("expert path ended".into()))?;
            let (sn, cs) = base.heading_rad.sin_cos();
            points.push(TrajectoryPoint {
                x_m: base.x_m - sn * d,
                y_m: base.y_m + cs * d,
                heading_rad: wrap_angle(base.heading_rad + (dd_du / return_m).atan()),
                speed_mps: v,
            });
        }
        Ok(Plan {
            trajectory: Trajectory { dt_s: dt, points },
            candidates: Vec::new(),
            reference: Vec::new(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn return_profile_meets_its_ends() {
        let (d, s) = return_profile(1.5, -0.4, 0.0);
        assert!((d - 1.5).abs() < 1e-12 && (s + 0.4).abs() < 1e-12);
        let (d, s) = return_profile(1.5, -0.4, 1.0 - 1e-9);
        assert!(d.abs() < 1e-6 && s.abs() < 1e-5, "{d} {s}");
        assert_eq!(return_profile(1.5, -0.4, 2.0), (0.0, 0.0));
    }
}
