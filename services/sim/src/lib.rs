//! Closed-loop simulation to nuPlan's rules: kinematic bicycle, LQR tracker, CLS-NR metrics,
//! the planner interface and rule-based baselines, the evaluation CLI.
//!
//! - **Ego model** (the `kinematics` crate, re-exported): [`EgoState`] at the rear axle,
//!   [`KinematicBicycle`] with nuPlan's Pacifica [`VehicleParams`] and actuator lags, [`LqrTracker`] (nuPlan's two-stage LQR) and
//!   [`Controller`] = tracker + bicycle. Trajectories ([`Trajectory`]) are rear-axle states in
//!   the map frame at 0.1 s, the current state not included.
//! - **Metrics**: [`evaluate`] computes nuPlan's CLS-NR on a [`SimHistory`] of a [`World`]
//!   (a scenario prepared for queries); every threshold is in [`MetricConfig`].
//! - **Closed loop**: [`simulate`] drives a [`Planner`] (input [`PlannerInput`]: the world, the
//!   step, the simulated ego history and the objects seen) at 10 Hz with replayed or reactive
//!   ([`ReactiveAgents`]) agents. Baselines in [`planners`].
//! - **Forward simulation of candidates** (the safety post-processor): build a [`Controller`],
//!   call [`Controller::simulate`] from the current [`EgoState`] (see [`logged_ego_state`] or
//!   the state the controller last produced), and score the rollout with
//!   `kinematics::score::score_rollout` in a [`ForecastScene`] (PDM-style: at-fault collisions
//!   against constant-velocity forecasts, drivable area, TTC, comfort; the scorer the safety
//!   stage's scoring post-processor shares) or the full [`evaluate`] on a [`SimHistory`].
//!
//! The forward-simulation example is in `kinematics`' crate docs.

mod agents;
mod eval;
mod idm;
mod metrics;
#[cfg(test)]
mod metrics_tests;
mod planner;
#[cfg(test)]
mod planner_tests;
pub mod planners;
mod render;
#[cfg(test)]
mod testutil;
mod world;

pub use agents::ReactiveAgents;
pub use eval::{GroupRow, RunRecord, Summary, run_one, summarize, to_markdown};
// the vehicle model, the tracker and the plane geometry live in `kinematics` (shared with the
// safety stage); re-exported so that simulator code names them in one place
pub use idm::{
    Forecast, IdmParams, forecast_boxes, idm_trajectory, leader_on_path, leader_on_path_predictive,
};
pub use kinematics::{
    Command, Controller, EgoState, IndexedPolygon, KinematicBicycle, LqrConfig, LqrTracker,
    OrientedBox, Polyline, PolylineProjection, Pose2, RolloutBuffers, TrackError,
    TrackingReference, Trajectory, TrajectoryPoint, VehicleParams, distance_to_polygon_border,
    point_in_polygon, wrap_angle,
};
pub use metrics::{
    CollisionEvent, CollisionType, ComfortDetail, MetricConfig, MetricReport, SimHistory,
    classify_collision, comfort, evaluate, in_common_or_connected_lanes, is_ahead, is_behind,
    route_progress, route_progress_from, savgol,
};
pub use planner::{
    Plan, PlanError, Planner, PlannerInput, SimConfig, SimError, SimResult, logged_ego_state,
    simulate, stopping_trajectory,
};
pub use planners::pdm::{ForecastScene, ProposalScore};
pub use render::{RenderConfig, RenderError, default_snapshot, render_run, render_title};
pub use world::{AgentState, AgentTrack, MapIndex, MapLane, TrackedObject, World, WorldError};
