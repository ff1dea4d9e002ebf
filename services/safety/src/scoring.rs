//! The "scoring" post-processor (the paper's "with post-processing" rows, PDM-Closed style):
//! forward-simulate the most probable candidates with the simulator's own LQR tracker and
//! kinematic bicycle, score each simulated rollout nuPlan-style, add the learned probability,
//! and take the best; brake hard when every rollout collides at once.
//!
//! Score of a rollout = multipliers (no at-fault collision, stays on the drivable area, driving
//! direction) x
//! weighted mean (progress 5, time to collision 5, speed limit 4, comfort 2), as nuPlan's
//! closed-loop score, then `+ probability_weight * p / p_max`. The most probable candidate is
//! kept whenever its own rollout is safe (`keep_most_probable_when_safe`): the score picks
//! among the others only when the network's choice would collide, drive against the lane or
//! come within the time-to-collision bound (or leave the road, with
//! `keep_most_probable_off_road` off). Where it is safe, the others
//! are not simulated at all (nor the braking proposal): the usual frame costs one tracked
//! rollout, not 25, and its reasons are the kept candidate's. Agents are checked twice: at the
//! model's own predictions (with the frame's box sizes) and at constant-velocity extrapolations
//! of the frame's tracks; static objects stand still. Driving direction is a third multiplier
//! (1 / 0.5 / 0 by the metres driven against the nearest lane's direction within 1 s).
//! Progress is along the route, as nuPlan's: each step's displacement along the nearest route
//! lane (`on_route`), so a mode that leaves the route (straight on where the route turns back,
//! out of a roundabout early) does not win on distance. The scorer and the aggregate are
//! `kinematics::score`'s, the simulator's PDM-Closed's too; this module supplies the frame as its
//! scene (`FrameScene`: the obstacles, the frame's lanes, the drivable-area test).
//!
//! What a candidate is judged by is its tracked rollout, the vehicle's drive of it: the kinematic
//! limits on its regressed points ([`check_candidate`]) are recorded in the reasons
//! (`kinematic_limit`), not a veto (only non-finite points are), and the chosen candidate is
//! published as the network regressed it, except during the soft engagement
//! ([`ScoringConfig::engage_ramp_s`], 2 s after the stage takes over): then each candidate is
//! retimed (`retime`: its path, at a speed profile from the ego's speed and acceleration with the
//! jerk bounded) and the retimed points are scored and published, unless their rollout collides or
//! leaves the road where the candidate's does not. The network's modes start on the route's line,
//! so an ego beside the line makes their first points jump sideways, and their paths carry the lane
//! polylines' steering-rate spikes; the tracker absorbs both, and the limits refused nearly every
//! candidate of the release for them (which left the stage on its fallbacks).
//!
//! The drivable area is the basic post-processor's test (lanes, and where the frame has road
//! edges, not beyond one), on the ego's box shrunk by nuPlan's 0.3 m allowance. When every
//! candidate's rollout collides or leaves the road, a braking proposal (a stop along the most
//! probable candidate's path at [`ScoringConfig::brake_decel_mps2`]) is published if its own
//! rollout does neither. When that fails too: the emergency stop if every rollout collides
//! within [`ScoringConfig::emergency_horizon_s`], otherwise the on-road candidate whose first
//! contact comes latest ([`ScoringConfig::drive_latest_contact`]), judged anew a frame later.
//! Road users the ego already touches are not checked (see `Obstacles::fill`).
//!
//! Tracker compensation ([`ScoringConfig::compensation_rounds`], off by default): the published
//! plan is rolled out once more with the same tracker, and each of its first
//! `COMPENSATION_STEPS` points is moved sideways by what that rollout misses it by (turned with
//! the shift along the path, the shift fading out after them), so that the tracked drive lies on
//! the chosen path. nuPlan's LQR weighs the heading error 10 against the lateral error 1 and
//! smooths its curvature in time: its ego cuts into a tight curve and leaves it beside the line,
//! the main way the network's on-road plans failed nuPlan's drivable-area compliance.
//!
//! Reference points: candidates, the frame's ego pose and the published trajectory are about
//! the ego's box centre (the contract's reference point); the tracker and the bicycle work at
//! the rear axle. Each candidate is handed to the tracker moved to the rear axle, the rollout
//! starts from the ego's rear-axle state, and footprints are the boxes around the simulated
//! centres; all three conversions are `kinematics`'s ([`kinematics::VehicleParams::rear_axle_from_center`]).
//!
//! Threads ([`ScoringConfig::threads`]): where the most probable candidate is not kept, the
//! others and the braking proposal are dealt out in turn over the calling thread and helper
//! threads started with the stage (`helpers.rs`), each with its own rollout and look-up buffers
//! (`Worker`), and merged back in probability order; the frame's obstacles and map indexes are
//! shared read-only. The answer is the same on any number of threads (`tests/threads.rs`).
//!
//! Memory: every buffer a frame needs is sized in [`ScoringPostProcessor::new`] from the
//! contract's capacities and the config, so that `process` allocates nothing, on one thread or
//! more (`tests/no_alloc.rs` counts it).

use crate::basic::{ego_speed_mps, rank_by_probability};
use crate::checks::{
    Aabb, AgentFutures, Centerlines, DrivableArea, EgoShape, LaneFocus, Obstacles, has_route_lanes,
};
use crate::helpers::Helpers;
use crate::limits::{KinematicLimits, check_candidate};
use crate::retime::retime_jerk_limited;
use crate::stop::{StartState, StopProfile, comfortable_stop};
use crate::transform::{ego_to_map, wrap_angle};
use crate::{Choice, NoCandidate, PostProcessor};
use ipc_types::prelude::*;
use kinematics::score::{
    Contact, LaneAt, LanesAt, Pending, Progress, RolloutScore, Rules, Scene, Weights,
    progress_ratio, score_rollout,
};
use kinematics::{
    Controller, EgoState, OrientedBox, Pose2, RolloutBuffers, TrackError, Trajectory,
    TrajectoryPoint, VehicleParams,
};
use std::sync::{Mutex, MutexGuard, PoisonError};

/// Tuning of the scoring post-processor.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScoringConfig {
    /// Candidates simulated, most probable first (default all K_A = 24: the network's low-
    /// probability modes are often the ones that stay on the road; at most K_A count).
    pub top_k: usize,
    /// Simulated steps of 0.1 s (default 40: 4 s, as PDM-Closed).
    pub horizon_steps: usize,
    /// Weight of the learned probability against the rule score in [0, 1] (default 0.2).
    pub probability_weight: f64,
    /// A collision this soon in every rollout triggers the emergency stop (default 1.0 s).
    pub emergency_horizon_s: f64,
    /// Deceleration of the emergency stop (default 7 m/s^2: hard, under the 8 m/s^2 limit).
    pub emergency_decel_mps2: f64,
    /// nuPlan's time-to-collision bound (0.95 s).
    pub ttc_bound_s: f64,
    /// nuPlan's speed-limit tolerance: the score falls to 0 at this overspeed (2.23 m/s).
    pub max_overspeed_mps: f64,
    /// Take the most probable candidate whenever its own rollout is safe (no at-fault
    /// collision, on the drivable area, with the lane's direction, time to collision kept) and
    /// score the others only when it is not (default true). The rule score ranks safe modes by
    /// progress and comfort it measures on 4 s of a tracked rollout, which is blind to what
    /// the network learned beyond it (where a U-turn or a roundabout exit leads).
    pub keep_most_probable_when_safe: bool,
    /// With `keep_most_probable_when_safe`: the most probable candidate is kept also when only
    /// the drivable-area check of its rollout fails (default true); the plan then carries the
    /// `off_road` reason. The check is the rollout's 4 s on the frame's lanes, so it flags a
    /// plan that cuts a junction's or a roundabout's corner where no lane is drawn. On 140
    /// generated scenarios the veto cost a point (90.61 against 91.76 overall) and lowered the
    /// drivable-area compliance (99.3 % against 100 %): the modes it switched to went off the
    /// road, the network's own did not (`services/safety/README.md`, session 26).
    pub keep_most_probable_off_road: bool,
    /// Deceleration of the braking proposal (default 4.0 m/s^2, inside nuPlan's comfortable
    /// 4.05; 0 turns it off): a stop along the most probable candidate's path, scored like the
    /// candidates and published (status `stop`) when every candidate's rollout would collide or
    /// leave the road and the stop's would not, as PDM-Closed's slower proposals do.
    pub brake_decel_mps2: f64,
    /// Soft engagement (s, default 2.0; 0 turns it off): for this long after the post-processor
    /// takes over (its first frame, or the first after frames stopped for more than
    /// [`REENGAGE_GAP_US`]), every candidate is retimed before it is simulated: its path at a
    /// speed profile that starts at the ego's speed and acceleration with the longitudinal jerk
    /// within `engage_jerk_mps3` (see `retime`). What is scored is what is published; a retimed
    /// rollout that would collide or leave the road gives way to the candidate as regressed
    /// when that one would not.
    pub engage_ramp_s: f64,
    /// The jerk bound of the soft engagement (m/s^3, default 3.5, within nuPlan's 4.13).
    pub engage_jerk_mps3: f64,
    /// When no rollout is safe, the braking proposal is not either and no collision is within
    /// `emergency_horizon_s`: publish the on-road candidate whose first contact comes latest
    /// (the more probable of equally late ones), status `candidate` with `collision_risk`
    /// (default true). Off, the stage answers no candidate and the supervisor falls back (the
    /// last valid plan while the ego is near it, then a stop), which in a junction leaves the
    /// ego standing in the crossing traffic's way. A frame later the candidates are judged
    /// anew, and the emergency stop still follows when the contact comes within its horizon.
    pub drive_latest_contact: bool,
    /// Threads the candidates are scored on where the most probable one is not kept (default
    /// 1: the calling thread alone; at most [`MAX_THREADS`]). The others are helpers started
    /// with the stage and woken per frame; the answer is the same on any number. The pipeline's
    /// stages take turns with a frame (one in flight), so while the safety stage scores, the
    /// inference stage's threads are idle.
    pub threads: usize,
    /// Rounds of the tracker compensation (default 0: off; at most
    /// [`MAX_COMPENSATION_ROUNDS`]). The published plan is rolled out with the stage's own
    /// tracker and motion model (nuPlan's LQR and kinematic bicycle, as every rollout here),
    /// and each point is moved sideways by `compensation_gain` times what the rollout misses it
    /// by, beside the point's heading, and turned with that shift along the path; each round
    /// measures the last round's plan against the first. nuPlan's LQR weighs the heading error
    /// 10 against the lateral error 1, and its curvature is smoothed in time, so a tracked ego
    /// cuts into a tight curve and leaves it beside the line; the compensated plan is the one
    /// whose rollout stays on the chosen path. It models the stage's tracker: a vehicle whose
    /// controller differs should leave it off.
    pub compensation_rounds: usize,
    /// The share of the rollout's miss moved per round (default 1.0; (0, 1.5]).
    pub compensation_gain: f64,
}

