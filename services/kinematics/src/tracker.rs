//! Trajectories, and nuPlan's two-stage LQR tracker (`LQRTracker`): a longitudinal speed LQR
//! towards the reference speed one tracking horizon ahead, then a lateral LQR on the
//! linearised, time-varying error dynamics (lateral error, heading error, steering angle) over
//! the same horizon, both solved as one-step problems; a P controller near standstill.

use crate::geometry::{Pose2, wrap_angle};
use crate::vehicle::{Command, EgoState, KinematicBicycle, VehicleParams};
use serde::{Deserialize, Serialize};

/// One planned state: rear-axle pose in the map frame and speed.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TrajectoryPoint {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub speed_mps: f64,
}

impl TrajectoryPoint {
    pub fn pose(&self) -> Pose2 {
        Pose2::new(self.x_m, self.y_m, self.heading_rad)
    }

    /// The rear-axle point the tracker follows for a box-centre plan point `[x, y, heading,
    /// speed]` (map frame; the pipeline's reference point, see
    /// [`VehicleParams::rear_axle_from_center`]). The speed is kept as given: the tracker
    /// estimates its own speed profile from the poses.
    pub fn from_center(center: [f64; 4], params: &VehicleParams) -> Self {
        let r = params.rear_axle_from_center(Pose2::new(center[0], center[1], center[2]));
        Self {
            x_m: r.x_m,
            y_m: r.y_m,
            heading_rad: r.heading_rad,
            speed_mps: center[3],
        }
    }
}

/// A planned trajectory in the map frame. `points[k]` is the rear-axle state `(k + 1) * dt_s`
/// after the planning step (the current state is not repeated): 80 points at 0.1 s for the
/// planners here, as the model's T_F.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Trajectory {
    pub dt_s: f64,
    pub points: Vec<TrajectoryPoint>,
}

impl Trajectory {
    pub fn horizon_s(&self) -> f64 {
        self.dt_s * self.points.len() as f64
    }
}

/// Why a trajectory cannot be tracked.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TrackError {
    #[error("trajectory has {0} points; at least 2 are needed")]
    TooShort(usize),
    #[error("trajectory dt_s {0} is not a positive number")]
    BadTimeStep(f64),
    #[error("trajectory point {0} is not finite")]
    NotFinite(usize),
}

/// nuPlan's LQR tracker configuration (`lqr_tracker.yaml`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LqrConfig {
    pub q_longitudinal: f64,
    pub r_longitudinal: f64,
    /// Weights on lateral error, heading error, steering angle.
    pub q_lateral: [f64; 3],
    pub r_lateral: f64,
    pub discretization_time_s: f64,
    pub tracking_horizon: usize,
    pub jerk_penalty: f64,
    pub curvature_rate_penalty: f64,
    pub stopping_proportional_gain: f64,
    pub stopping_velocity_mps: f64,
}

impl Default for LqrConfig {
    fn default() -> Self {
        Self {
            q_longitudinal: 10.0,
            r_longitudinal: 1.0,
            q_lateral: [1.0, 10.0, 0.0],
            r_lateral: 1.0,
            discretization_time_s: 0.1,
            tracking_horizon: 10,
            jerk_penalty: 1e-4,
            curvature_rate_penalty: 1e-2,
            stopping_proportional_gain: 0.5,
            stopping_velocity_mps: 0.2,
        }
    }
}

/// A trajectory prepared for tracking: poses from t = 0, and the smoothed speed and curvature
/// profiles estimated from the poses (as nuPlan estimates them, by a regularised least-squares
/// fit penalising jerk and curvature rate), so planners' speed fields need not be consistent.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackingReference {
    dt_s: f64,
    poses: Vec<Pose2>,
    /// Speed over interval k (between poses k and k+1), at time k * dt.
    speed_mps: Vec<f64>,
    /// Curvature over interval k, 1/m.
    curvature_1pm: Vec<f64>,
}

impl TrackingReference {
    /// Builds the reference. The pose at t = 0 is extrapolated back from the first two points,
    /// so a trajectory that does not start at the ego (log replay) still shows its offset.
    pub fn new(trajectory: &Trajectory, config: &LqrConfig) -> Result<Self, TrackError> {
        let mut reference = Self::empty();
        reference.rebuild(
            &trajectory.points,
            trajectory.dt_s,
            config,
            &mut FitScratch::default(),
        )?;
        Ok(reference)
    }

