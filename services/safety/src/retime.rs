//! Jerk-limited retiming of a candidate along its own path: the scoring post-processor's soft
//! engagement.
//!
//! A network's mode starts at whatever acceleration it learned, not at the vehicle's: when the
//! planner takes over a moving vehicle, a mode that brakes from its first point asks the tracker
//! for a step in deceleration, and the driven trajectory breaks nuPlan's comfort bound (4.13
//! m/s^3 on the smoothed longitudinal jerk) in its first second. Measured on the release: 15 of
//! the 20 comfort failures of the dev set's 140 scoring runs, and 3b3570b4 of the real five,
//! peak at t = 0.
//!
//! The retimed trajectory keeps the candidate's path (positions, with its headings interpolated
//! between points) and replaces its timing: a speed profile that starts at the ego's speed and
//! acceleration and follows the candidate's own arc-length profile with the acceleration's rate
//! of change bounded. It lags the candidate by a fraction of a second when the candidate
//! changes its acceleration abruptly, which is why the scoring post-processor applies it only
//! for a short ramp after engagement (see `ScoringConfig::engage_ramp_s`).

use crate::stop::StartState;
use crate::transform::wrap_angle;
use ipc_types::{DT_S, T_F, TRAJ_CH};

/// How the retimed profile follows the candidate's: the distance it lags or leads is closed in
/// this time (s) on top of the speed gap.
const POSITION_GAP_S: f64 = 1.0;
/// The share of the jerk bound the ease-off onto the candidate's speed plans with, so that the
/// speed gap's own change (the candidate braking on) still leaves room within the bound.
const EASE: f64 = 0.7;
/// Substeps of the profile's integration per 0.1-s step.
const SUBSTEPS: usize = 5;

/// Arc length along [start, candidate points]: `s[0]` = 0 at the start, `s[i]` at point i.
fn arc_lengths(start: &StartState, points: &[[f64; TRAJ_CH]; T_F]) -> [f64; T_F + 1] {
    let mut s = [0.0; T_F + 1];
    let (mut x, mut y) = (start.x, start.y);
    for (i, p) in points.iter().enumerate() {
        s[i + 1] = s[i] + (p[0] - x).hypot(p[1] - y);
        (x, y) = (p[0], p[1]);
    }
    s
}

/// The candidate's point at arc length `s` (linear between points, headings along the shorter
/// arc), beyond its end straight on along its last heading.
fn point_at(
    start: &StartState,
    points: &[[f64; TRAJ_CH]; T_F],
    lengths: &[f64; T_F + 1],
    s: f64,
) -> [f64; 3] {
    let node = |i: usize| -> [f64; 3] {
        if i == 0 {
            [start.x, start.y, start.heading]
        } else {
            let p = points[i - 1];
            [p[0], p[1], p[2]]
        }
    };
    // first node at or beyond s
    let i = lengths.partition_point(|&l| l < s);
    if i == 0 {
        return node(0);
    }
    if i > T_F {
        let [x, y, h] = node(T_F);
        let beyond = s - lengths[T_F];
        return [x + beyond * h.cos(), y + beyond * h.sin(), h];
    }
    let (a, b) = (node(i - 1), node(i));
    let seg = lengths[i] - lengths[i - 1];
    let f = if seg > 1e-9 {
        (s - lengths[i - 1]) / seg
    } else {
        1.0
    };
    let h = a[2] + f * wrap_angle(b[2] - a[2]);
    [
        a[0] + f * (b[0] - a[0]),
        a[1] + f * (b[1] - a[1]),
        wrap_angle(h),
    ]
}