impl Default for ScoringConfig {
    fn default() -> Self {
        ScoringConfig {
            top_k: K_A,
            horizon_steps: 40,
            probability_weight: 0.2,
            emergency_horizon_s: 1.0,
            emergency_decel_mps2: 7.0,
            ttc_bound_s: kinematics::nuplan::TTC_LEAST_MIN_S,
            max_overspeed_mps: kinematics::nuplan::MAX_OVERSPEED_MPS,
            keep_most_probable_when_safe: true,
            brake_decel_mps2: 4.0,
            engage_ramp_s: 2.0,
            engage_jerk_mps3: 3.5,
            keep_most_probable_off_road: true,
            drive_latest_contact: true,
            threads: 1,
            compensation_rounds: 0,
            compensation_gain: 1.0,
        }
    }
}

impl ScoringConfig {
    /// Checks the tuning is usable (`[safety.scoring]` of planner.toml).
    pub fn validate(&self) -> Result<(), &'static str> {
        if !(1..=K_A).contains(&self.top_k) {
            return Err("scoring top_k must be in [1, 24] (the contract's K_A)");
        }
        if !(1..=MAX_THREADS).contains(&self.threads) {
            return Err("scoring threads must be in [1, 8]");
        }
        if self.compensation_rounds > MAX_COMPENSATION_ROUNDS {
            return Err("scoring compensation_rounds must be in [0, 4] (0: off)");
        }
        if !(self.compensation_gain > 0.0 && self.compensation_gain <= 1.5) {
            return Err("scoring compensation_gain must be in (0, 1.5]");
        }
        if !(1..=ipc_types::T_F).contains(&self.horizon_steps) {
            return Err("scoring horizon_steps must be in [1, 80] steps of 0.1 s");
        }
        if !(0.0..=1.0).contains(&self.probability_weight) {
            return Err("scoring probability_weight must be in [0, 1]");
        }
        let positive = |v: f64, hi: f64| v > 0.0 && v <= hi;
        if !positive(self.emergency_horizon_s, 8.0) {
            return Err("scoring emergency_horizon_s must be in (0, 8] s");
        }
        if !positive(self.emergency_decel_mps2, 10.0) {
            return Err("scoring emergency_decel_mps2 must be in (0, 10] m/s^2");
        }
        if !positive(self.ttc_bound_s, 5.0) {
            return Err("scoring ttc_bound_s must be in (0, 5] s");
        }
        if !positive(self.max_overspeed_mps, 20.0) {
            return Err("scoring max_overspeed_mps must be in (0, 20] m/s");
        }
        if !(0.0..=-kinematics::nuplan::MIN_LON_ACCEL_MPS2).contains(&self.brake_decel_mps2) {
            return Err(
                "scoring brake_decel_mps2 must be in [0, 4.05] m/s^2 (0: no braking proposal)",
            );
        }
        if !(0.0..=10.0).contains(&self.engage_ramp_s) {
            return Err("scoring engage_ramp_s must be in [0, 10] s (0: no soft engagement)");
        }
        if !(self.engage_jerk_mps3 > 0.0
            && self.engage_jerk_mps3 <= kinematics::nuplan::MAX_ABS_LON_JERK_MPS3)
        {
            return Err("scoring engage_jerk_mps3 must be in (0, 4.13] m/s^3");
        }
        Ok(())
    }
}

/// The most threads [`ScoringConfig::threads`] takes.
pub const MAX_THREADS: usize = 8;
/// The most rounds [`ScoringConfig::compensation_rounds`] takes.
pub const MAX_COMPENSATION_ROUNDS: usize = 4;
/// The tracker compensation moves no point further than this beside the chosen path (m).
const MAX_COMPENSATION_M: f64 = 1.0;
/// Steps the tracker compensation rolls out and moves (2 s: the tracker's horizon is 1 s and
/// the plan is replaced every 0.1 s); beyond them the shift fades to 0 over as many again.
const COMPENSATION_STEPS: usize = 20;

/// Frames that stop for longer than this (scenario time, us) end an engagement: the next one
/// starts the soft-engagement ramp again.
pub const REENGAGE_GAP_US: i64 = 500_000;
/// The share of nuPlan's acceleration bounds (2.40, -4.05 m/s^2) a retimed profile keeps to:
/// the tracker overshoots its reference a little (a retiming at the full 2.40 drove 2.42 on a
/// real scenario). Braking harder is left to the candidate as regressed (the retiming's rollout
/// then collides and the candidate's replaces it).
const RETIME_COMFORT_SHARE: f64 = 0.85;

use kinematics::nuplan::{
    MAX_LON_ACCEL_MPS2 as MAX_LON_ACCEL, MIN_LON_ACCEL_MPS2 as MIN_LON_ACCEL,
};
/// How far from the route's nearest lane centreline a rollout's step still counts as progress
/// along the route (about a lane and a half: a plan in the lane beside the route progresses).
const ROUTE_PROGRESS_RADIUS_M: f64 = 6.0;
/// nuPlan's time-to-collision look-ahead: the ego pushed ahead at its speed by these times.
const TTC_STEPS_S: [f64; 3] = [0.3, 0.6, 0.9];
/// Below this best progress (m) among the scored candidates, progress ranks none of them.
const PROGRESS_SCORE_THRESHOLD_M: f64 = 5.0;

/// A simulated candidate: its index, score parts and map-frame points (box centre, as
/// published).
#[derive(Debug, Clone, Copy)]
struct Scored {
    index: usize,
    rollout: RolloutScore,
    points: [[f64; TRAJ_CH]; T_F],
}

/// The braking proposal: its points and its rollout's score.
type Brake = ([[f64; TRAJ_CH]; T_F], RolloutScore);

/// What the post-processor holds between frames so that a frame allocates nothing: every buffer
/// sized in [`ScoringPostProcessor::new`] from the contract's capacities and the config.
#[derive(Debug, Clone)]
struct Buffers {
    obstacles: Obstacles,
    /// The frame's lanes and road edges, indexed once per frame.
    lookups: Lookups,
    /// One per thread the candidates are scored on ([`ScoringConfig::threads`]).
    workers: Vec<Slot>,
    scored: Vec<Scored>,
}

/// The frame's map, indexed once per frame for the rollouts' look-ups (read by every thread).
#[derive(Debug, Clone, Default)]
struct Lookups {
    /// The basic post-processor's drivable-area test (lane polygons leave drivable gaps; road
    /// edges tell them apart).
    drivable: DrivableArea,
    /// The nearest lane and route lane at every simulated step.
    centerlines: Centerlines,
}

impl Lookups {
    fn build(&mut self, frame: Option<&PerceptionFrame>) {
        match frame {
            Some(f) => {
                self.drivable.build(f);
                self.centerlines.build(f);
            }
            None => {
                self.drivable.clear();
                self.centerlines.clear();
            }
        }
    }
}

/// What one thread needs of its own to simulate and score a candidate, and what it scored.
#[derive(Debug, Clone)]
struct Worker {
    /// The lanes near the rollout being scored (see [`FrameScene::prepare`]).
    focus: LaneFocus,
    /// The obstacles that can come near it.
    near: Vec<u16>,
    /// The lane the drivable-area test found a point on last.
    lane_hint: usize,
    /// The candidate being simulated, moved to the rear axle for the tracker.
    reference: Trajectory,
    rollout: RolloutBuffers,
    states: Vec<EgoState>,
    /// This frame's share of the candidates: each one's rollout (none where it could not be
    /// simulated) and the reasons it adds, in the order handed out.
    results: Vec<(Option<Scored>, u32)>,
    brake: Option<Brake>,
}

impl Worker {
    fn new(config: &ScoringConfig) -> Self {
        Worker {
            focus: LaneFocus::new(),
            near: Vec::with_capacity(Obstacles::MAX),
            lane_hint: 0,
            reference: Trajectory {
                dt_s: DT_S,
                points: Vec::with_capacity(T_F),
            },
            rollout: RolloutBuffers::with_capacity(T_F),
            states: Vec::with_capacity(config.horizon_steps),
            results: Vec::with_capacity(K_A),
            brake: None,
        }
    }
}

/// A worker behind its lock, so that the threads of [`Helpers::run`] each take their own;
/// aligned apart, so that two workers' lengths and hints (written at every step) never share
/// a cache line.
#[derive(Debug)]
#[repr(align(128))]
struct Slot(Mutex<Worker>);

impl Slot {
    fn lock(&self) -> MutexGuard<'_, Worker> {
        // a worker is refilled from scratch at each use: a poisoned one is still usable
        self.0.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl Clone for Slot {
    fn clone(&self) -> Self {
        Slot(Mutex::new(self.lock().clone()))
    }
}

/// What does not change between frames.
/// The braking proposal before a red light's stop line stands this far short of it, m.
const STOP_LINE_MARGIN_M: f64 = 1.5;
/// ... braking at this multiple of the deceleration that would stand exactly there (the
/// jerk-limited onset takes some room).
const STOP_LINE_DECEL_FACTOR: f64 = 1.2;
/// ... and at least this firmly, m/s^2.
const STOP_LINE_MIN_DECEL_MPS2: f64 = 0.5;

#[derive(Debug, Clone, Copy)]
struct Settings {
    limits: KinematicLimits,
    config: ScoringConfig,
    /// [`crate::CheckConfig::red_light_max_decel_mps2`]: the stop lines of red lights.
    red_light_max_decel_mps2: f64,
    controller: Controller,
    params: VehicleParams,
}

/// See the module docs.
#[derive(Clone)]
pub struct ScoringPostProcessor {
    settings: Settings,
    buffers: Buffers,
    /// The threads besides the caller's that score the candidates ([`ScoringConfig::threads`]).
    helpers: Helpers,
    /// Scenario time (us) of the engagement and of the last frame (see
    /// [`ScoringConfig::engage_ramp_s`]).
    engaged_at_us: Option<i64>,
    last_frame_us: Option<i64>,
}

impl core::fmt::Debug for ScoringPostProcessor {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ScoringPostProcessor")
            .field("config", &self.settings.config)
            .field("limits", &self.settings.limits)
            .field("threads", &self.helpers.threads())
            .finish_non_exhaustive()
    }
}

impl ScoringPostProcessor {
    pub fn new(limits: KinematicLimits, config: ScoringConfig) -> Self {
        let params = VehicleParams::pacifica();
        let helpers = Helpers::new(config.threads.clamp(1, MAX_THREADS));
        ScoringPostProcessor {
            settings: Settings {
                limits,
                config,
                red_light_max_decel_mps2: crate::CheckConfig::default().red_light_max_decel_mps2,
                controller: Controller::default(),
                params,
            },
            buffers: Buffers {
                obstacles: Obstacles::with_capacity(config.horizon_steps),
                lookups: Lookups {
                    drivable: DrivableArea::new(),
                    centerlines: Centerlines::new(),
                },
                workers: (0..helpers.threads())
                    .map(|_| Slot(Mutex::new(Worker::new(&config))))
                    .collect(),
                scored: Vec::with_capacity(config.top_k.min(K_A)),
            },
            helpers,
            engaged_at_us: None,
            last_frame_us: None,
        }
    }

