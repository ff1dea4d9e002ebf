//! Kinematic validity of a candidate: is it something a car can drive?
//!
//! Hard limits, like Autoware's planning validator: they refuse implausible trajectories (a
//! network's nonsense), not uncomfortable ones; comfort is scored elsewhere (nuPlan's comfort
//! thresholds are tighter: longitudinal acceleration in [-4.05, 2.40] m/s^2, lateral 4.89 m/s^2,
//! yaw rate 0.95 rad/s, longitudinal jerk 4.13 m/s^3). Derivatives are finite differences at
//! the trajectory's 0.1 s step, starting from the ego's current pose (the ego-frame origin,
//! heading 0) and, when known, its current speed.

use crate::transform::wrap_angle;
use ipc_types::{DT_S, T_F};

/// The limits a candidate must stay within. Defaults are documented per field.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KinematicLimits {
    /// 40 m/s (144 km/h): above any road's limit here.
    pub max_speed_mps: f64,
    /// -0.5 m/s: no reversing beyond regression noise (the planner drives forward).
    pub min_speed_mps: f64,
    /// 4.0 m/s^2: a strong car's full-throttle acceleration.
    pub max_lon_accel_mps2: f64,
    /// -8.0 m/s^2: full braking on dry asphalt (Autoware's validator allows -9.8).
    pub min_lon_accel_mps2: f64,
    /// 6.0 m/s^2: lateral acceleration v * yaw rate, near the tyres' limit.
    pub max_lat_accel_mps2: f64,
    /// 1.2 rad/s: a tight turn at walking pace.
    pub max_yaw_rate_radps: f64,
    /// 0.3 1/m: a 3.3 m turning radius, tighter than a car's lock.
    pub max_curvature_1pm: f64,
    /// 15 m/s^3, on accelerations averaged over 0.3 s (finite differences at 10 Hz are noisy).
    pub max_jerk_mps3: f64,
    /// 3 m/s: the speed channel must agree with the distance the points move.
    pub max_speed_mismatch_mps: f64,
    /// Curvature is checked only where a step moves at least this far (0.2 m): near standstill
    /// heading noise over millimetres is not curvature.
    pub min_step_for_curvature_m: f64,
    /// 2.0 rad/s of front-wheel steering rate, from the curvature through a bicycle of
    /// `wheel_base_m` (Autoware's trajectory checker bounds it too; its default is looser).
    pub max_steering_rate_radps: f64,
    /// 3.089 m: nuPlan's Pacifica, the simulator's ego.
    pub wheel_base_m: f64,
}

impl Default for KinematicLimits {
    fn default() -> Self {
        KinematicLimits {
            max_speed_mps: 40.0,
            min_speed_mps: -0.5,
            max_lon_accel_mps2: 4.0,
            min_lon_accel_mps2: -8.0,
            max_lat_accel_mps2: 6.0,
            max_yaw_rate_radps: 1.2,
            max_curvature_1pm: 0.3,
            max_jerk_mps3: 15.0,
            max_speed_mismatch_mps: 3.0,
            min_step_for_curvature_m: 0.2,
            max_steering_rate_radps: 2.0,
            wheel_base_m: kinematics::VehicleParams::pacifica().wheel_base_m,
        }
    }
}