    /// A reference with nothing in it, to be filled by [`TrackingReference::rebuild`].
    fn empty() -> Self {
        Self {
            dt_s: 0.0,
            poses: Vec::new(),
            speed_mps: Vec::new(),
            curvature_1pm: Vec::new(),
        }
    }

    /// Refits the reference to `points` (at `dt_s`) in place: once its vectors and `scratch`
    /// have grown to a trajectory's length, refitting one as long allocates nothing. On error
    /// the reference is left unusable until the next successful rebuild.
    fn rebuild(
        &mut self,
        points: &[TrajectoryPoint],
        dt_s: f64,
        config: &LqrConfig,
        scratch: &mut FitScratch,
    ) -> Result<(), TrackError> {
        let n = points.len();
        if n < 2 {
            return Err(TrackError::TooShort(n));
        }
        let dt = dt_s;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(TrackError::BadTimeStep(dt));
        }
        for (i, p) in points.iter().enumerate() {
            if !(p.x_m.is_finite() && p.y_m.is_finite() && p.heading_rad.is_finite()) {
                return Err(TrackError::NotFinite(i));
            }
        }
        let p0 = points[0];
        let p1 = points[1];
        let poses = &mut self.poses;
        poses.clear();
        poses.push(Pose2::new(
            2.0 * p0.x_m - p1.x_m,
            2.0 * p0.y_m - p1.y_m,
            wrap_angle(p0.heading_rad - wrap_angle(p1.heading_rad - p0.heading_rad)),
        ));
        poses.extend(points.iter().map(|p| p.pose()));

        let m = poses.len() - 1;
        let FitScratch {
            speed_raw,
            yaw_rate_raw,
            band,
        } = scratch;
        speed_raw.clear();
        yaw_rate_raw.clear();
        for k in 0..m {
            let a = poses[k];
            let b = poses[k + 1];
            let (s, c) = a.heading_rad.sin_cos();
            speed_raw.push(((b.x_m - a.x_m) * c + (b.y_m - a.y_m) * s) / dt);
            yaw_rate_raw.push(wrap_angle(b.heading_rad - a.heading_rad) / dt);
        }
        // Speed: min |v - v_raw|^2 + (jerk_penalty / dt^2) |second difference of v|^2.
        let mu = config.jerk_penalty / (dt * dt);
        smooth_second_difference(speed_raw, mu, band, &mut self.speed_mps);
        // Curvature: min sum (v_k kappa_k - yaw_rate_k)^2 + rho |first difference of kappa|^2;
        // the small ridge keeps it solvable when the whole reference stands still.
        let rho = config.curvature_rate_penalty / (dt * dt);
        fit_curvature(
            &self.speed_mps,
            yaw_rate_raw,
            rho,
            band,
            &mut self.curvature_1pm,
        );
        self.dt_s = dt;
        Ok(())
    }

    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// Poses at t = 0, dt, ... (the first one extrapolated).
    pub fn poses(&self) -> &[Pose2] {
        &self.poses
    }

    /// Duration covered, seconds.
    pub fn horizon_s(&self) -> f64 {
        self.dt_s * (self.poses.len() - 1) as f64
    }

    /// Pose at time `t_s`, linearly interpolated (clamped to the ends).
    pub fn pose_at(&self, t_s: f64) -> Pose2 {
        let u = (t_s / self.dt_s).clamp(0.0, (self.poses.len() - 1) as f64);
        let i = (u.floor() as usize).min(self.poses.len() - 2);
        let f = u - i as f64;
        let a = self.poses[i];
        let b = self.poses[i + 1];
        Pose2::new(
            a.x_m + f * (b.x_m - a.x_m),
            a.y_m + f * (b.y_m - a.y_m),
            wrap_angle(a.heading_rad + f * wrap_angle(b.heading_rad - a.heading_rad)),
        )
    }

    fn interp(profile: &[f64], dt: f64, t_s: f64) -> f64 {
        let u = (t_s / dt).clamp(0.0, (profile.len() - 1) as f64);
        let i = u.floor() as usize;
        if i + 1 >= profile.len() {
            return profile[profile.len() - 1];
        }
        let f = u - i as f64;
        profile[i] + f * (profile[i + 1] - profile[i])
    }

    /// Estimated reference speed at `t_s`.
    pub fn speed_at(&self, t_s: f64) -> f64 {
        Self::interp(&self.speed_mps, self.dt_s, t_s)
    }

    /// Estimated reference curvature at `t_s`.
    pub fn curvature_at(&self, t_s: f64) -> f64 {
        Self::interp(&self.curvature_1pm, self.dt_s, t_s)
    }
}

