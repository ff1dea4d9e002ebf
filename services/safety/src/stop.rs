//! The comfortable stop: decelerate along a path (the last plan's, else straight ahead) with
//! deceleration and jerk inside nuPlan's comfort limits.

use crate::transform::wrap_angle;
use ipc_types::{DT_S, T_F};

/// nuPlan's comfort bounds the stop must respect: longitudinal deceleration 4.05 m/s^2 and
/// longitudinal jerk 4.13 m/s^3.
pub const NUPLAN_MAX_DECEL_MPS2: f64 = -kinematics::nuplan::MIN_LON_ACCEL_MPS2;
pub const NUPLAN_MAX_JERK_MPS3: f64 = kinematics::nuplan::MAX_ABS_LON_JERK_MPS3;

/// How hard the comfortable stop brakes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StopProfile {
    /// Steady deceleration, m/s^2 (default 3.0: firm, well inside nuPlan's 4.05).
    pub decel_mps2: f64,
    /// Jerk bound, m/s^3, for the onset and the release at standstill (default 2.0, inside 4.13).
    pub jerk_mps3: f64,
    /// The last plan's path is followed only when the start is this close to it (default 2 m);
    /// farther away the stop goes straight ahead.
    pub max_path_offset_m: f64,
}

impl Default for StopProfile {
    fn default() -> Self {
        StopProfile {
            decel_mps2: 3.0,
            jerk_mps3: 2.0,
            max_path_offset_m: 2.0,
        }
    }
}

impl StopProfile {
    /// Checks the profile against nuPlan's comfort bounds.
    pub fn validate(&self) -> Result<(), &'static str> {
        if !(self.decel_mps2 > 0.0 && self.decel_mps2 <= NUPLAN_MAX_DECEL_MPS2) {
            return Err("stop deceleration must be in (0, 4.05] m/s^2");
        }
        if !(self.jerk_mps3 > 0.0 && self.jerk_mps3 <= NUPLAN_MAX_JERK_MPS3) {
            return Err("stop jerk must be in (0, 4.13] m/s^3");
        }
        if self.max_path_offset_m.is_nan() || self.max_path_offset_m < 0.0 {
            return Err("max_path_offset_m must be >= 0");
        }
        Ok(())
    }
}

/// Where the stop starts: the ego's pose in the map frame, its speed along the heading and its
/// longitudinal acceleration.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StartState {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub v_mps: f64,
    pub a_mps2: f64,
}

/// A path to brake along: [start, then the path's points ahead of it], straight beyond its end.
struct PathWalk<'a> {
    start: (f64, f64, f64),
    points: &'a [[f64; 4]],
}

impl PathWalk<'_> {
    /// Position and heading at arc length `s` from the start.
    fn at(&self, s: f64) -> (f64, f64, f64) {
        let (mut x0, mut y0, mut h) = self.start;
        let mut left = s;
        for p in self.points {
            let (dx, dy) = (p[0] - x0, p[1] - y0);
            let len = dx.hypot(dy);
            if len > 1e-9 {
                h = dy.atan2(dx);
                if left <= len {
                    let f = left / len;
                    return (x0 + f * dx, y0 + f * dy, h);
                }
                left -= len;
            }
            (x0, y0) = (p[0], p[1]);
        }
        (x0 + left * h.cos(), y0 + left * h.sin(), h)
    }
}

fn path_ahead<'a>(
    start: &StartState,
    path: Option<&'a [[f64; 4]]>,
    max_offset_m: f64,
) -> &'a [[f64; 4]] {
    let Some(path) = path.filter(|p| !p.is_empty()) else {
        return &[];
    };
    let d = |p: &[f64; 4]| (p[0] - start.x).hypot(p[1] - start.y);
    let mut nearest = 0;
    for (i, p) in path.iter().enumerate() {
        if d(p) < d(&path[nearest]) {
            nearest = i;
        }
    }
    if d(&path[nearest]) > max_offset_m {
        return &[];
    }
    let (c, s) = (start.heading.cos(), start.heading.sin());
    let ahead = path[nearest..]
        .iter()
        .position(|p| (p[0] - start.x) * c + (p[1] - start.y) * s > 1e-6)
        .map_or(path.len(), |j| nearest + j);
    &path[ahead..]
}