impl KinematicLimits {
    /// Checks every limit lies in a range a car can mean (`[safety.limits]` of planner.toml).
    pub fn validate(&self) -> Result<(), &'static str> {
        // (value, low, high, low included, the message)
        let ranges: [(f64, f64, f64, bool, &'static str); 12] = [
            (
                self.max_speed_mps,
                0.0,
                70.0,
                false,
                "max_speed_mps must be in (0, 70] m/s",
            ),
            (
                self.min_speed_mps,
                -5.0,
                0.0,
                true,
                "min_speed_mps must be in [-5, 0] m/s",
            ),
            (
                self.max_lon_accel_mps2,
                0.0,
                10.0,
                false,
                "max_lon_accel_mps2 must be in (0, 10] m/s^2",
            ),
            (
                -self.min_lon_accel_mps2,
                0.0,
                15.0,
                false,
                "min_lon_accel_mps2 must be in [-15, 0) m/s^2",
            ),
            (
                self.max_lat_accel_mps2,
                0.0,
                15.0,
                false,
                "max_lat_accel_mps2 must be in (0, 15] m/s^2",
            ),
            (
                self.max_yaw_rate_radps,
                0.0,
                5.0,
                false,
                "max_yaw_rate_radps must be in (0, 5] rad/s",
            ),
            (
                self.max_curvature_1pm,
                0.0,
                2.0,
                false,
                "max_curvature_1pm must be in (0, 2] 1/m",
            ),
            (
                self.max_jerk_mps3,
                0.0,
                100.0,
                false,
                "max_jerk_mps3 must be in (0, 100] m/s^3",
            ),
            (
                self.max_speed_mismatch_mps,
                0.0,
                20.0,
                false,
                "max_speed_mismatch_mps must be in (0, 20] m/s",
            ),
            (
                self.min_step_for_curvature_m,
                0.0,
                5.0,
                true,
                "min_step_for_curvature_m must be in [0, 5] m",
            ),
            (
                self.max_steering_rate_radps,
                0.0,
                10.0,
                false,
                "max_steering_rate_radps must be in (0, 10] rad/s",
            ),
            (
                self.wheel_base_m,
                0.0,
                10.0,
                false,
                "wheel_base_m must be in (0, 10] m",
            ),
        ];
        for (value, low, high, low_included, problem) in ranges {
            let above = if low_included {
                value >= low
            } else {
                value > low
            };
            // NaN fails both comparisons
            if !(above && value <= high) {
                return Err(problem);
            }
        }
        Ok(())
    }
}

/// Which limit a candidate broke.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Limit {
    NonFinite,
    Speed,
    LonAccel,
    Jerk,
    YawRate,
    Curvature,
    LatAccel,
    SpeedMismatch,
    SteeringRate,
}

/// The first limit a candidate broke, at which step (0 = the first point, 0.1 s ahead).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{limit:?} at step {step}: {value}")]
pub struct Violation {
    pub limit: Limit,
    pub step: u16,
    pub value: f64,
}

impl Violation {
    /// The [`ipc_types::reason`] bit of this violation.
    pub fn reason(&self) -> u32 {
        match self.limit {
            Limit::NonFinite => ipc_types::reason::NON_FINITE,
            _ => ipc_types::reason::KINEMATIC_LIMIT,
        }
    }
}

