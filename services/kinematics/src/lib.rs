//! The vehicle below the planner, one home for the simulator (`sim`) and the production safety
//! stage (`safety`), so the stage does not depend on the simulator:
//!
//! - [`VehicleParams`] (nuPlan's Pacifica, reference point the rear-axle centre, and the
//!   conversions to the box centre), [`EgoState`], [`KinematicBicycle`] with first-order
//!   actuator lags ([`Command`]);
//! - [`LqrTracker`] (nuPlan's two-stage LQR) and [`Controller`] = tracker + bicycle, which
//!   forward-simulates a [`Trajectory`] (rear-axle states in the map frame at 0.1 s, the
//!   current state not included);
//! - plane geometry: [`wrap_angle`], [`Pose2`], [`OrientedBox`] (collision tests through
//!   parry2d's cuboids), [`Polyline`] with arc length and windowed projection, polygons;
//! - [`nuplan`]: nuPlan's comfort bounds and metric thresholds, the one copy of them;
//! - [`score`]: the rollout scorer (nuPlan's terms on a forward-simulated ego, over a
//!   [`score::Scene`] trait), one copy for PDM-Closed and the scoring post-processor.
//!
//! ```
//! use kinematics::{Controller, EgoState, Pose2, Trajectory, TrajectoryPoint};
//! let ego = EgoState::at(Pose2::new(0.0, 0.0, 0.0), 5.0);
//! let plan = Trajectory {
//!     dt_s: 0.1,
//!     points: (1..=80)
//!         .map(|k| TrajectoryPoint { x_m: 0.5 * k as f64, y_m: 0.0, heading_rad: 0.0, speed_mps: 5.0 })
//!         .collect(),
//! };
//! let states = Controller::default().simulate(&ego, &plan, 40, 0.1)?;
//! assert!((states[39].pose.x_m - 20.0).abs() < 1.0);
//! # Ok::<(), kinematics::TrackError>(())
//! ```

mod geometry;
pub mod nuplan;
pub mod score;
mod tracker;
mod vehicle;

pub use geometry::{
    IndexedPolygon, OrientedBox, Polyline, PolylineProjection, Pose2, distance_to_polygon_border,
    point_in_polygon, point_segment_distance, point_segment_distance2, wrap_angle,
};
pub use tracker::{
    Controller, LqrConfig, LqrTracker, RolloutBuffers, TrackError, TrackingReference, Trajectory,
    TrajectoryPoint,
};
pub use vehicle::{Command, EgoState, KinematicBicycle, VehicleParams};