/// The fit's working memory, kept between fits so that refitting allocates nothing.
#[derive(Debug, Clone, Default)]
struct FitScratch {
    speed_raw: Vec<f64>,
    yaw_rate_raw: Vec<f64>,
    band: BandedSpd,
}

/// Solves (I + mu D2^T D2) v = raw into `out`, D2 the second-difference operator
/// (pentadiagonal, SPD).
fn smooth_second_difference(raw: &[f64], mu: f64, band: &mut BandedSpd, out: &mut Vec<f64>) {
    let n = raw.len();
    out.clear();
    out.extend_from_slice(raw);
    if n < 3 || mu <= 0.0 {
        return;
    }
    band.reset(n, 2);
    for i in 0..n {
        band.add(i, i, 1.0);
    }
    for r in 0..n - 2 {
        // Row r of D2 is [1, -2, 1] at columns r, r+1, r+2.
        let idx = [r, r + 1, r + 2];
        let w = [1.0, -2.0, 1.0];
        for a in 0..3 {
            for b in 0..=a {
                band.add(idx[a], idx[b], mu * w[a] * w[b]);
            }
        }
    }
    band.solve(out);
}

fn fit_curvature(
    speed: &[f64],
    yaw_rate: &[f64],
    rho: f64,
    band: &mut BandedSpd,
    out: &mut Vec<f64>,
) {
    let n = speed.len();
    band.reset(n, 1);
    out.clear();
    out.resize(n, 0.0);
    for i in 0..n {
        band.add(i, i, speed[i] * speed[i] + 1e-6);
        out[i] = speed[i] * yaw_rate[i];
    }
    for r in 0..n.saturating_sub(1) {
        band.add(r, r, rho);
        band.add(r + 1, r + 1, rho);
        band.add(r + 1, r, -rho);
    }
    band.solve(out);
}

/// A symmetric positive-definite banded matrix (lower band stored), solved by Cholesky.
#[derive(Debug, Clone, Default)]
struct BandedSpd {
    n: usize,
    b: usize,
    /// a[i * (b + 1) + (i - j)] = A[i][j] for i - b <= j <= i.
    a: Vec<f64>,
}

impl BandedSpd {
    #[cfg(test)]
    fn new(n: usize, b: usize) -> Self {
        let mut m = Self::default();
        m.reset(n, b);
        m
    }

    /// A zero n x n matrix of half-bandwidth b, in the memory already held.
    fn reset(&mut self, n: usize, b: usize) {
        self.n = n;
        self.b = b;
        self.a.clear();
        self.a.resize(n * (b + 1), 0.0);
    }

    fn add(&mut self, i: usize, j: usize, v: f64) {
        debug_assert!(j <= i && i - j <= self.b);
        self.a[i * (self.b + 1) + (i - j)] += v;
    }

    /// Factorises in place (A = L L^T) and overwrites `rhs` with the solution.
    // The banded index arithmetic reads best with explicit indices.
    #[allow(clippy::needless_range_loop)]
    fn solve(&mut self, rhs: &mut [f64]) {
        let (n, b) = (self.n, self.b);
        debug_assert_eq!(rhs.len(), n);
        let w = b + 1;
        // In-place banded Cholesky: A = L L^T.
        for i in 0..n {
            let j0 = i.saturating_sub(b);
            for j in j0..=i {
                let mut sum = self.a[i * w + (i - j)];
                let k0 = j0.max(j.saturating_sub(b));
                for k in k0..j {
                    sum -= self.a[i * w + (i - k)] * self.a[j * w + (j - k)];
                }
                if i == j {
                    self.a[i * w] = sum.max(1e-12).sqrt();
                } else {
                    self.a[i * w + (i - j)] = sum / self.a[j * w];
                }
            }
        }
        for i in 0..n {
            let mut sum = rhs[i];
            for k in i.saturating_sub(b)..i {
                sum -= self.a[i * w + (i - k)] * rhs[k];
            }
            rhs[i] = sum / self.a[i * w];
        }
        for i in (0..n).rev() {
            let mut sum = rhs[i];
            for k in i + 1..n.min(i + b + 1) {
                sum -= self.a[k * w + (k - i)] * rhs[k];
            }
            rhs[i] = sum / self.a[i * w];
        }
    }
}

/// nuPlan's LQR tracker (default: its configuration and the Pacifica).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LqrTracker {
    pub config: LqrConfig,
    pub params: VehicleParams,
}

