//! The planner interface every planner (the baselines here, the learned planner later) plugs
//! into, and the closed-loop runner that drives it.

use crate::agents::ReactiveAgents;
use crate::metrics::SimHistory;
use crate::world::{TrackedObject, World};
use kinematics::Pose2;
use kinematics::{
    Controller, LqrConfig, LqrTracker, TrackError, TrackingReference, Trajectory, TrajectoryPoint,
};
use kinematics::{EgoState, VehicleParams};

/// What a planner sees at one step. Planners may read the scenario's map and route and the
/// objects up to now; only the log-replay planner reads the logged ego's future.
#[derive(Debug, Clone, Copy)]
pub struct PlannerInput<'a> {
    pub world: &'a World,
    /// Scenario step being planned from.
    pub step: usize,
    /// Scenario time of `step`, seconds.
    pub time_s: f64,
    /// Simulated ego states from the simulation start up to and including this step.
    pub ego_history: &'a [EgoState],
    /// Objects at each of those steps (same length as `ego_history`).
    pub object_history: &'a [Vec<TrackedObject>],
    pub params: &'a VehicleParams,
}

impl<'a> PlannerInput<'a> {
    /// The current ego state.
    ///
    /// # Panics
    /// If `ego_history` is empty; [`simulate`] never builds such an input.
    pub fn ego(&self) -> &'a EgoState {
        // The runner never builds an input with an empty history.
        &self.ego_history[self.ego_history.len() - 1]
    }

    /// The current objects.
    pub fn objects(&self) -> &'a [TrackedObject] {
        self.object_history.last().map(Vec::as_slice).unwrap_or(&[])
    }
}

/// A planner's answer: the trajectory to drive and, for rendering, what else it considered.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Plan {
    pub trajectory: Trajectory,
    pub candidates: Vec<Trajectory>,
    /// The line the planner followed (map frame), drawn in renders; empty where it has none.
    pub reference: Vec<[f64; 2]>,
}

/// Why a planner produced no plan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("no route to follow")]
    NoRoute,
    #[error("planner failed: {0}")]
    Failed(String),
}

/// A planner: map-frame rear-axle trajectories, 80 points at 0.1 s (see [`Trajectory`]).
pub trait Planner: Send {
    fn name(&self) -> &str;
    /// Called once before the first step of each scenario.
    fn reset(&mut self, _world: &World) {}
    fn plan(&mut self, input: &PlannerInput<'_>) -> Result<Plan, PlanError>;
}

/// Closed-loop settings (default: replayed agents from step 0, nuPlan tracker, Pacifica).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SimConfig {
    /// Agents driven by IDM along their logged paths instead of replayed.
    pub reactive_agents: bool,
    /// First simulated step (the ego starts from its logged state there).
    pub start_step: usize,
    /// Keep every plan (for rendering).
    pub record_plans: bool,
    /// Start from this rear-axle state instead of the logged one (recovery tests, perturbed
    /// starts, DAgger rollouts).
    pub start_state: Option<EgoState>,
    pub lqr: LqrConfig,
    pub params: VehicleParams,
}

/// One simulation's outcome.
#[derive(Debug, Clone, Default)]
pub struct SimResult {
    pub history: SimHistory,
    /// (history index, plan) for each step when recording.
    pub plans: Vec<(usize, Plan)>,
    /// Steps where the planner failed and the previous plan (or a stop) was driven.
    pub planner_failures: usize,
}

/// Why a simulation could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("start step {start} is not before the last step ({steps} steps)")]
    BadStart { start: usize, steps: usize },
    #[error("the logged ego is not valid at the start step {0}")]
    NoEgoAtStart(usize),
}

/// The ego's logged state at step `t` as a rear-axle [`EgoState`], with speed, acceleration,
/// yaw rate and steering estimated by finite differences of the log.
pub fn logged_ego_state(world: &World, t: usize, params: &VehicleParams) -> Option<EgoState> {
    let s = world.ego_log.state(t)?;
    let h = s.heading_rad;
    let pose = params.rear_axle_from_center(Pose2::new(s.x_m, s.y_m, h));
    let speed = s.vx_mps * h.cos() + s.vy_mps * h.sin();
    let next = world.ego_log.state(t + 1);
    let (accel, yaw_rate) = match next {
        Some(n) => {
            let v1 = n.vx_mps * n.heading_rad.cos() + n.vy_mps * n.heading_rad.sin();
            (
                (v1 - speed) / world.dt_s,
                kinematics::wrap_angle(n.heading_rad - h) / world.dt_s,
            )
        }
        None => (0.0, 0.0),
    };
    let steering = if speed > 0.5 {
        (params.wheel_base_m * yaw_rate / speed).atan().clamp(
            -params.max_steering_angle_rad,
            params.max_steering_angle_rad,
        )
    } else {
        0.0
    };
    Some(EgoState {
        pose,
        speed_mps: speed,
        accel_mps2: accel,
        steering_angle_rad: steering,
        steering_rate_radps: 0.0,
        yaw_rate_radps: speed * steering.tan() / params.wheel_base_m,
        yaw_accel_radps2: 0.0,
    })
}