    /// The post-processor with red lights' stop lines at `max_decel_mps2` (see
    /// [`crate::CheckConfig::red_light_max_decel_mps2`]; the default's otherwise; 0: none).
    pub fn with_red_light_max_decel(mut self, max_decel_mps2: f64) -> Self {
        self.settings.red_light_max_decel_mps2 = max_decel_mps2;
        self
    }

    /// Whether the frame at scenario time `now_us` is within the soft-engagement ramp, the
    /// engagement restarted when time ran backwards or stopped for [`REENGAGE_GAP_US`].
    fn engaging(&mut self, now_us: i64) -> bool {
        let restart = self
            .last_frame_us
            .is_none_or(|last| now_us < last || now_us - last > REENGAGE_GAP_US);
        if restart {
            self.engaged_at_us = Some(now_us);
        }
        self.last_frame_us = Some(now_us);
        let ramp_us = (self.settings.config.engage_ramp_s * 1e6) as i64;
        self.engaged_at_us.is_some_and(|at| now_us - at < ramp_us)
    }
}

impl Settings {
    /// Forward-simulates `points` (map-frame box centres) from `start` (rear axle) into the
    /// worker's states (rear axle). The tracker follows the rear axle, so it is handed the
    /// rear-axle equivalent of each point; the footprints built from the states are then the
    /// candidate's own boxes.
    fn simulate<'w>(
        &self,
        w: &'w mut Worker,
        points: &[[f64; TRAJ_CH]; T_F],
        start: &EgoState,
        steps: usize,
    ) -> Result<&'w [EgoState], TrackError> {
        w.reference.dt_s = DT_S;
        w.reference.points.clear();
        w.reference.points.extend(
            points
                .iter()
                .map(|p| TrajectoryPoint::from_center(*p, &self.params)),
        );
        self.controller.simulate_into(
            start,
            &w.reference,
            steps,
            DT_S,
            &mut w.rollout,
            &mut w.states,
        )?;
        Ok(&w.states)
    }

    /// The tracker compensation of `points` (map-frame box centres, published), see
    /// [`ScoringConfig::compensation_rounds`] (the caller skips it at 0); left as they are
    /// where a rollout fails.
    fn compensate(&self, w: &mut Worker, start: &EgoState, points: &mut [[f64; TRAJ_CH]; T_F]) {
        let rounds = self.config.compensation_rounds;
        let target = *points;
        let mut shift = [0.0f64; T_F];
        let n = COMPENSATION_STEPS;
        for _ in 0..rounds {
            let Ok(states) = self.simulate(w, points, start, n) else {
                *points = target;
                return;
            };
            for (k, st) in states.iter().enumerate() {
                let c = st.center_pose(&self.params);
                let [x, y, h, _] = target[k];
                let (sh, ch) = h.sin_cos();
                // the rollout's miss beside the target point (left positive)
                let miss = -(c.x_m - x) * sh + (c.y_m - y) * ch;
                shift[k] = (shift[k] - self.config.compensation_gain * miss)
                    .clamp(-MAX_COMPENSATION_M, MAX_COMPENSATION_M);
            }
            for k in n..T_F {
                let fade = 1.0 - (k + 1 - n) as f64 / n as f64;
                shift[k] = shift[n - 1] * fade.max(0.0);
            }
            for k in 0..T_F {
                let [x, y, h, v] = target[k];
                let (sh, ch) = h.sin_cos();
                // turned with the shift along the path: the change of the shift per metre
                let (prev_shift, step_m) = if k == 0 {
                    (shift[0], 1.0)
                } else {
                    let [px, py, ..] = target[k - 1];
                    (shift[k - 1], (x - px).hypot(y - py))
                };
                let turn = if step_m > 0.05 {
                    ((shift[k] - prev_shift) / step_m).atan()
                } else {
                    0.0
                };
                points[k] = [
                    x - shift[k] * sh,
                    y + shift[k] * ch,
                    wrap_angle(h + turn),
                    v,
                ];
            }
        }
    }

    /// A stop by `profile` from the ego's box centre (the published reference) along `path`
    /// (map-frame box centres), into `out`: the braking proposal and the emergency stop.
    fn stop_along(
        &self,
        start: &EgoState,
        path: &[[f64; TRAJ_CH]; T_F],
        profile: &StopProfile,
        out: &mut [[f64; TRAJ_CH]; T_F],
    ) {
        comfortable_stop(&self.center_start(start), Some(&path[..]), profile, out);
    }

    /// The rear-axle `start` as the box-centre start the stops and the retiming work from.
    fn center_start(&self, start: &EgoState) -> StartState {
        let c = start.center_pose(&self.params);
        StartState {
            x: c.x_m,
            y: c.y_m,
            heading: wrap_angle(c.heading_rad),
            v_mps: start.speed_mps,
            a_mps2: start.accel_mps2,
        }
    }

    /// The ego's rear-axle state now: the frame's ego pose is the box centre (the contract's
    /// reference point), moved back to the rear axle the tracker and bicycle work at.
    fn initial_state(&self, c: &PlanCandidates, frame: Option<&PerceptionFrame>) -> EgoState {
        match frame {
            Some(f) => {
                let s = f.ego.history[T_H - 1];
                EgoState {
                    accel_mps2: f.ego.ax_mps2,
                    steering_angle_rad: f.ego.steering_rad,
                    yaw_rate_radps: f.ego.yaw_rate_radps,
                    ..EgoState::from_center(
                        Pose2::new(s.x, s.y, s.heading),
                        ego_speed_mps(f),
                        &self.params,
                    )
                }
            }
            None => {
                let [x, y, h] = c.map_from_ego;
                EgoState::from_center(Pose2::new(x, y, h), 0.0, &self.params)
            }
        }
    }
}

/// The frame as the scoring stage scores a rollout in it (a [`Scene`] of the shared scorer,
/// [`kinematics::score::score_rollout`]): the obstacles at every step (the model's predictions
/// and constant-velocity extrapolations, static objects standing; the first at-fault collision
/// is the rollout's, nuPlan's time-to-collision projection at every step), the nearest lane and
/// route lane at every step's box centre, and the basic post-processor's drivable-area test.
struct FrameScene<'a> {
    obstacles: &'a Obstacles,
    lookups: &'a Lookups,
    focus: &'a mut LaneFocus,
    near: &'a mut Vec<u16>,
    lane_hint: &'a mut usize,
    frame: Option<&'a PerceptionFrame>,
    params: &'a VehicleParams,
    ttc_bound_s: f64,
}

impl FrameScene<'_> {
    /// How far ahead of the ego's box the TTC projection pushes it at `s`.
    fn reach_m(&self, s: &EgoState) -> f64 {
        s.speed_mps
            * TTC_STEPS_S[TTC_STEPS_S.len() - 1]
                .min(self.ttc_bound_s)
                .max(0.0)
    }
}

impl Scene for FrameScene<'_> {
    fn prepare(&mut self, _start: &EgoState, states: &[EgoState]) {
        let mut area: Aabb = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        let mut reach_m: f64 = 0.0;
        for s in states {
            let c = s.center(self.params);
            area = [
                area[0].min(c[0]),
                area[1].min(c[1]),
                area[2].max(c[0]),
                area[3].max(c[1]),
            ];
            reach_m = reach_m.max(self.reach_m(s));
        }
        if self.frame.is_some() {
            self.lookups.centerlines.focus(area, self.focus);
        }
        // every box `contacts` tests at a step lies within the ego's circle grown by that
        // step's reach: an obstacle whose boxes over the horizon all stay out of the area
        // grown by the largest of them is skipped at every step, so it is left out at once
        let grow = states
            .first()
            .map_or(0.0, |s| s.footprint(self.params).radius_m())
            + reach_m;
        let grown = [
            area[0] - grow,
            area[1] - grow,
            area[2] + grow,
            area[3] + grow,
        ];
        self.near.clear();
        self.obstacles.near(&grown, self.near);
    }

    fn contacts(&mut self, t: usize, s: &EgoState, ego: &OrientedBox, pending: Pending) -> Contact {
        let mut contact = Contact::NONE;
        let moving = s.speed_mps > 0.05;
        let (mut collision, mut ttc) = (pending.collision, pending.ttc);
        if !moving || !(collision || ttc) {
            return contact;
        }
        let center = [ego.center.x_m, ego.center.y_m];
        let d_center = self.params.rear_axle_to_center_m();
        // every box tested below (the ego's, and it pushed ahead by the TTC steps) lies in
        // this circle: an obstacle outside it is skipped without a box test
        let reach_m = self.reach_m(s);
        let (hs, hc) = s.pose.heading_rad.sin_cos();
        let sweep = [
            center[0] + 0.5 * reach_m * hc,
            center[1] + 0.5 * reach_m * hs,
        ];
        let sweep_r = ego.radius_m() + 0.5 * reach_m;
        // the ego's box and each of its TTC projections lie in one box, the ego's stretched
        // ahead by the projection's reach: an obstacle clear of it meets none of them, with
        // one box test instead of up to four
        let swept = (ttc && reach_m > 0.0).then(|| {
            let c = s.pose.offset(d_center + 0.5 * reach_m, 0.0);
            OrientedBox::new(
                Pose2::new(c[0], c[1], s.pose.heading_rad),
                ego.length_m + reach_m,
                ego.width_m,
            )
        });
        let obstacles = &self.obstacles;
        for (i, b) in self.near.iter().filter_map(|&i| {
            let i = usize::from(i);
            obstacles.box_at(i, t).map(|b| (i, b))
        }) {
            let (dx, dy) = (b.center.x_m - sweep[0], b.center.y_m - sweep[1]);
            let far = sweep_r + b.radius_m();
            if dx * dx + dy * dy > far * far || swept.is_some_and(|w| !w.intersects(b)) {
                continue;
            }
            if collision && ego.intersects(b) {
                // at fault unless hit from behind: the obstacle's centre ahead of the rear axle
                let ahead = (b.center.x_m - s.pose.x_m) * hc + (b.center.y_m - s.pose.y_m) * hs;
                if ahead > 0.0 {
                    contact.collision_factor = 0.0;
                    collision = false;
                }
            }
            // a stop line is no road user: nuPlan's TTC looks at tracks only
            if ttc && !obstacles.is_stop_line(i) {
                // nuPlan's TTC: the ego pushed ahead at its speed for up to the bound
                for tau in TTC_STEPS_S {
                    if tau > self.ttc_bound_s {
                        break;
                    }
                    let d = s.speed_mps * tau;
                    let c = s.pose.offset(d_center + d, 0.0);
                    let pushed = OrientedBox::new(
                        Pose2::new(c[0], c[1], s.pose.heading_rad),
                        ego.length_m,
                        ego.width_m,
                    );
                    if pushed.intersects(b) {
                        contact.ttc_violated = true;
                        ttc = false;
                        break;
                    }
                }
            }
        }
        contact
    }

    fn lanes_at(&mut self, _t: usize, center: [f64; 2]) -> LanesAt {
        let Some(f) = self.frame else {
            return LanesAt::default();
        };
        let (near, route) = self.lookups.centerlines.nearest_lane_and_route(
            center,
            f,
            ROUTE_PROGRESS_RADIUS_M,
            self.focus,
        );
        LanesAt {
            lane: near.map(|(lane, direction)| LaneAt {
                direction,
                speed_limit_mps: (lane.has_speed_limit == 1)
                    .then(|| f64::from(lane.speed_limit_mps)),
            }),
            route_direction: route.map(|(_, d)| d),
        }
    }

    fn off_road(&mut self, start: &EgoState, states: &[EgoState]) -> bool {
        let Some(f) = self.frame else {
            return false;
        };
        // every 5th step (drivable-area checks are the costly part), by the basic
        // post-processor's test: corners on a lane, or not beyond a road edge
        let mut centres = [[0.0f64; TRAJ_CH]; T_F];
        for (c, s) in centres.iter_mut().zip(states) {
            let p = s.center_pose(self.params);
            *c = [p.x_m, p.y_m, p.heading_rad, s.speed_mps];
        }
        let origin = start.center(self.params);
        // nuPlan's drivable-area compliance lets a corner be this far outside: the box
        // checked is the ego's shrunk by it on every side
        let mut shape = EgoShape::of(self.frame);
        shape.length_m -= 2.0 * kinematics::nuplan::MAX_DRIVABLE_VIOLATION_M;
        shape.width_m -= 2.0 * kinematics::nuplan::MAX_DRIVABLE_VIOLATION_M;
        self.lookups
            .drivable
            .first_off_road(&shape, origin, &centres, states.len(), 5, f, self.lane_hint)
            .is_some()
    }
}