/// Checks one candidate (ego frame, `[t][x, y, heading, v]`) against `limits`. `v0_mps` is the
/// ego's current speed when the stage knows it; without it the first step's acceleration is
/// not checked.
pub fn check_candidate(
    points: &[[f32; 4]; T_F],
    v0_mps: Option<f64>,
    limits: &KinematicLimits,
) -> Result<(), Violation> {
    let fail = |limit, step: usize, value: f64| Violation {
        limit,
        step: step as u16,
        value,
    };
    let dt = DT_S;
    if let Some(t) = points.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
        return Err(fail(Limit::NonFinite, t, f64::NAN));
    }
    let mut accel = [0.0f64; T_F];
    let (mut px, mut py, mut ph) = (0.0f64, 0.0f64, 0.0f64);
    let mut pv = v0_mps.unwrap_or(f64::from(points[0][3]));
    // steering angle of the previous step where the curvature was measurable
    let mut prev_steer: Option<f64> = None;
    for (t, p) in points.iter().enumerate() {
        let [x, y, h, v] = p.map(f64::from);
        if !(limits.min_speed_mps..=limits.max_speed_mps).contains(&v) {
            return Err(fail(Limit::Speed, t, v));
        }
        let ds = (x - px).hypot(y - py);
        let mismatch = ds / dt - 0.5 * (v + pv).abs();
        if mismatch.abs() > limits.max_speed_mismatch_mps {
            return Err(fail(Limit::SpeedMismatch, t, mismatch));
        }
        let a = (v - pv) / dt;
        accel[t] = a;
        if (t > 0 || v0_mps.is_some())
            && !(limits.min_lon_accel_mps2..=limits.max_lon_accel_mps2).contains(&a)
        {
            return Err(fail(Limit::LonAccel, t, a));
        }
        let dh = wrap_angle(h - ph);
        let yaw_rate = dh / dt;
        if yaw_rate.abs() > limits.max_yaw_rate_radps {
            return Err(fail(Limit::YawRate, t, yaw_rate));
        }
        if ds >= limits.min_step_for_curvature_m {
            let kappa = dh / ds;
            if kappa.abs() > limits.max_curvature_1pm {
                return Err(fail(Limit::Curvature, t, kappa));
            }
            let steer = (limits.wheel_base_m * kappa).atan();
            if let Some(ps) = prev_steer {
                let rate = (steer - ps) / dt;
                if rate.abs() > limits.max_steering_rate_radps {
                    return Err(fail(Limit::SteeringRate, t, rate));
                }
            }
            prev_steer = Some(steer);
        } else {
            prev_steer = None;
        }
        let lat = v * yaw_rate;
        if lat.abs() > limits.max_lat_accel_mps2 {
            return Err(fail(Limit::LatAccel, t, lat));
        }
        (px, py, ph, pv) = (x, y, h, v);
    }
    // Jerk on 3-step moving averages of the acceleration; the first step's acceleration takes
    // part only when it was measured from a known current speed.
    let first = if v0_mps.is_some() { 0 } else { 1 };
    let mut prev_mean: Option<f64> = None;
    for t in (first + 2)..T_F {
        let mean = (accel[t - 2] + accel[t - 1] + accel[t]) / 3.0;
        if let Some(pm) = prev_mean {
            let jerk = (mean - pm) / dt;
            if jerk.abs() > limits.max_jerk_mps3 {
                return Err(fail(Limit::Jerk, t, jerk));
            }
        }
        prev_mean = Some(mean);
    }
    Ok(())
}

/// A straight constant-speed or constant-acceleration trajectory, for tests of every module.
#[cfg(test)]
pub(crate) fn straight(v0: f64, accel: f64) -> [[f32; 4]; T_F] {
    let mut pts = [[0.0f32; 4]; T_F];
    for (t, p) in pts.iter_mut().enumerate() {
        let time = (t + 1) as f64 * DT_S;
        let v = (v0 + accel * time).max(0.0);
        let s = if accel < 0.0 && v == 0.0 {
            v0 * v0 / (-2.0 * accel)
        } else {
            v0 * time + 0.5 * accel * time * time
        };
        *p = [s as f32, 0.0, 0.0, v as f32];
    }
    pts
}

/// The frame and candidates the post-processors' tests share.
#[cfg(test)]
pub(crate) mod tests_fixtures {
    use super::straight;
    use ipc_types::prelude::*;

    /// Frame 1: the ego at the origin heading +x at 10 m/s on a straight 3.5 m lane along x
    /// (speed limit 15 m/s), no agents.
    pub(crate) fn frame() -> Box<PerceptionFrame> {
        let mut f = PerceptionFrame::boxed_zeroed();
        f.header.contract_hash = contract_hash();
        f.header.frame_id = 1;
        f.ego.history_valid = [1; T_H];
        f.ego.history[T_H - 1] = MapState {
            x: 0.0,
            y: 0.0,
            heading: 0.0,
            vx: 10.0,
            vy: 0.0,
        };
        f.lane_count = 1;
        let lane = &mut f.lanes[0];
        lane.centerline.count = 2;
        lane.centerline.points[..2].copy_from_slice(&[[-20.0, 0.0], [300.0, 0.0]]);
        lane.left_boundary.count = 2;
        lane.left_boundary.points[..2].copy_from_slice(&[[-20.0, 1.75], [300.0, 1.75]]);
        lane.right_boundary.count = 2;
        lane.right_boundary.points[..2].copy_from_slice(&[[-20.0, -1.75], [300.0, -1.75]]);
        lane.has_speed_limit = 1;
        lane.speed_limit_mps = 15.0;
        f
    }