/// A trajectory that brakes to a stop from `ego` along its heading at `decel_mps2`.
pub fn stopping_trajectory(ego: &EgoState, decel_mps2: f64, steps: usize, dt_s: f64) -> Trajectory {
    let mut v = ego.speed_mps.max(0.0);
    let mut s = 0.0;
    let points = (0..steps)
        .map(|_| {
            let v_next = (v - decel_mps2 * dt_s).max(0.0);
            s += 0.5 * (v + v_next) * dt_s;
            v = v_next;
            let p = ego.pose.offset(s, 0.0);
            TrajectoryPoint {
                x_m: p[0],
                y_m: p[1],
                heading_rad: ego.pose.heading_rad,
                speed_mps: v,
            }
        })
        .collect();
    Trajectory { dt_s, points }
}

/// Runs `planner` in closed loop over `world` from `cfg.start_step` to the last step.
pub fn simulate(
    world: &World,
    planner: &mut dyn Planner,
    cfg: &SimConfig,
) -> Result<SimResult, SimError> {
    let n = world.num_steps;
    // never before the logged ego exists (a log whose first steps have no ego)
    let start = cfg.start_step.max(world.first_ego_step);
    if start + 1 >= n {
        return Err(SimError::BadStart { start, steps: n });
    }
    let params = cfg.params;
    let controller = Controller::new(LqrTracker::new(cfg.lqr, params));
    let Some(mut ego) = cfg
        .start_state
        .or_else(|| logged_ego_state(world, start, &params))
    else {
        return Err(SimError::NoEgoAtStart(start));
    };
    planner.reset(world);
    let mut reactive = cfg
        .reactive_agents
        .then(|| ReactiveAgents::new(world, start));
    let mut result = SimResult {
        history: SimHistory {
            dt_s: world.dt_s,
            start_step: start,
            ..Default::default()
        },
        ..Default::default()
    };
    // The last good reference and when it was made, driven on when the planner fails.
    let mut fallback: Option<(TrackingReference, f64)> = None;
    for t in start..n {
        let objects = match &reactive {
            Some(r) => r.objects(world, t),
            None => world.logged_objects(t),
        };
        result.history.ego.push(ego);
        result.history.objects.push(objects);
        if t + 1 == n {
            break;
        }
        let time_s = t as f64 * world.dt_s;
        let input = PlannerInput {
            world,
            step: t,
            time_s,
            ego_history: &result.history.ego,
            object_history: &result.history.objects,
            params: &params,
        };
        let planned = planner
            .plan(&input)
            .map_err(|e| e.to_string())
            .and_then(|plan| {
                TrackingReference::new(&plan.trajectory, &cfg.lqr)
                    .map(|r| (plan, r))
                    .map_err(|e: TrackError| e.to_string())
            });
        let (reference, offset_s) = match planned {
            Ok((plan, reference)) => {
                if cfg.record_plans {
                    result.plans.push((result.history.ego.len() - 1, plan));
                }
                fallback = Some((reference.clone(), time_s));
                (reference, 0.0)
            }
            Err(message) => {
                tracing::debug!(step = t, %message, "planner failed; driving the previous plan");
                result.planner_failures += 1;
                match &fallback {
                    Some((r, made_s)) if time_s - made_s < r.horizon_s() - 1.0 => {
                        (r.clone(), time_s - made_s)
                    }
                    _ => {
                        let stop = stopping_trajectory(&ego, 3.0, 80, world.dt_s);
                        match TrackingReference::new(&stop, &cfg.lqr) {
                            Ok(r) => (r, 0.0),
                            // A stop trajectory is always trackable; keep the state if not.
                            Err(_) => continue,
                        }
                    }
                }
            }
        };
        let next = controller.step(&ego, &reference, offset_s, world.dt_s);
        if let Some(r) = reactive.as_mut() {
            r.step(world, t, &next, &params);
        }
        ego = next;
    }
    Ok(result)
}