impl LqrTracker {
    pub fn new(config: LqrConfig, params: VehicleParams) -> Self {
        Self { config, params }
    }

    /// The command that tracks `reference` from `state`, `t_s` seconds after the reference's
    /// planning time.
    pub fn track(&self, state: &EgoState, reference: &TrackingReference, t_s: f64) -> Command {
        let cfg = &self.config;
        let dt = cfg.discretization_time_s;
        let horizon = cfg.tracking_horizon.max(2);

        // Initial lateral state in the frame of the reference pose at the current time.
        let ref_pose = reference.pose_at(t_s);
        let ex = state.pose.x_m - ref_pose.x_m;
        let ey = state.pose.y_m - ref_pose.y_m;
        let (s, c) = ref_pose.heading_rad.sin_cos();
        let lateral_error = -ex * s + ey * c;
        let heading_error = wrap_angle(state.pose.heading_rad - ref_pose.heading_rad);
        let v0 = state.speed_mps;

        let reference_speed = reference.speed_at(t_s + horizon as f64 * dt);
        if reference_speed <= cfg.stopping_velocity_mps && v0 <= cfg.stopping_velocity_mps {
            return Command {
                accel_mps2: -cfg.stopping_proportional_gain * (v0 - reference_speed),
                steering_rate_radps: 0.0,
            };
        }

        // Longitudinal: v_N = v_0 + (N dt) a, one-step LQR towards the reference speed.
        let b_lon = horizon as f64 * dt;
        let err0 = v0 - reference_speed;
        let accel = -(b_lon * cfg.q_longitudinal * err0)
            / (b_lon * cfg.q_longitudinal * b_lon + cfg.r_longitudinal);

        // Lateral: compose the time-varying affine dynamics over the horizon, with the speed
        // profile the acceleration command produces, into x_N = A x_0 + B u + g.
        // The composition is linear in u, so it is carried as two vectors: the zero-input
        // response A x_0 + g and the input column B (each step matrix is
        // [[1, v dt, 0], [0, 1, v dt / L], [0, 0, 1]]).
        let l = self.params.wheel_base_m;
        let mut free = [lateral_error, heading_error, state.steering_angle_rad];
        let mut b_vec = [0.0, 0.0, 0.0];
        for k in 0..horizon {
            let v = v0 + accel * dt * k as f64;
            let kappa = reference.curvature_at(t_s + k as f64 * dt);
            let step = |x: [f64; 3]| [x[0] + v * dt * x[1], x[1] + v * dt / l * x[2], x[2]];
            free = step(free);
            free[1] -= v * kappa * dt;
            b_vec = step(b_vec);
            b_vec[2] += dt;
        }
        let mut err = free;
        err[1] = wrap_angle(err[1]);
        err[2] = wrap_angle(err[2]);
        let q = cfg.q_lateral;
        let btqb: f64 = (0..3).map(|i| b_vec[i] * q[i] * b_vec[i]).sum();
        let btqe: f64 = (0..3).map(|i| b_vec[i] * q[i] * err[i]).sum();
        let steering_rate = -btqe / (btqb + cfg.r_lateral);
        Command {
            accel_mps2: accel,
            steering_rate_radps: steering_rate,
        }
    }
}

/// Tracker plus motion model: the ego's controller in closed loop, and the forward simulation
/// of candidate trajectories (PDM-Closed, the safety post-processor) with the same code.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Controller {
    pub tracker: LqrTracker,
    pub model: KinematicBicycle,
}

impl Controller {
    pub fn new(tracker: LqrTracker) -> Self {
        Self {
            tracker,
            model: KinematicBicycle::new(tracker.params),
        }
    }

    /// One simulation step: track `reference` at `t_s` and propagate by `dt_s`.
    pub fn step(
        &self,
        state: &EgoState,
        reference: &TrackingReference,
        t_s: f64,
        dt_s: f64,
    ) -> EgoState {
        let cmd = self.tracker.track(state, reference, t_s);
        self.model.propagate(state, cmd, dt_s)
    }

    /// Forward-simulates `trajectory` from `initial` for `steps` steps of `dt_s`, returning the
    /// states after each step (the initial state not included).
    pub fn simulate(
        &self,
        initial: &EgoState,
        trajectory: &Trajectory,
        steps: usize,
        dt_s: f64,
    ) -> Result<Vec<EgoState>, TrackError> {
        let mut out = Vec::with_capacity(steps);
        self.simulate_into(
            initial,
            trajectory,
            steps,
            dt_s,
            &mut RolloutBuffers::default(),
            &mut out,
        )?;
        Ok(out)
    }