/// What every rollout of a frame is scored against, read by every thread while they are.
struct FrameCtx<'a> {
    settings: Settings,
    candidates: &'a PlanCandidates,
    frame: Option<&'a PerceptionFrame>,
    obstacles: &'a Obstacles,
    lookups: &'a Lookups,
    /// The ego's rear-axle state now, and its box centre for the retiming.
    start: EgoState,
    retime_from: StartState,
    /// Within the soft engagement: candidates are retimed.
    retime: bool,
    /// Progress is measured along the route.
    routed: bool,
    v0: Option<f64>,
}

impl FrameCtx<'_> {
    /// Scores the rear-axle `states` simulated from the ego in the frame (see
    /// [`FrameScene`]); progress along the route where the frame has route lanes, else the
    /// path's length.
    fn score(&self, states: &[EgoState], worker: &mut Worker) -> RolloutScore {
        let s = &self.settings;
        let mut scene = FrameScene {
            obstacles: self.obstacles,
            lookups: self.lookups,
            focus: &mut worker.focus,
            near: &mut worker.near,
            lane_hint: &mut worker.lane_hint,
            frame: self.frame,
            params: &s.params,
            ttc_bound_s: s.config.ttc_bound_s,
        };
        let rules = Rules {
            max_overspeed_mps: s.config.max_overspeed_mps,
            progress: if self.routed {
                Progress::AlongRouteLanes
            } else {
                Progress::PathLength
            },
            ..Rules::along_route(DT_S)
        };
        score_rollout(&mut scene, &self.start, states, &s.params, &rules)
    }

    /// Forward-simulates `points` from the ego and scores the rollout; `None` where the
    /// tracker fails.
    fn track(&self, w: &mut Worker, points: &[[f64; TRAJ_CH]; T_F]) -> Option<RolloutScore> {
        let s = &self.settings;
        s.simulate(w, points, &self.start, s.config.horizon_steps)
            .ok()?;
        // the states are lent out while the worker's look-up buffers score them
        let states = std::mem::take(&mut w.states);
        let score = self.score(&states, w);
        w.states = states;
        Some(score)
    }

    /// Candidate `k` simulated and scored (none where its points are not finite or it cannot
    /// be tracked), and the reasons it adds.
    fn candidate(&self, w: &mut Worker, k: usize) -> (Option<Scored>, u32) {
        let settings = &self.settings;
        let mut reasons = reason::NONE;
        // The kinematic limits on the regressed points are recorded, not a veto: what the
        // vehicle drives is the tracked rollout, which is what gets scored (the network's
        // modes start on the route line, so an ego beside it makes their first points jump
        // sideways, and their paths carry the lane polylines' steering-rate spikes; the
        // tracker absorbs both). Only non-finite points are refused outright.
        if let Err(v) = check_candidate(&self.candidates.trajectories[k], self.v0, &settings.limits)
        {
            reasons |= v.reason();
            if v.limit == crate::limits::Limit::NonFinite {
                return (None, reasons);
            }
        }
        let mut raw = [[0.0f64; TRAJ_CH]; T_F];
        for (dst, src) in raw.iter_mut().zip(&self.candidates.trajectories[k]) {
            *dst = ego_to_map(self.candidates.map_from_ego, *src);
        }
        let retimed = self.retime.then(|| {
            let mut points = [[0.0f64; TRAJ_CH]; T_F];
            retime_jerk_limited(
                &self.retime_from,
                &raw,
                settings.config.engage_jerk_mps3,
                RETIME_COMFORT_SHARE * MAX_LON_ACCEL,
                -RETIME_COMFORT_SHARE * MIN_LON_ACCEL,
                &mut points,
            );
            points
        });
        let first = retimed.as_ref().unwrap_or(&raw);
        let mut pick = self.track(w, first);
        if pick.is_none() {
            reasons |= reason::KINEMATIC_LIMIT;
        }
        let mut points = first;
        // the candidate as regressed where its retiming's rollout collides or leaves the
        // road, kept if its own does not (or if the retiming could not be tracked)
        if retimed.is_some() && !pick.as_ref().is_some_and(RolloutScore::drivable) {
            match self.track(w, &raw) {
                Some(r) if pick.is_none() || r.drivable() => {
                    (pick, points) = (Some(r), &raw);
                }
                Some(_) => {}
                None => reasons |= reason::KINEMATIC_LIMIT,
            }
        }
        let scored = pick.map(|rollout| Scored {
            index: k,
            rollout,
            points: *points,
        });
        (scored, reasons)
    }

    /// The braking proposal (see [`ScoringConfig::brake_decel_mps2`]): a stop from the ego's
    /// box centre along the most probable scored candidate's path, and its tracked rollout's
    /// score.
    fn brake_proposal(&self, w: &mut Worker, first: &Scored) -> Option<Brake> {
        let mut decel = self.settings.config.brake_decel_mps2;
        if decel <= 0.0 {
            return None;
        }
        if let Some(gap_m) = self.obstacles.nearest_stop_line_m() {
            // a red light ahead: stand short of its line, braked into as gently as that allows
            // (the proposal at its own deceleration would stand metres short of it, and the
            // network's modes go on again at the next frame: stop and go)
            let room_m = (gap_m - STOP_LINE_MARGIN_M).max(0.1);
            let v = self.start.speed_mps.max(0.0);
            decel = (STOP_LINE_DECEL_FACTOR * v * v / (2.0 * room_m))
                .clamp(STOP_LINE_MIN_DECEL_MPS2, decel);
        }
        let profile = StopProfile {
            decel_mps2: decel,
            jerk_mps3: kinematics::nuplan::MAX_ABS_LON_JERK_MPS3,
            max_path_offset_m: 2.0,
        };
        let mut points = [[0.0f64; TRAJ_CH]; T_F];
        self.settings
            .stop_along(&self.start, &first.points, &profile, &mut points);
        let rollout = self.track(w, &points)?;
        Some((points, rollout))
    }
}

impl PostProcessor for ScoringPostProcessor {
    fn name(&self) -> &'static str {
        "scoring"
    }

    fn process(
        &mut self,
        candidates: &PlanCandidates,
        frame: Option<&PerceptionFrame>,
        out: &mut SafeTrajectory,
    ) -> Result<Choice, NoCandidate> {
        let mut order = [0usize; K_A];
        let n = rank_by_probability(candidates, &mut order);
        let settings = self.settings;
        let top_k = settings.config.top_k.min(K_A);
        let start = settings.initial_state(candidates, frame);
        let retime = self.engaging(candidates.header.scenario_time_us);
        // the buffers are taken out for the frame so that the workers can borrow them
        let mut obstacles = std::mem::take(&mut self.buffers.obstacles);
        let mut lookups = std::mem::take(&mut self.buffers.lookups);
        lookups.build(frame);
        let mut scored = std::mem::take(&mut self.buffers.scored);
        obstacles.fill(
            candidates,
            frame,
            settings.config.horizon_steps,
            AgentFutures::PredictedAndConstantVelocity,
            settings.red_light_max_decel_mps2,
        );
        scored.clear();
        let ctx = FrameCtx {
            settings,
            candidates,
            frame,
            obstacles: &obstacles,
            lookups: &lookups,
            start,
            retime_from: settings.center_start(&start),
            retime,
            // once per frame: whether progress is measured along the route
            routed: frame.is_some_and(has_route_lanes),
            v0: frame.map(ego_speed_mps),
        };
        let mut reasons = reason::NONE;
        // the most probable candidate that can be simulated, on this thread
        let mut next = 0;
        {
            let w = self.buffers.workers[0]
                .0
                .get_mut()
                .unwrap_or_else(PoisonError::into_inner);
            while next < n && scored.is_empty() {
                let (s, r) = ctx.candidate(w, order[next]);
                reasons |= r;
                scored.extend(s);
                next += 1;
            }
        }
        // the braking proposal is only published where the choice is not drivable, which the
        // kept first candidate is; and a kept first candidate is published whatever the others
        // score: they are not simulated (the usual frame: one rollout instead of 24)
        let brake = if keeps_first(&settings.config, &scored) {
            None
        } else {
            if let Some(first) = scored.first() {
                let r = &first.rollout;
                tracing::trace!(
                    candidate = first.index,
                    collision_step = r.collision_step,
                    off_road = r.off_road,
                    direction = r.direction_multiplier,
                    ttc_ok = r.ttc_ok,
                    "the most probable candidate is not kept: every candidate is scored"
                );
            }
            // the others and the braking proposal, dealt out over the threads in turn (the
            // proposal as one more candidate); merged back in probability order below, so the
            // answer is the same on any number of threads
            let rest = &order[next..n];
            let first = scored.first();
            let workers = &self.buffers.workers[..self.helpers.threads()];
            let threads = workers.len();
            let brake_on = rest.len() % threads;
            self.helpers.run(&|i| {
                let mut w = workers[i].lock();
                w.results.clear();
                w.brake = None;
                for &k in rest.iter().skip(i).step_by(threads) {
                    let result = ctx.candidate(&mut w, k);
                    w.results.push(result);
                }
                if i == brake_on
                    && let Some(first) = first
                {
                    w.brake = ctx.brake_proposal(&mut w, first);
                }
            });
            for j in 0..rest.len() {
                if scored.len() == top_k {
                    break;
                }
                let w = workers[j % threads].lock();
                let (s, r) = &w.results[j / threads];
                reasons |= r;
                scored.extend(s);
            }
            workers[brake_on].lock().brake.take()
        };
        let result = choose(
            &settings,
            candidates,
            &start,
            Proposals {
                scored: &scored,
                brake: brake.as_ref(),
            },
            n,
            reasons,
            out,
        );
        if settings.config.compensation_rounds > 0
            && result
                .as_ref()
                .is_ok_and(|c| c.status != plan_status::EMERGENCY_STOP)
        {
            let w = self.buffers.workers[0]
                .0
                .get_mut()
                .unwrap_or_else(PoisonError::into_inner);
            settings.compensate(w, &start, &mut out.points);
        }
        if tracing::enabled!(tracing::Level::DEBUG) {
            let first = scored.first().map(|s| &s.rollout);
            tracing::debug!(
                scenario_time_us = candidates.header.scenario_time_us,
                most_probable = order[0],
                published = result.as_ref().map_or(-2, |c| c.candidate_index),
                status = result.as_ref().map_or(-1, |c| i32::from(c.status)),
                first_collision_step = first.and_then(|r| r.collision_step),
                first_ttc_ok = first.map(|r| r.ttc_ok),
                first_off_road = first.map(|r| r.off_road),
                scored = scored.len(),
                "frame"
            );
        }
        self.buffers.obstacles = obstacles;
        self.buffers.lookups = lookups;
        self.buffers.scored = scored;
        result
    }
}