/// Writes `points` (map frame, box centre, t = 1..T_F) retimed from `start` with the
/// longitudinal jerk within `jerk_mps3` into `out` (see the module docs). The acceleration
/// starts at the ego's, bounded by `max_decel_mps2` and `max_accel_mps2`; the speed never goes
/// below 0 (a candidate that reverses is followed forward to its path's end, which the rollout
/// then scores like any other).
pub fn retime_jerk_limited(
    start: &StartState,
    points: &[[f64; TRAJ_CH]; T_F],
    jerk_mps3: f64,
    max_accel_mps2: f64,
    max_decel_mps2: f64,
    out: &mut [[f64; TRAJ_CH]; T_F],
) {
    let lengths = arc_lengths(start, points);
    // the candidate's arc length at time t (linear within a step), on at the last step's speed
    // beyond the horizon
    let s_at = |t: f64| -> f64 {
        let k = t / DT_S;
        let i = (k.floor() as usize).min(T_F);
        if i == T_F {
            let v = (lengths[T_F] - lengths[T_F - 1]) / DT_S;
            return lengths[T_F] + v * (t - T_F as f64 * DT_S);
        }
        let f = k - i as f64;
        lengths[i] + f * (lengths[i + 1] - lengths[i])
    };
    let dt = DT_S / SUBSTEPS as f64;
    let mut v = start.v_mps.max(0.0);
    let mut a = start.a_mps2.clamp(-max_decel_mps2, max_accel_mps2);
    let mut s = 0.0;
    let mut t = 0.0;
    for point in out.iter_mut() {
        for _ in 0..SUBSTEPS {
            // the speed aimed at is the candidate's now plus the distance gap closed in
            // POSITION_GAP_S (never below standstill); the acceleration aimed at is the one
            // that can still be brought to 0 at the jerk bound by the time that speed is reached
            // (a = sqrt(2 j |dv|), the comfortable stop's ease-off), so the profile does not
            // overshoot
            let s_ref = s_at(t);
            let v_ref = (s_at(t + dt) - s_ref) / dt;
            let dv = (v_ref + (s_ref - s) / POSITION_GAP_S).max(0.0) - v;
            let target = (dv.signum() * (2.0 * EASE * jerk_mps3 * dv.abs()).sqrt())
                .clamp(-max_decel_mps2, max_accel_mps2);
            a = target.clamp(a - jerk_mps3 * dt, a + jerk_mps3 * dt);
            let v_next = (v + a * dt).max(0.0);
            s += 0.5 * (v + v_next) * dt;
            if v_next == 0.0 && a < 0.0 {
                // standstill: hold, with the deceleration released at the jerk bound
                a = (a + jerk_mps3 * dt).min(0.0);
            }
            v = v_next;
            t += dt;
        }
        let [x, y, h] = point_at(start, points, &lengths, s);
        *point = [x, y, h, v];
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The largest change of the per-step acceleration of published points (speeds from `v0`,
    /// acceleration from `a0`), m/s^3 (the scoring tests' too).
    pub(crate) fn jerk_of(out: &[[f64; TRAJ_CH]; T_F], v0: f64, a0: f64) -> f64 {
        let (mut pv, mut pa, mut worst) = (v0, a0, 0.0f64);
        for p in out {
            let a = (p[3] - pv) / DT_S;
            worst = worst.max(((a - pa) / DT_S).abs());
            (pv, pa) = (p[3], a);
        }
        worst
    }

    /// A straight candidate along +x from the origin: speeds `v(t)` integrated.
    fn straight(v: impl Fn(f64) -> f64) -> [[f64; TRAJ_CH]; T_F] {
        let mut out = [[0.0; TRAJ_CH]; T_F];
        let mut x = 0.0;
        for (i, p) in out.iter_mut().enumerate() {
            let t = (i + 1) as f64 * DT_S;
            x += v(t - 0.5 * DT_S) * DT_S;
            *p = [x, 0.0, 0.0, v(t)];
        }
        out
    }

    fn start(v: f64, a: f64) -> StartState {
        StartState {
            x: 0.0,
            y: 0.0,
            heading: 0.0,
            v_mps: v,
            a_mps2: a,
        }
    }

    #[test]
    fn an_abrupt_braking_onset_is_spread_within_the_jerk_bound_and_reaches_the_same_speed() {
        // the candidate brakes at 2.5 m/s^2 from its first point, from 8 m/s to 3 m/s
        let cand = straight(|t| (8.0 - 2.5 * t).max(3.0));
        assert!(
            jerk_of(&cand, 8.0, 0.0) > 20.0,
            "the candidate's onset is a step"
        );
        let mut out = [[0.0; TRAJ_CH]; T_F];
        retime_jerk_limited(&start(8.0, 0.0), &cand, 2.5, 2.0, 4.0, &mut out);
        let j = jerk_of(&out, 8.0, 0.0);
        assert!(j <= 2.5 + 1e-6, "retimed jerk {j}");
        // it settles on the candidate's speed and near its position, on its path
        let (vf, xf) = (out[T_F - 1][3], out[T_F - 1][0]);
        assert!((vf - 3.0).abs() < 0.2, "final speed {vf}");
        assert!(
            (xf - cand[T_F - 1][0]).abs() < 2.0,
            "{xf} against {}",
            cand[T_F - 1][0]
        );
        for p in &out {
            assert!(p[3] >= 0.0 && p[1].abs() < 1e-9);
        }
    }

    #[test]
    fn a_smooth_candidate_is_followed_closely() {
        let cand = straight(|_| 6.0);
        let mut out = [[0.0; TRAJ_CH]; T_F];
        retime_jerk_limited(&start(6.0, 0.0), &cand, 2.5, 2.0, 4.0, &mut out);
        for (o, c) in out.iter().zip(&cand) {
            assert!((o[0] - c[0]).abs() < 0.05, "{} against {}", o[0], c[0]);
            assert!((o[3] - 6.0).abs() < 0.05);
        }
    }

    #[test]
    fn a_stop_eases_into_standstill_on_the_candidates_path() {
        // a candidate that stops within 2 s and stays
        let cand = straight(|t| (4.0 - 2.0 * t).max(0.0));
        let end = cand[T_F - 1][0];
        let mut out = [[0.0; TRAJ_CH]; T_F];
        retime_jerk_limited(&start(4.0, 0.0), &cand, 2.5, 2.0, 4.0, &mut out);
        assert_eq!(out[T_F - 1][3], 0.0, "not stopped");
        // from a = 0 at 2.5 m/s^3 (at most 4 m/s^2) the shortest stop from 4 m/s is a triangle
        // of 2.53 s to a peak of 3.16 m/s^2: 5.06 m, 1.06 m beyond the candidate's 4 m
        let overshoot = out[T_F - 1][0] - end;
        assert!(
            (1.0..1.5).contains(&overshoot),
            "stops {overshoot} m beyond the candidate's stop"
        );
        for w in out.windows(2) {
            assert!(w[1][0] >= w[0][0] - 1e-9, "backwards");
        }
        let j = jerk_of(&out, 4.0, 0.0);
        assert!(j <= 2.5 + 1e-6, "a jolt into the standstill: {j}");
    }

    #[test]
    fn a_turning_path_keeps_its_shape_and_headings() {
        // a quarter circle of radius 20 m at 5 m/s
        let r = 20.0;
        let mut cand = [[0.0; TRAJ_CH]; T_F];
        for (i, p) in cand.iter_mut().enumerate() {
            let th = 5.0 * (i + 1) as f64 * DT_S / r;
            *p = [r * th.sin(), r * (1.0 - th.cos()), wrap_angle(th), 5.0];
        }
        let mut out = [[0.0; TRAJ_CH]; T_F];
        retime_jerk_limited(&start(5.0, 0.0), &cand, 2.5, 2.0, 4.0, &mut out);
        for p in &out {
            let radius = p[0].hypot(p[1] - r);
            assert!((radius - r).abs() < 0.05, "off the arc: {radius}");
            let th = p[0].atan2(r - p[1]);
            assert!(
                wrap_angle(p[2] - th).abs() < 0.02,
                "heading {} at {th}",
                p[2]
            );
        }
    }
}