/// Writes a comfortable stop from `start` into `out` (map frame, t = 1..T_F at 0.1 s): the
/// deceleration ramps to `profile.decel_mps2` at the jerk bound, and eases off before
/// standstill (a = -sqrt(2 j v)), so the car stops without a jolt. It follows `path` (the last
/// plan's points, map frame) when the start is within `max_path_offset_m` of it, else drives
/// straight along the start heading. A start that is accelerating first has its acceleration
/// brought down at the same jerk bound.
pub fn comfortable_stop(
    start: &StartState,
    path: Option<&[[f64; 4]]>,
    profile: &StopProfile,
    out: &mut [[f64; 4]; T_F],
) {
    const SUBSTEPS: usize = 10;
    let walk = PathWalk {
        start: (start.x, start.y, start.heading),
        points: path_ahead(start, path, profile.max_path_offset_m),
    };
    let dt = DT_S / SUBSTEPS as f64;
    let j = profile.jerk_mps3;
    let mut v = start.v_mps.max(0.0);
    let mut a = start.a_mps2.clamp(-profile.decel_mps2, profile.decel_mps2);
    let mut s = 0.0;
    for point in out.iter_mut() {
        for _ in 0..SUBSTEPS {
            let target = if v > 0.0 {
                -(profile.decel_mps2.min((2.0 * j * v).sqrt()))
            } else {
                0.0
            };
            a = target.clamp(a - j * dt, a + j * dt);
            let v_next = (v + a * dt).max(0.0);
            s += 0.5 * (v + v_next) * dt;
            v = v_next;
            if v == 0.0 {
                // standstill: the ease-off has already brought |a| near 0, so this is no jolt
                a = 0.0;
            }
        }
        let (x, y, h) = walk.at(s);
        *point = [x, y, wrap_angle(h), v];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn accel_and_jerk(out: &[[f64; 4]; T_F], v0: f64) -> (f64, f64) {
        let mut max_decel: f64 = 0.0;
        let mut max_jerk: f64 = 0.0;
        let mut pv = v0;
        let mut pa: Option<f64> = None;
        for p in out {
            let a = (p[3] - pv) / DT_S;
            max_decel = max_decel.max(-a);
            if let Some(pa) = pa {
                max_jerk = max_jerk.max(((a - pa) / DT_S).abs());
            }
            pa = Some(a);
            pv = p[3];
        }
        (max_decel, max_jerk)
    }

    #[test]
    fn stops_within_nuplan_comfort_straight_ahead() {
        let start = StartState {
            x: 100.0,
            y: 50.0,
            heading: std::f64::consts::FRAC_PI_2,
            v_mps: 10.0,
            a_mps2: 0.0,
        };
        let mut out = [[0.0; 4]; T_F];
        comfortable_stop(&start, None, &StopProfile::default(), &mut out);
        assert_eq!(out[T_F - 1][3], 0.0, "not stopped after 8 s");
        let (decel, jerk) = accel_and_jerk(&out, 10.0);
        assert!(decel <= 3.0 + 1e-9 && decel > 2.5, "deceleration {decel}");
        assert!(jerk <= NUPLAN_MAX_JERK_MPS3, "jerk {jerk}");
        // straight up the +y axis, never backwards
        for w in out.windows(2) {
            assert!(w[1][1] >= w[0][1]);
            assert!((w[1][0] - 100.0).abs() < 1e-9);
        }
        // distance: more than v^2 / (2 a) (the ramps), less than at half the deceleration
        let d = out[T_F - 1][1] - 50.0;
        assert!(d > 100.0 / 6.0 && d < 100.0 / 3.0, "stopping distance {d}");
    }

    #[test]
    fn follows_the_last_plan_around_a_curve() {
        // a quarter circle of radius 20 m, starting at the origin heading +x
        let mut path = [[0.0; 4]; 40];
        for (i, p) in path.iter_mut().enumerate() {
            let th = (i + 1) as f64 * 0.04;
            *p = [20.0 * th.sin(), 20.0 * (1.0 - th.cos()), th, 8.0];
        }
        let start = StartState {
            v_mps: 8.0,
            ..Default::default()
        };
        let mut out = [[0.0; 4]; T_F];
        comfortable_stop(&start, Some(&path), &StopProfile::default(), &mut out);
        let end = out[T_F - 1];
        // every point lies on the circle (chords of 0.8 m: within 5 mm)
        for p in &out {
            let r = (p[0].powi(2) + (p[1] - 20.0).powi(2)).sqrt();
            assert!((r - 20.0).abs() < 0.01, "off the path: r = {r}");
        }
        assert!(end[2] > 0.3, "heading did not follow the curve: {}", end[2]);
        assert_eq!(end[3], 0.0);
    }

    #[test]
    fn ignores_a_path_far_from_the_start() {
        let path = [[50.0, 50.0, 0.0, 5.0]; 10];
        let start = StartState {
            v_mps: 5.0,
            ..Default::default()
        };
        let mut out = [[0.0; 4]; T_F];
        comfortable_stop(&start, Some(&path), &StopProfile::default(), &mut out);
        assert!(out.iter().all(|p| p[1] == 0.0 && p[2] == 0.0));
    }

    #[test]
    fn from_standstill_stays_put() {
        let start = StartState {
            x: 1.0,
            y: 2.0,
            heading: 0.3,
            ..Default::default()
        };
        let mut out = [[0.0; 4]; T_F];
        comfortable_stop(&start, None, &StopProfile::default(), &mut out);
        assert!(out.iter().all(|p| *p == [1.0, 2.0, 0.3, 0.0]));
    }

    #[test]
    fn an_accelerating_start_is_brought_down_at_the_jerk_bound() {
        let start = StartState {
            v_mps: 15.0,
            a_mps2: 2.0,
            ..Default::default()
        };
        let mut out = [[0.0; 4]; T_F];
        comfortable_stop(&start, None, &StopProfile::default(), &mut out);
        let (_, jerk) = accel_and_jerk(&out, 15.0);
        assert!(jerk <= NUPLAN_MAX_JERK_MPS3, "jerk {jerk}");
        assert!(out[T_F - 1][3] < 1.0);
    }

    #[test]
    fn profiles_outside_comfort_are_rejected() {
        let hard = StopProfile {
            decel_mps2: 5.0,
            ..Default::default()
        };
        assert!(hard.validate().is_err());
        assert!(StopProfile::default().validate().is_ok());
    }
}