/// What a frame's scoring produced: the candidates' rollouts, most probable first, and the
/// braking proposal's (its points and score).
struct Proposals<'a> {
    scored: &'a [Scored],
    brake: Option<&'a Brake>,
}

/// Whether the most probable scored candidate is kept (see
/// [`ScoringConfig::keep_most_probable_when_safe`]): its rollout has no at-fault collision,
/// stays on the drivable area (unless [`ScoringConfig::keep_most_probable_off_road`]), drives
/// with the lane and keeps the time to collision.
/// `scored` is in probability order, so its first entry is the most probable candidate.
fn keeps_first(config: &ScoringConfig, scored: &[Scored]) -> bool {
    config.keep_most_probable_when_safe
        && scored.first().is_some_and(|s| {
            let r = &s.rollout;
            let on_road = !r.off_road || config.keep_most_probable_off_road;
            r.collision_step.is_none() && on_road && r.direction_multiplier == 1.0 && r.ttc_ok
        })
}

/// The best of the `scored` rollouts of the `n` candidates (see the module docs), written into
/// `out`; or the braking proposal; or the emergency stop; or none.
fn choose(
    settings: &Settings,
    candidates: &PlanCandidates,
    start: &EgoState,
    proposals: Proposals<'_>,
    n: usize,
    mut reasons: u32,
    out: &mut SafeTrajectory,
) -> Result<Choice, NoCandidate> {
    let Proposals { scored, brake } = proposals;
    let config = &settings.config;
    if scored.is_empty() {
        if n == 0 {
            reasons |= reason::NO_CANDIDATES;
        }
        return Err(NoCandidate { reasons });
    }
    let max_progress = scored
        .iter()
        .map(|s| s.rollout.progress_m)
        .fold(0.0, f64::max);
    let p_max = scored
        .iter()
        .map(|s| f64::from(candidates.probabilities[s.index]))
        .fold(0.0, f64::max);
    let score = |k: usize, r: &RolloutScore| -> f64 {
        let progress = progress_ratio(r.progress_m, max_progress, PROGRESS_SCORE_THRESHOLD_M);
        let p = if p_max > 0.0 {
            f64::from(candidates.probabilities[k]) / p_max
        } else {
            0.0
        };
        r.multiplier() * r.weighted(&Weights::NUPLAN, progress) + config.probability_weight * p
    };
    let keep_first = keeps_first(config, scored);
    let mut best = 0;
    let mut best_score = f64::NEG_INFINITY;
    for (i, s) in scored.iter().enumerate() {
        let (k, r) = (s.index, &s.rollout);
        let value = score(k, r);
        tracing::trace!(candidate = k, score = value, "scored");
        if r.collision_step.is_some() {
            reasons |= reason::COLLISION_RISK;
        }
        // ipc-types has no wrong-way bit yet: driving against the lane is reported as
        // leaving the drivable area (both are nuPlan multipliers on the map)
        if r.off_road || r.direction_multiplier == 0.0 {
            reasons |= reason::OFF_ROAD;
        }
        if value > best_score {
            (best, best_score) = (i, value);
        }
    }
    if keep_first {
        best = 0;
    }
    let chosen = &scored[best];
    let r = &chosen.rollout;
    if keep_first || (r.collision_step.is_none() && !r.off_road && r.direction_multiplier > 0.0) {
        out.points = chosen.points;
        return Ok(Choice {
            status: plan_status::CANDIDATE,
            candidate_index: chosen.index as i32,
            probability: candidates.probabilities[chosen.index],
            reasons,
        });
    }
    if let Some((points, r)) = brake
        && r.collision_step.is_none()
        && !r.off_road
        && r.direction_multiplier > 0.0
    {
        // every candidate would collide or leave the road, braking along the path would not
        out.points = *points;
        return Ok(Choice {
            status: plan_status::STOP,
            candidate_index: -1,
            probability: 0.0,
            reasons: reasons | reason::COLLISION_RISK,
        });
    }
    if tracing::enabled!(tracing::Level::DEBUG) {
        let collide = scored.iter().filter(|s| s.rollout.collision_step.is_some());
        tracing::debug!(
            candidates = scored.len(),
            colliding = collide.clone().count(),
            earliest_collision_step = collide.filter_map(|s| s.rollout.collision_step).min(),
            off_road = scored.iter().filter(|s| s.rollout.off_road).count(),
            wrong_way = scored
                .iter()
                .filter(|s| s.rollout.direction_multiplier == 0.0)
                .count(),
            brake_collides = brake.map(|(_, r)| r.collision_step.is_some()),
            "no candidate's rollout is safe"
        );
    }
    let imminent = (config.emergency_horizon_s / DT_S).round() as usize;
    if scored
        .iter()
        .all(|s| s.rollout.collision_step.is_some_and(|t| t < imminent))
    {
        // Every rollout hits something within the emergency horizon: brake hard along the
        // most probable candidate's path, from the ego's box centre (the published reference).
        let hard = StopProfile {
            decel_mps2: config.emergency_decel_mps2,
            jerk_mps3: 30.0,
            max_path_offset_m: 2.0,
        };
        settings.stop_along(start, &scored[0].points, &hard, &mut out.points);
        return Ok(Choice {
            status: plan_status::EMERGENCY_STOP,
            candidate_index: -1,
            probability: 0.0,
            reasons: reasons | reason::COLLISION_RISK,
        });
    }
    if config.drive_latest_contact {
        // `scored` is in probability order: of equally late contacts the first is kept. A
        // contact within the emergency horizon is never driven into: that every rollout has
        // one is the emergency stop's case above, and where only rollouts off the road or
        // against the lane are clear of it, the supervisor's fallback answers
        let at = |s: &Scored| s.rollout.collision_step.unwrap_or(usize::MAX);
        let latest = scored
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.rollout.off_road && s.rollout.direction_multiplier > 0.0)
            .max_by(|(i, a), (j, b)| at(a).cmp(&at(b)).then(j.cmp(i)))
            .filter(|(_, s)| at(s) >= imminent);
        if let Some((_, chosen)) = latest {
            out.points = chosen.points;
            return Ok(Choice {
                status: plan_status::CANDIDATE,
                candidate_index: chosen.index as i32,
                probability: candidates.probabilities[chosen.index],
                reasons: reasons | reason::COLLISION_RISK,
            });
        }
    }
    Err(NoCandidate { reasons })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checks::on_a_lane;
    use crate::limits::tests_fixtures::{candidates, frame, left_curve_100m};
    use crate::retime::tests::jerk_of;

    fn stopped_car_at(f: &mut PerceptionFrame, x: f64) {
        f.static_count = 1;
        f.statics[0] = FrameStatic {
            track_id: 7,
            x,
            y: 0.0,
            heading: 0.0,
            length_m: 4.5,
            width_m: 2.0,
            kind: static_kind::PARKED_VEHICLE,
            _pad: [0; 7],
        };
    }

    #[test]
    fn the_soft_engagement_is_refused_out_of_range() {
        for (ramp, jerk) in [
            (-1.0, 3.5),
            (11.0, 3.5),
            (2.0, 0.0),
            (2.0, 4.2),
            (f64::NAN, 3.5),
        ] {
            let c = ScoringConfig {
                engage_ramp_s: ramp,
                engage_jerk_mps3: jerk,
                ..ScoringConfig::default()
            };
            assert!(c.validate().is_err(), "ramp {ramp} s, jerk {jerk} accepted");
        }
        assert!(ScoringConfig::default().validate().is_ok());
    }

    /// One frame through a post-processor engaged long ago (past the soft-engagement ramp).
    fn run(
        c: &PlanCandidates,
        f: &PerceptionFrame,
    ) -> (Result<Choice, NoCandidate>, Box<SafeTrajectory>) {
        run_with(ScoringConfig::default(), c, f)
    }

    /// One frame through a stage of `config`, engaged for a minute already (no retiming).
    fn run_with(
        config: ScoringConfig,
        c: &PlanCandidates,
        f: &PerceptionFrame,
    ) -> (Result<Choice, NoCandidate>, Box<SafeTrajectory>) {
        let mut p = ScoringPostProcessor::new(KinematicLimits::default(), config);
        p.engaged_at_us = Some(c.header.scenario_time_us - 60_000_000);
        p.last_frame_us = Some(c.header.scenario_time_us - 100_000);
        let mut out = SafeTrajectory::boxed_zeroed();
        let r = p.process(c, Some(f), &mut out);
        (r, out)
    }

    #[test]
    fn an_open_road_takes_the_most_probable_candidate() {
        let (r, out) = run(&candidates(), &frame());
        let choice = r.expect("a candidate");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::CANDIDATE, 0)
        );
        assert_eq!(choice.reasons, reason::NONE);
        assert!((out.points[T_F - 1][0] - 80.0).abs() < 1e-3);
    }

    fn map_points(c: &PlanCandidates, k: usize) -> [[f64; TRAJ_CH]; T_F] {
        let mut out = [[0.0f64; TRAJ_CH]; T_F];
        for (d, s) in out.iter_mut().zip(&c.trajectories[k]) {
            *d = ego_to_map(c.map_from_ego, *s);
        }
        out
    }

    #[test]
    fn on_engagement_a_candidate_braking_at_once_is_published_retimed_then_as_regressed() {
        // every candidate brakes at 3 m/s^2 from its first point (a step from the ego's 0)
        let mut c = candidates();
        for k in 0..K_A {
            c.trajectories[k] = crate::limits::straight(10.0, -3.0);
        }
        let f = frame();
        let mut p = ScoringPostProcessor::new(KinematicLimits::default(), ScoringConfig::default());
        let mut out = SafeTrajectory::boxed_zeroed();
        let raw = map_points(&c, 0);
        assert!(jerk_of(&raw, 10.0, 0.0) > 25.0);
        let choice = p.process(&c, Some(&f), &mut out).expect("a candidate");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::CANDIDATE, 0)
        );
        // the first frame: the path kept, the onset spread within 3.5 m/s^3, a later stop
        let j = jerk_of(&out.points, 10.0, 0.0);
        assert!(j <= 3.5 + 1e-6, "published jerk {j}");
        for q in &out.points {
            assert!(
                q[1].abs() < 1e-6 && q[2].abs() < 1e-6,
                "off the path: {q:?}"
            );
        }
        let end = out.points[T_F - 1];
        assert_eq!(end[3], 0.0);
        assert!((16.7..25.0).contains(&end[0]), "stops at {}", end[0]);
        // 1.9 s later still within the ramp; at 2 s past it, the candidate as regressed
        for (dt_us, retimed) in [(1_900_000, true), (2_000_000, false)] {
            let mut later = c.clone();
            later.header.scenario_time_us = c.header.scenario_time_us + dt_us;
            // frames every 0.1 s in between, so that the engagement is not restarted
            p.last_frame_us = Some(later.header.scenario_time_us - 100_000);
            p.process(&later, Some(&f), &mut out).expect("a candidate");
            assert_eq!(out.points != raw, retimed, "{dt_us} us after engaging");
        }
        // frames that stop for more than 0.5 s engage again
        let mut back = c.clone();
        back.header.scenario_time_us = c.header.scenario_time_us + 2_700_000;
        p.process(&back, Some(&f), &mut out).expect("a candidate");
        assert_ne!(out.points, raw, "no soft engagement after a 0.6 s gap");
    }

    #[test]
    fn a_retiming_that_would_collide_gives_way_to_the_candidate_as_regressed() {
        // every candidate stops hard (6 m/s^2 at once, 8.3 m) short of a car stopped 20 m
        // ahead; retimed within the jerk bound it would run into it, as regressed it does not
        let mut f = frame();
        stopped_car_at(&mut f, 20.0);
        let mut c = candidates();
        for k in 0..K_A {
            c.trajectories[k] = crate::limits::straight(10.0, -6.0);
        }
        let mut p = ScoringPostProcessor::new(KinematicLimits::default(), ScoringConfig::default());
        let mut out = SafeTrajectory::boxed_zeroed();
        let choice = p.process(&c, Some(&f), &mut out).expect("a candidate");
        assert_eq!(choice.status, plan_status::CANDIDATE);
        assert_eq!(out.points, map_points(&c, choice.candidate_index as usize));
        // the retiming itself would have driven past 17 m before stopping
        let start = p.settings.initial_state(&c, Some(&f));
        let mut retimed = [[0.0f64; TRAJ_CH]; T_F];
        retime_jerk_limited(
            &p.settings.center_start(&start),
            &map_points(&c, 0),
            3.5,
            RETIME_COMFORT_SHARE * MAX_LON_ACCEL,
            -RETIME_COMFORT_SHARE * MIN_LON_ACCEL,
            &mut retimed,
        );
        let stop = retimed.iter().find(|q| q[3] == 0.0).map(|q| q[0]);
        assert!(
            stop.is_some_and(|x| x > 17.0),
            "the retiming stops at {stop:?}"
        );
    }

    #[test]
    fn a_stopped_car_ahead_picks_the_braking_candidate() {
        let mut f = frame();
        stopped_car_at(&mut f, 30.0);
        let (r, _) = run(&candidates(), &f);
        let choice = r.expect("the braking candidate");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::CANDIDATE, 1)
        );
        assert_ne!(choice.reasons & reason::COLLISION_RISK, 0);
    }

    #[test]
    fn a_red_light_ahead_is_stood_for_at_its_line_braked_into_gently() {
        // every candidate cruises through a red light 30 m ahead (the route's second lane
        // starts there); the braking proposal stands short of its line, not metres before it
        let mut c = candidates();
        c.trajectories[1] = c.trajectories[0];
        let mut f = frame();
        f.lane_count = 2;
        f.lanes[1] = f.lanes[0];
        for (i, (x0, x1)) in [(-20.0f32, 30.0f32), (30.0, 300.0)].into_iter().enumerate() {
            let lane = &mut f.lanes[i];
            for line in [
                &mut lane.centerline,
                &mut lane.left_boundary,
                &mut lane.right_boundary,
            ] {
                line.points[0][0] = x0;
                line.points[1][0] = x1;
            }
            lane.on_route = 1;
            lane.route_index = i as u8 + 1;
        }
        f.lanes[1].traffic_light = traffic_light::RED;
        let (r, out) = run(&c, &f);
        let choice = r.expect("the braking proposal");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::STOP, -1)
        );
        let last = out.points[T_F - 1];
        assert_eq!(last[3], 0.0);
        let front = last[0] + 0.5 * EgoShape::of(Some(&f)).length_m;
        assert!(front < 30.0 && front > 26.0, "the front stands at {front}");
        let hardest = out
            .points
            .windows(2)
            .map(|w| (w[0][3] - w[1][3]) / DT_S)
            .fold(0.0f64, f64::max);
        assert!(hardest < 2.5, "braked at {hardest} m/s^2");
        // green: the candidates drive on
        f.lanes[1].traffic_light = traffic_light::GREEN;
        let (r, _) = run(&c, &f);
        assert_eq!(r.expect("a candidate").status, plan_status::CANDIDATE);
    }

    #[test]
    fn every_candidate_colliding_brakes_along_the_path() {
        // every candidate cruises into a car stopped 25 m ahead (the contact 2 s away, after
        // the emergency horizon); braking at 4 m/s^2 stops short of it
        let mut c = candidates();
        c.trajectories[1] = c.trajectories[0];
        let mut f = frame();
        stopped_car_at(&mut f, 25.0);
        let (r, out) = run(&c, &f);
        let choice = r.expect("the braking proposal");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::STOP, -1)
        );
        assert_ne!(choice.reasons & reason::COLLISION_RISK, 0);
        assert_eq!(out.points[T_F - 1][3], 0.0);
        assert!(
            out.points[T_F - 1][0] < 25.0 - 2.25 - 2.0,
            "{:?}",
            out.points[T_F - 1]
        );
        // without the proposal, nor the latest contact, nothing is safe: the supervisor's
        // fallback would answer
        let off = ScoringConfig {
            brake_decel_mps2: 0.0,
            drive_latest_contact: false,
            ..ScoringConfig::default()
        };
        let r = run_with(off, &c, &f).0;
        assert_ne!(
            r.expect_err("nothing safe").reasons & reason::COLLISION_RISK,
            0
        );
    }

    #[test]
    fn a_contact_within_the_emergency_horizon_is_not_driven_into_when_only_an_off_road_rollout_is_clear()
     {
        // candidates 0 and 1 meet a contact at step 5 (within the emergency horizon's 10);
        // candidate 2 meets none but leaves the road, so not every rollout collides and the
        // emergency stop's case does not hold: the latest on-road contact is too early to drive
        let c = candidates();
        let f = frame();
        let p = ScoringPostProcessor::new(KinematicLimits::default(), ScoringConfig::default());
        let start = p.settings.initial_state(&c, Some(&f));
        let rollout = |collision_step: Option<usize>, off_road: bool| RolloutScore {
            collision_step,
            collision_multiplier: if collision_step.is_some() { 0.0 } else { 1.0 },
            off_road,
            progress_m: 20.0,
            ttc_ok: collision_step.is_none(),
            speed_score: 1.0,
            comfortable: true,
            direction_multiplier: 1.0,
        };
        let scored: Vec<Scored> = [(Some(5), false), (Some(5), false), (None, true)]
            .into_iter()
            .enumerate()
            .map(|(k, (step, off_road))| Scored {
                index: k,
                rollout: rollout(step, off_road),
                points: map_points(&c, k),
            })
            .collect();
        let mut out = SafeTrajectory::boxed_zeroed();
        let proposals = Proposals {
            scored: &scored,
            brake: None,
        };
        let r = choose(&p.settings, &c, &start, proposals, 3, 0, &mut out);
        let refused = r.expect_err("no candidate: the supervisor's fallback answers");
        assert_ne!(refused.reasons & reason::COLLISION_RISK, 0);
        assert_ne!(refused.reasons & reason::OFF_ROAD, 0);
    }

    #[test]
    fn when_every_rollout_collides_after_the_emergency_horizon_the_latest_contact_is_driven() {
        // the scene above without the braking proposal: every candidate cruises at 10 m/s into
        // the car stopped 25 m ahead, candidate 5 at 7 m/s, so its contact comes last
        let mut c = candidates();
        c.trajectories[1] = c.trajectories[0];
        c.trajectories[5] = crate::limits::straight(7.0, 0.0);
        let mut f = frame();
        stopped_car_at(&mut f, 25.0);
        let config = ScoringConfig {
            brake_decel_mps2: 0.0,
            ..ScoringConfig::default()
        };
        let (r, out) = run_with(config, &c, &f);
        let choice = r.expect("the latest contact");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::CANDIDATE, 5)
        );
        assert_ne!(choice.reasons & reason::COLLISION_RISK, 0);
        assert_eq!(out.points, map_points(&c, 5));
        // equally late contacts: the more probable is driven
        c.trajectories[5] = c.trajectories[0];
        let choice = run_with(config, &c, &f).0.expect("the latest contact");
        assert_eq!(choice.candidate_index, 0);
        // a contact within the emergency horizon in every rollout is still the emergency stop
        stopped_car_at(&mut f, 9.0);
        let choice = run_with(config, &c, &f).0.expect("an emergency stop");
        assert_eq!(choice.status, plan_status::EMERGENCY_STOP);
    }

    #[test]
    fn a_candidate_jumping_onto_the_line_is_judged_by_its_tracked_rollout() {
        // the ego 0.9 m left of the lane centre; every candidate starts on the centre at once
        // (a sideways jump the kinematic limits refuse): its tracked rollout joins the line
        // smoothly and is safe, so the candidate is published as regressed, the refusal of its
        // points recorded
        let mut f = frame();
        f.ego.history[T_H - 1].y = 0.9;
        f.lanes[0].left_boundary.points[..2].copy_from_slice(&[[-20.0, 3.0], [300.0, 3.0]]);
        f.lanes[0].right_boundary.points[..2].copy_from_slice(&[[-20.0, -3.0], [300.0, -3.0]]);
        let mut c = candidates();
        c.map_from_ego = [0.0, 0.9, 0.0];
        for k in 0..K_A {
            for p in c.trajectories[k].iter_mut() {
                p[1] = -0.9;
            }
        }
        assert!(
            check_candidate(&c.trajectories[0], Some(10.0), &KinematicLimits::default()).is_err()
        );
        let (r, out) = run(&c, &f);
        let choice = r.expect("the most probable candidate");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::CANDIDATE, 0)
        );
        assert_ne!(choice.reasons & reason::KINEMATIC_LIMIT, 0);
        for (p, q) in out.points.iter().zip(&c.trajectories[0]) {
            assert_eq!(*p, ego_to_map(c.map_from_ego, *q));
        }
    }

    #[test]
    fn a_corner_within_nuplans_allowance_is_on_the_road() {
        // the ego 0.8 m left of the centre of a 3.5 m lane, driving straight on: its left
        // corners 0.2 m beyond the boundary, inside nuPlan's 0.3 m; 0.5 m left of that, beyond
        // (with the most probable candidate not kept off the road: by default it is kept, and
        // the plan says so)
        let run_at = |y: f64, keep_most_probable_off_road: bool| {
            let mut f = frame();
            f.ego.history[T_H - 1].y = y;
            let mut c = candidates();
            c.map_from_ego = [0.0, y, 0.0];
            let config = ScoringConfig {
                keep_most_probable_off_road,
                ..ScoringConfig::default()
            };
            run_with(config, &c, &f).0
        };
        let inside = run_at(0.8, false).expect("the most probable candidate");
        assert_eq!(
            (inside.status, inside.candidate_index),
            (plan_status::CANDIDATE, 0)
        );
        assert_eq!(inside.reasons & reason::OFF_ROAD, 0);
        let beyond = run_at(1.3, false).expect_err("every candidate off the road");
        assert_ne!(beyond.reasons & reason::OFF_ROAD, 0);
        let kept = run_at(1.3, true).expect("the most probable candidate");
        assert_eq!(
            (kept.status, kept.candidate_index),
            (plan_status::CANDIDATE, 0)
        );
        assert_ne!(kept.reasons & reason::OFF_ROAD, 0);
    }

    #[test]
    fn a_parked_car_touching_the_ego_is_still_an_obstacle() {
        // a static object the ego's front already overlaps: only road users in contact are
        // left out, so every candidate collides at once and the stage brakes hard
        let mut f = frame();
        stopped_car_at(&mut f, 4.0);
        let (r, _) = run(&candidates(), &f);
        assert_eq!(
            r.expect("an emergency stop").status,
            plan_status::EMERGENCY_STOP
        );
    }

    #[test]
    fn a_car_already_touching_the_side_is_no_emergency() {
        // a car overlapping the ego's left side now, at the ego's speed (the contact has
        // happened): it is not checked, so the most probable candidate goes on
        let mut f = frame();
        f.agent_count = 1;
        let a = &mut f.agents[0];
        a.track_id = 9;
        a.history_valid = [1; T_H];
        a.history[T_H - 1] = MapState {
            x: -1.0,
            y: 2.0,
            heading: 0.0,
            vx: 10.0,
            vy: 0.0,
        };
        a.length_m = 4.5;
        a.width_m = 2.0;
        let (r, _) = run(&candidates(), &f);
        let choice = r.expect("a candidate");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::CANDIDATE, 0)
        );
    }

    #[test]
    fn a_car_right_in_front_triggers_the_emergency_stop() {
        let mut f = frame();
        stopped_car_at(&mut f, 9.0);
        let (r, out) = run(&candidates(), &f);
        let choice = r.expect("an emergency stop");
        assert_eq!(choice.status, plan_status::EMERGENCY_STOP);
        assert_eq!(choice.candidate_index, -1);
        assert_ne!(choice.reasons & reason::COLLISION_RISK, 0);
        // braking hard: slower than the comfortable 3 m/s^2 stop after 1 s
        assert!(out.points[9][3] < 10.0 - 3.0, "{}", out.points[9][3]);
        assert_eq!(out.points[T_F - 1][3], 0.0);
    }

    #[test]
    fn a_safe_most_probable_candidate_is_kept_over_a_better_rule_score() {
        // the braking candidate 1 made the most probable: its rollout is safe (nothing on the
        // road), so it is kept, although the rule score ranks the cruise (more progress, no
        // jerk into the braking) higher; with the policy off the rule score decides
        let mut c = candidates();
        c.probabilities[0] = 0.3;
        c.probabilities[1] = 0.6;
        let (r, _) = run(&c, &frame());
        let choice = r.expect("a candidate");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::CANDIDATE, 1)
        );
        let config = ScoringConfig {
            keep_most_probable_when_safe: false,
            ..ScoringConfig::default()
        };
        let choice = run_with(config, &c, &frame()).0.expect("a candidate");
        assert_eq!(choice.candidate_index, 0);
    }

    #[test]
    fn a_safe_most_probable_candidate_is_published_without_judging_the_others() {
        // the braking candidate 1 most probable and safe, the cruise behind it running into a
        // car stopped 30 m ahead: the cruise is not simulated, so its collision is not among
        // the reasons; with the policy off every candidate is judged and it is
        let mut c = candidates();
        c.probabilities[0] = 0.3;
        c.probabilities[1] = 0.6;
        let mut f = frame();
        stopped_car_at(&mut f, 30.0);
        let (r, _) = run(&c, &f);
        let choice = r.expect("a candidate");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::CANDIDATE, 1)
        );
        assert_eq!(choice.reasons & reason::COLLISION_RISK, 0);
        let config = ScoringConfig {
            keep_most_probable_when_safe: false,
            ..ScoringConfig::default()
        };
        let choice = run_with(config, &c, &f).0.expect("a candidate");
        assert_eq!(choice.candidate_index, 1);
        assert_ne!(choice.reasons & reason::COLLISION_RISK, 0);
    }

    #[test]
    fn leaving_the_lane_loses_to_staying_in_it() {
        let mut c = candidates();
        // candidate 0: a 100 m radius left curve, out of the 3.5 m lane within 2 s; with the
        // most probable candidate not kept off the road, or not kept at all, the score decides
        c.trajectories[0] = left_curve_100m();
        for config in [
            ScoringConfig {
                keep_most_probable_off_road: false,
                ..ScoringConfig::default()
            },
            ScoringConfig {
                keep_most_probable_when_safe: false,
                ..ScoringConfig::default()
            },
        ] {
            let choice = run_with(config, &c, &frame()).0.expect("a candidate");
            assert_ne!(choice.candidate_index, 0, "{config:?}");
            assert_ne!(choice.reasons & reason::OFF_ROAD, 0);
        }
    }

    #[test]
    fn a_most_probable_candidate_leaving_the_lane_is_kept_with_the_off_road_reason() {
        // the curve above as the most probable candidate, by default: its only failing check is
        // the drivable area's, so it is published, and the plan says so
        let mut c = candidates();
        c.trajectories[0] = left_curve_100m();
        let (r, out) = run(&c, &frame());
        let choice = r.expect("the most probable candidate");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::CANDIDATE, 0)
        );
        assert_ne!(choice.reasons & reason::OFF_ROAD, 0);
        assert_eq!(out.points, map_points(&c, 0));
        // a collision still vetoes it: a car stopped on the curve 25 m ahead
        let mut f = frame();
        stopped_car_at(&mut f, 25.0);
        f.statics[0].y = f64::from(left_curve_100m()[24][1]);
        let choice = run(&c, &f).0.expect("a candidate");
        assert_ne!(choice.candidate_index, 0);
    }

    #[test]
    fn driving_against_the_lane_loses() {
        // the only lane runs towards -x: every candidate drives more than 6 m against it within
        // its first second (10 m/s), so none is safe; the same scene on a +x lane is fine
        let mut f = frame();
        let lane = &mut f.lanes[0];
        lane.centerline.points[..2].copy_from_slice(&[[300.0, 0.0], [-20.0, 0.0]]);
        let (r, _) = run(&candidates(), &f);
        // multiplier 0 for all and no collision: no emergency, the supervisor falls back
        assert_eq!(
            r,
            Err(NoCandidate {
                reasons: reason::OFF_ROAD
            })
        );
        let (r, _) = run(&candidates(), &frame());
        assert!(r.is_ok());
    }

    /// Candidate `k` of `c` (map frame) tracked from the ego of `f` by a default stage: the
    /// stage, the start, the points and the rollout's states.
    fn tracked(
        c: &PlanCandidates,
        k: usize,
        f: &PerceptionFrame,
    ) -> (
        ScoringPostProcessor,
        EgoState,
        [[f64; TRAJ_CH]; T_F],
        Vec<EgoState>,
    ) {
        let p = ScoringPostProcessor::new(KinematicLimits::default(), ScoringConfig::default());
        let start = p.settings.initial_state(c, Some(f));
        let mut points = [[0.0f64; TRAJ_CH]; T_F];
        for (dst, src) in points.iter_mut().zip(&c.trajectories[k]) {
            *dst = ego_to_map(c.map_from_ego, *src);
        }
        let mut w = Worker::new(&ScoringConfig::default());
        let horizon = ScoringConfig::default().horizon_steps;
        let states = p
            .settings
            .simulate(&mut w, &points, &start, horizon)
            .expect("tracked")
            .to_vec();
        (p, start, points, states)
    }

    /// Simulates candidate `k` the way `process` does and returns, per simulated step, the
    /// box-centre pose and the footprint, next to the candidate's own map-frame point.
    fn simulated_boxes(
        c: &PlanCandidates,
        k: usize,
        f: &PerceptionFrame,
    ) -> Vec<(Pose2, OrientedBox, [f64; TRAJ_CH])> {
        let (p, _, points, states) = tracked(c, k, f);
        let params = p.settings.params;
        states
            .iter()
            .zip(&points)
            .map(|(s, q)| (s.center_pose(&params), s.footprint(&params), *q))
            .collect()
    }

    #[test]
    fn a_straight_candidate_is_tracked_by_its_box_centre() {
        // the ego's box centre on the lane centreline, a 10 m/s candidate straight along it: the
        // simulated box centre stays on the candidate (a rear-axle tracker handed the box-centre
        // points as they are ran 1.46 m ahead of them)
        let f = frame();
        let c = candidates();
        let boxes = simulated_boxes(&c, 0, &f);
        assert_eq!(boxes.len(), ScoringConfig::default().horizon_steps);
        for (t, (centre, footprint, q)) in boxes.iter().enumerate() {
            assert!(centre.y_m.abs() < 0.02, "step {t}: lateral {}", centre.y_m);
            assert!(
                (centre.x_m - q[0]).abs() < 0.05,
                "step {t}: box centre at {} m, candidate at {} m",
                centre.x_m,
                q[0]
            );
            for p in footprint.corners() {
                assert!(on_a_lane(p, &f), "step {t}: corner {p:?} off the lane");
            }
        }
    }

    #[test]
    fn the_footprint_checked_is_the_candidates_box() {
        // The lane ends 43.3 m ahead of the ego's centre. The 10 m/s candidates' centres reach
        // 40 m in the 4 s simulated, their box's front 42.59 m: on the lane. Scored 1.46 m too
        // far ahead, the front would cross the lane's end, and only the braking candidate 1
        // would be left.
        let mut f = frame();
        let lane = &mut f.lanes[0];
        lane.centerline.points[1] = [43.3, 0.0];
        lane.left_boundary.points[1] = [43.3, 1.75];
        lane.right_boundary.points[1] = [43.3, -1.75];
        let c = candidates();
        let boxes = simulated_boxes(&c, 0, &f);
        let (_, last, _) = boxes.last().expect("steps");
        let front = last.corners()[0][0];
        let expected = 40.0 + 0.5 * VehicleParams::pacifica().length_m();
        assert!((front - expected).abs() < 0.05, "front bumper at {front} m");
        let (r, _) = run(&c, &f);
        let choice = r.expect("a candidate");
        assert_eq!(
            (choice.status, choice.candidate_index),
            (plan_status::CANDIDATE, 0)
        );
        assert_eq!(choice.reasons, reason::NONE);
    }

    /// What the tracker compensation makes of candidate 0 along `path(s)` (x, y, heading at
    /// `s` m along it) at `v`, the ego at the origin heading +x at `v`, no lanes: the published
    /// plan with one round and with none, the candidate's points, and the rollouts (rear axle,
    /// [`COMPENSATION_STEPS`]) of the candidate and of the compensated plan.
    struct Compensated {
        p: ScoringPostProcessor,
        points: [[f64; TRAJ_CH]; T_F],
        with: Box<SafeTrajectory>,
        without: Box<SafeTrajectory>,
        plain: Vec<EgoState>,
        compensated: Vec<EgoState>,
    }

    /// A frame with no lanes, the ego at the origin heading +x with velocity (`vx`, `vy`).
    fn open_frame(vx: f64, vy: f64) -> Box<PerceptionFrame> {
        let mut f = frame();
        f.lane_count = 0;
        f.ego.history[T_H - 1] = MapState {
            x: 0.0,
            y: 0.0,
            heading: 0.0,
            vx,
            vy,
        };
        f
    }

    fn compensated(v: f64, path: impl Fn(f64) -> [f64; 3]) -> Compensated {
        let f = open_frame(v, 0.0);
        let mut c = candidates();
        for (t, p) in c.trajectories[0].iter_mut().enumerate() {
            let [x, y, h] = path(v * (t + 1) as f64 * DT_S);
            *p = [x as f32, y as f32, h as f32, v as f32];
        }
        let (p, start, points, mut plain) = tracked(&c, 0, &f);
        plain.truncate(COMPENSATION_STEPS);
        let config = ScoringConfig {
            compensation_rounds: 1,
            ..ScoringConfig::default()
        };
        let (r, with) = run_with(config, &c, &f);
        assert_eq!(r.expect("a candidate").candidate_index, 0);
        let (_, without) = run_with(ScoringConfig::default(), &c, &f);
        let mut w = Worker::new(&ScoringConfig::default());
        let compensated = p
            .settings
            .simulate(&mut w, &with.points, &start, COMPENSATION_STEPS)
            .expect("tracked")
            .to_vec();
        Compensated {
            p,
            points,
            with,
            without,
            plain,
            compensated,
        }
    }

    #[test]
    fn the_tracker_compensation_brings_the_rollout_onto_the_chosen_path() {
        // A straight candidate 0.6 m left of the ego, parallel to its heading: nuPlan's LQR
        // (heading weighed 10, lateral error 1) closes the gap slowly. With one round of the
        // compensation the published plan is moved beyond the path where the rollout lags,
        // and its own rollout lies nearer the candidate's path than the candidate's does.
        let r = compensated(6.0, |s| [s, 0.6, 0.0]);
        assert_eq!(
            r.without.points, r.points,
            "off by default: the candidate as it is"
        );
        assert!(
            r.with.points[0][1] > 0.6 + 0.05,
            "moved beyond the path: {:?}",
            r.with.points[0]
        );
        let params = &r.p.settings.params;
        let miss = |states: &[EgoState]| -> f64 {
            states[5..]
                .iter()
                .map(|s| (s.center_pose(params).y_m - 0.6).abs())
                .sum::<f64>()
        };
        let (before, after) = (miss(&r.plain), miss(&r.compensated));
        assert!(
            after < 0.95 * before,
            "compensated {after} m against {before} m"
        );
        // out of range
        for bad in [
            ScoringConfig {
                compensation_rounds: MAX_COMPENSATION_ROUNDS + 1,
                ..ScoringConfig::default()
            },
            ScoringConfig {
                compensation_gain: 0.0,
                ..ScoringConfig::default()
            },
        ] {
            assert!(bad.validate().is_err());
        }
    }

    #[test]
    fn the_tracker_compensation_keeps_a_tight_turn_on_its_path() {
        // 1 s straight on at 4.5 m/s, then a right turn of 7.35 m radius (a junction's right
        // turn): the LQR's smoothed curvature turns the ego in early and it cuts inside. One
        // round of the compensation halves the rollout's worst miss of the path.
        let (v, radius) = (4.5f64, 7.35f64);
        let r = compensated(v, |s| {
            if s <= v {
                [s, 0.0, 0.0]
            } else {
                let th = (s - v) / radius;
                [v + radius * th.sin(), -radius * (1.0 - th.cos()), -th]
            }
        });
        let params = &r.p.settings.params;
        // the distance of each box centre from the path (the circle's centre at (v, -radius))
        let miss = |states: &[EgoState]| -> f64 {
            states
                .iter()
                .map(|s| {
                    let q = s.center_pose(params);
                    if q.x_m <= v {
                        q.y_m.abs()
                    } else {
                        ((q.x_m - v).hypot(q.y_m + radius) - radius).abs()
                    }
                })
                .fold(0.0, f64::max)
        };
        let (before, after) = (miss(&r.plain), miss(&r.compensated));
        assert!(
            after < 0.5 * before,
            "compensated {after} m against {before} m"
        );
    }

    #[test]
    fn a_turning_candidate_is_tracked_by_its_box_centre() {
        // A bicycle driving a 20 m radius left turn at 6 m/s, its rear axle on the circle: the
        // candidate is its box centre (1.46 m ahead of the rear axle, on a wider circle, heading
        // the vehicle's). The ego starts in that steady turn; the simulated box centre stays on
        // the candidate.
        let params = VehicleParams::pacifica();
        let d = params.rear_axle_to_center_m();
        let (radius, v) = (20.0f64, 6.0f64);
        let yaw_rate = v / radius;
        let mut f = open_frame(v, yaw_rate * d);
        f.ego.yaw_rate_radps = yaw_rate;
        f.ego.steering_rad = (params.wheel_base_m / radius).atan();
        let mut c = candidates();
        for (t, p) in c.trajectories[0].iter_mut().enumerate() {
            let th = yaw_rate * (t + 1) as f64 * DT_S;
            // rear axle starts at (-d, 0), circle centre (-d, radius)
            let rear = [-d + radius * th.sin(), radius * (1.0 - th.cos())];
            *p = [
                (rear[0] + d * th.cos()) as f32,
                (rear[1] + d * th.sin()) as f32,
                th as f32,
                v as f32,
            ];
        }
        let boxes = simulated_boxes(&c, 0, &f);
        let mut worst: f64 = 0.0;
        for (centre, _, q) in &boxes {
            worst = worst.max((centre.x_m - q[0]).hypot(centre.y_m - q[1]));
            assert!((centre.heading_rad - q[2]).abs() < 0.03);
        }
        // what is left is the bicycle's forward-Euler step and the tracker's lag (0.15 m after
        // 4 s); the box centre taken for the rear axle was 1.46 m off
        assert!(worst < 0.3, "box centre up to {worst} m off the candidate");
    }

    /// Route progress of candidate 0 (10 m/s straight along +x for the 4 s scored).
    fn progress_of_candidate_0(f: &PerceptionFrame) -> f64 {
        let c = candidates();
        let (p, start, _, states) = tracked(&c, 0, f);
        let mut w = Worker::new(&ScoringConfig::default());
        let mut obstacles = Obstacles::with_capacity(40);
        obstacles.fill(
            &c,
            Some(f),
            40,
            AgentFutures::PredictedAndConstantVelocity,
            0.0,
        );
        let mut lookups = Lookups::default();
        lookups.build(Some(f));
        let ctx = FrameCtx {
            settings: p.settings,
            candidates: &c,
            frame: Some(f),
            obstacles: &obstacles,
            lookups: &lookups,
            start,
            retime_from: p.settings.center_start(&start),
            retime: false,
            routed: has_route_lanes(f),
            v0: None,
        };
        ctx.score(&states, &mut w).progress_m
    }

    #[test]
    fn progress_is_counted_along_the_route() {
        // no lane on the route: the path's length (40 m in 4 s)
        let f = frame();
        let path = progress_of_candidate_0(&f);
        assert!((path - 40.0).abs() < 0.5, "{path}");
        // the lane driven is the route: the same
        let mut on = frame();
        on.lanes[0].on_route = 1;
        let along = progress_of_candidate_0(&on);
        assert!((along - path).abs() < 1e-9, "{along} vs {path}");
        // the route crosses the road at x = 0 (a lane along +y, the road's lane off the
        // route): driving straight on makes no progress along it
        let mut off = frame();
        off.lane_count = 2;
        off.lanes[1] = off.lanes[0];
        off.lanes[1].on_route = 1;
        off.lanes[1].centerline.points[..2].copy_from_slice(&[[0.0, -50.0], [0.0, 50.0]]);
        off.lanes[1].left_boundary.points[..2].copy_from_slice(&[[-1.75, -50.0], [-1.75, 50.0]]);
        off.lanes[1].right_boundary.points[..2].copy_from_slice(&[[1.75, -50.0], [1.75, 50.0]]);
        let across = progress_of_candidate_0(&off);
        assert!(across.abs() < 0.5, "{across}");
    }

    #[test]
    fn the_supervisor_knows_it_by_name() {
        let config = crate::SafetyConfig {
            post_processor: "scoring".into(),
            ..Default::default()
        };
        let s = crate::Supervisor::new(config).expect("scoring exists");
        assert_eq!(s.post_processor_name(), "scoring");
    }
}