    /// 10 m/s on a 100 m radius left curve from the origin: out of a 3.5 m lane within 2 s.
    pub(crate) fn left_curve_100m() -> [[f32; 4]; T_F] {
        let mut pts = [[0.0f32; 4]; T_F];
        for (t, p) in pts.iter_mut().enumerate() {
            let th = 0.1 * (t + 1) as f64 * DT_S;
            *p = [
                (100.0 * th.sin()) as f32,
                (100.0 * (1.0 - th.cos())) as f32,
                th as f32,
                10.0,
            ];
        }
        pts
    }

    /// Candidates of frame 1: candidate 0 (p = 0.6) cruises at 10 m/s; candidate 1 (p = 0.3)
    /// brakes to a stop at 3 m/s^2 (after 16.7 m); the rest cruise with tiny probabilities.
    pub(crate) fn candidates() -> Box<PlanCandidates> {
        let mut c = PlanCandidates::boxed_zeroed();
        c.header.contract_hash = contract_hash();
        c.header.frame_id = 1;
        c.candidate_count = K_A as u32;
        for k in 0..K_A {
            c.trajectories[k] = straight(10.0, 0.0);
            c.probabilities[k] = 0.1 / (K_A - 2) as f32;
        }
        c.trajectories[1] = straight(10.0, -3.0);
        c.probabilities[0] = 0.6;
        c.probabilities[1] = 0.3;
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> KinematicLimits {
        KinematicLimits::default()
    }

    #[test]
    fn a_plain_cruise_passes() {
        assert_eq!(
            check_candidate(&straight(10.0, 0.0), Some(10.0), &limits()),
            Ok(())
        );
        assert_eq!(
            check_candidate(&straight(10.0, -2.0), Some(10.0), &limits()),
            Ok(())
        );
    }

    #[test]
    fn a_gentle_curve_passes() {
        // 10 m/s on a 50 m radius: yaw rate 0.2 rad/s, lateral acceleration 2 m/s^2
        let mut pts = [[0.0f32; 4]; T_F];
        for (t, p) in pts.iter_mut().enumerate() {
            let th = 0.2 * (t + 1) as f64 * DT_S;
            *p = [
                (50.0 * th.sin()) as f32,
                (50.0 * (1.0 - th.cos())) as f32,
                th as f32,
                10.0,
            ];
        }
        assert_eq!(check_candidate(&pts, Some(10.0), &limits()), Ok(()));
    }

    #[test]
    fn nan_is_non_finite() {
        let mut pts = straight(5.0, 0.0);
        pts[40][1] = f32::NAN;
        let v = check_candidate(&pts, None, &limits()).expect_err("NaN");
        assert_eq!((v.limit, v.step), (Limit::NonFinite, 40));
        assert_eq!(v.reason(), ipc_types::reason::NON_FINITE);
    }

    #[test]
    fn overspeed_is_refused() {
        let v = check_candidate(&straight(45.0, 0.0), Some(45.0), &limits()).expect_err("fast");
        assert_eq!(v.limit, Limit::Speed);
        assert_eq!(v.reason(), ipc_types::reason::KINEMATIC_LIMIT);
    }

    #[test]
    fn hard_braking_beyond_the_limit_is_refused() {
        let v = check_candidate(&straight(20.0, -9.5), Some(20.0), &limits()).expect_err("brake");
        assert_eq!(v.limit, Limit::LonAccel);
    }

    #[test]
    fn a_jump_from_the_current_speed_is_refused_only_when_it_is_known() {
        // the plan cruises at 10 m/s but the ego drives 2 m/s now: +80 m/s^2 at the first step
        let pts = straight(10.0, 0.0);
        let v = check_candidate(&pts, Some(2.0), &limits()).expect_err("jump");
        // the positions move 1 m per step while the mean speed is 6 m/s: speed mismatch first
        assert_eq!((v.limit, v.step), (Limit::SpeedMismatch, 0));
        assert_eq!(check_candidate(&pts, None, &limits()), Ok(()));
    }

    #[test]
    fn speed_channel_must_match_motion() {
        let mut pts = straight(10.0, 0.0);
        for p in &mut pts {
            p[3] = 20.0; // says 20 m/s, moves 10 m/s
        }
        let v = check_candidate(&pts, None, &limits()).expect_err("mismatch");
        assert_eq!(v.limit, Limit::SpeedMismatch);
    }

    #[test]
    fn a_sharp_turn_at_speed_is_refused() {
        // 15 m/s with heading turning 0.6 rad/s: lateral acceleration 9 m/s^2
        let mut pts = [[0.0f32; 4]; T_F];
        let r = 15.0 / 0.6;
        for (t, p) in pts.iter_mut().enumerate() {
            let th = 0.6 * (t + 1) as f64 * DT_S;
            *p = [
                (r * th.sin()) as f32,
                (r * (1.0 - th.cos())) as f32,
                th as f32,
                15.0,
            ];
        }
        let v = check_candidate(&pts, Some(15.0), &limits()).expect_err("lateral");
        assert_eq!(v.limit, Limit::LatAccel);
    }

    #[test]
    fn heading_spin_is_a_yaw_rate_violation() {
        let mut pts = straight(5.0, 0.0);
        pts[10][2] = 1.0; // 1 rad in 0.1 s
        let v = check_candidate(&pts, Some(5.0), &limits()).expect_err("spin");
        assert_eq!((v.limit, v.step), (Limit::YawRate, 10));
    }

    #[test]
    fn tight_curvature_at_low_speed_is_refused() {
        // 3 m/s, heading 0.1 rad per 0.3 m step: curvature 0.33 1/m, yaw rate 1.0 rad/s
        let mut pts = [[0.0f32; 4]; T_F];
        let (mut x, mut y, mut h) = (0.0f64, 0.0f64, 0.0f64);
        for p in pts.iter_mut() {
            h += 0.1;
            x += 0.3 * h.cos();
            y += 0.3 * h.sin();
            *p = [x as f32, y as f32, wrap_angle(h) as f32, 3.0];
        }
        let v = check_candidate(&pts, Some(3.0), &limits()).expect_err("tight");
        assert_eq!(v.limit, Limit::Curvature);
    }

    #[test]
    fn a_steering_flick_is_refused() {
        // 5 m/s straight, then a 0.04 rad heading step over 0.5 m: curvature 0.08 1/m, yaw
        // rate 0.4 rad/s, lateral 2 m/s^2 (all fine), but the wheels would have to turn
        // atan(3.089 * 0.08) = 0.24 rad within 0.1 s
        let mut pts = straight(5.0, 0.0);
        for p in pts.iter_mut().skip(20) {
            p[2] = 0.04;
        }
        let v = check_candidate(&pts, Some(5.0), &limits()).expect_err("flick");
        assert_eq!((v.limit, v.step), (Limit::SteeringRate, 20));
    }

    #[test]
    fn oscillating_speed_is_jerk() {
        // speed alternating +-0.5 m/s around 10 every 0.3 s: accelerations +-5 m/s^2 flip
        let mut pts = [[0.0f32; 4]; T_F];
        let mut s = 0.0f64;
        let mut prev_v = 10.0;
        for (t, p) in pts.iter_mut().enumerate() {
            let v = if (t / 3) % 2 == 0 { 10.0 } else { 10.3 };
            s += 0.5 * (v + prev_v) * DT_S;
            prev_v = v;
            *p = [s as f32, 0.0, 0.0, v as f32];
        }
        let v = check_candidate(&pts, Some(10.0), &limits()).expect_err("jerky");
        assert_eq!(v.limit, Limit::Jerk);
    }
}