    /// [`Controller::simulate`] into `out` (cleared first), with the tracking reference fitted
    /// in `buffers`: the same states, and no allocation once `buffers` and `out` have served a
    /// rollout at least as long (see [`RolloutBuffers::with_capacity`]).
    pub fn simulate_into(
        &self,
        initial: &EgoState,
        trajectory: &Trajectory,
        steps: usize,
        dt_s: f64,
        buffers: &mut RolloutBuffers,
        out: &mut Vec<EgoState>,
    ) -> Result<(), TrackError> {
        out.clear();
        // Only the part the tracker can look at is fitted: the simulated steps plus one
        // tracking horizon and a margin, which keeps candidate rollouts cheap.
        let needed = steps + self.tracker.config.tracking_horizon + 10;
        let points = &trajectory.points[..trajectory.points.len().min(needed)];
        let RolloutBuffers { reference, scratch } = buffers;
        reference.rebuild(points, trajectory.dt_s, &self.tracker.config, scratch)?;
        let mut state = *initial;
        for k in 0..steps {
            state = self.step(&state, reference, k as f64 * dt_s, dt_s);
            out.push(state);
        }
        Ok(())
    }
}

/// Memory that [`Controller::simulate_into`] reuses from one rollout to the next: the fitted
/// tracking reference and the fit's scratch.
#[derive(Debug, Clone)]
pub struct RolloutBuffers {
    reference: TrackingReference,
    scratch: FitScratch,
}

impl Default for RolloutBuffers {
    fn default() -> Self {
        Self {
            reference: TrackingReference::empty(),
            scratch: FitScratch::default(),
        }
    }
}

impl RolloutBuffers {
    /// Buffers that fit references of up to `points` trajectory points without growing (the
    /// post-processor sizes them from the contract's T_F).
    pub fn with_capacity(points: usize) -> Self {
        let m = points + 1;
        Self {
            reference: TrackingReference {
                dt_s: 0.0,
                poses: Vec::with_capacity(m),
                speed_mps: Vec::with_capacity(m),
                curvature_1pm: Vec::with_capacity(m),
            },
            scratch: FitScratch {
                speed_raw: Vec::with_capacity(m),
                yaw_rate_raw: Vec::with_capacity(m),
                band: BandedSpd {
                    n: 0,
                    b: 0,
                    // the speed fit's band (half-bandwidth 2) is the wider one
                    a: Vec::with_capacity(3 * m),
                },
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn straight(speed: f64, n: usize) -> Trajectory {
        Trajectory {
            dt_s: 0.1,
            points: (1..=n)
                .map(|k| TrajectoryPoint {
                    x_m: speed * 0.1 * k as f64,
                    y_m: 0.0,
                    heading_rad: 0.0,
                    speed_mps: speed,
                })
                .collect(),
        }
    }

    #[test]
    fn banded_solver_matches_a_dense_solution() {
        // Tridiagonal [2 -1; -1 2 -1; -1 2] x = [1, 0, 1] has x = [1, 1, 1].
        let mut m = BandedSpd::new(3, 1);
        for i in 0..3 {
            m.add(i, i, 2.0);
        }
        m.add(1, 0, -1.0);
        m.add(2, 1, -1.0);
        let mut x = [1.0, 0.0, 1.0];
        m.solve(&mut x);
        for v in x {
            assert!((v - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn reference_profiles_recover_speed_and_curvature() {
        let r = 20.0;
        let v = 8.0;
        let pts = (1..=80)
            .map(|k| {
                let th = v * 0.1 * k as f64 / r;
                TrajectoryPoint {
                    x_m: r * th.sin(),
                    y_m: r * (1.0 - th.cos()),
                    heading_rad: wrap_angle(th),
                    speed_mps: v,
                }
            })
            .collect();
        let reference = TrackingReference::new(
            &Trajectory {
                dt_s: 0.1,
                points: pts,
            },
            &LqrConfig::default(),
        )
        .expect("reference");
        // Chord effects make the estimate a hair low; well within a percent.
        assert!((reference.speed_at(2.0) - v).abs() < 0.05);
        assert!((reference.curvature_at(2.0) - 1.0 / r).abs() < 1e-3);
    }

    #[test]
    fn tracks_a_straight_line_from_a_lateral_offset() {
        let ctl = Controller::default();
        let traj = straight(10.0, 200);
        let reference = TrackingReference::new(&traj, &ctl.tracker.config).expect("reference");
        let mut s = EgoState::at(Pose2::new(0.0, 1.0, 0.0), 10.0);
        let mut max_abs_y: f64 = 0.0;
        for k in 0..150 {
            s = ctl.step(&s, &reference, k as f64 * 0.1, 0.1);
            max_abs_y = max_abs_y.max(s.pose.y_m.abs());
        }
        assert!(s.pose.y_m.abs() < 0.05, "lateral error {}", s.pose.y_m);
        assert!((s.speed_mps - 10.0).abs() < 0.1);
        assert!(max_abs_y < 1.3, "overshoot {max_abs_y}");
    }

    #[test]
    fn speeds_up_to_the_reference() {
        let ctl = Controller::default();
        let traj = straight(10.0, 200);
        let states = ctl
            .simulate(&EgoState::at(Pose2::default(), 5.0), &traj, 100, 0.1)
            .expect("sim");
        let last = states.last().expect("states");
        assert!(
            (last.speed_mps - 10.0).abs() < 0.3,
            "speed {}",
            last.speed_mps
        );
    }

    #[test]
    fn follows_a_curve() {
        let ctl = Controller::default();
        let r = 30.0;
        let v = 8.0;
        let pts = (1..=200)
            .map(|k| {
                let th = v * 0.1 * k as f64 / r;
                TrajectoryPoint {
                    x_m: r * th.sin(),
                    y_m: r * (1.0 - th.cos()),
                    heading_rad: wrap_angle(th),
                    speed_mps: v,
                }
            })
            .collect();
        let traj = Trajectory {
            dt_s: 0.1,
            points: pts,
        };
        // Start in the steady turn (steering at atan(L / R)), as a car already on the curve.
        let mut start = EgoState::at(Pose2::default(), v);
        start.steering_angle_rad = (ctl.tracker.params.wheel_base_m / r).atan();
        let states = ctl.simulate(&start, &traj, 80, 0.1).expect("sim");
        for s in &states {
            let radial = (s.pose.x_m).hypot(s.pose.y_m - r);
            assert!((radial - r).abs() < 0.3, "radial error {}", radial - r);
        }
        // After 8 s at 8 m/s on a 30 m circle the heading has turned about 2.13 rad.
        let last = states.last().expect("states");
        assert!((last.pose.heading_rad - wrap_angle(v * 8.0 / r)).abs() < 0.1);
        assert!(last.pose.heading_rad > PI / 2.0);
    }

    #[test]
    fn comes_to_a_stop_and_stays() {
        let ctl = Controller::default();
        // Decelerate from 6 m/s at 2 m/s^2 to a stop at 9 m, then hold.
        let mut pts = Vec::new();
        for k in 1..=80 {
            let t = 0.1 * k as f64;
            let (x, v) = if t < 3.0 {
                (6.0 * t - t * t, 6.0 - 2.0 * t)
            } else {
                (9.0, 0.0)
            };
            pts.push(TrajectoryPoint {
                x_m: x,
                y_m: 0.0,
                heading_rad: 0.0,
                speed_mps: v,
            });
        }
        let traj = Trajectory {
            dt_s: 0.1,
            points: pts,
        };
        let states = ctl
            .simulate(&EgoState::at(Pose2::default(), 6.0), &traj, 100, 0.1)
            .expect("sim");
        let last = states.last().expect("states");
        assert!(last.speed_mps.abs() < 0.2, "speed {}", last.speed_mps);
        // The tracker regulates speed one horizon ahead with no longitudinal position feedback,
        // so against a reference that is not replanned it stops somewhat past the mark.
        assert!(
            last.pose.x_m > 8.0 && last.pose.x_m < 11.0,
            "stopped at {}",
            last.pose.x_m
        );
        assert!(states.iter().all(|s| s.speed_mps > -0.3));
    }

    #[test]
    fn rejects_bad_trajectories() {
        let cfg = LqrConfig::default();
        let one = straight(1.0, 1);
        assert_eq!(
            TrackingReference::new(&one, &cfg),
            Err(TrackError::TooShort(1))
        );
        let mut nan = straight(1.0, 5);
        nan.points[2].x_m = f64::NAN;
        assert_eq!(
            TrackingReference::new(&nan, &cfg),
            Err(TrackError::NotFinite(2))
        );
        let mut bad_dt = straight(1.0, 5);
        bad_dt.dt_s = 0.0;
        assert!(matches!(
            TrackingReference::new(&bad_dt, &cfg),
            Err(TrackError::BadTimeStep(_))
        ));
    }
}
