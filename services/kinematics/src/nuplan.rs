//! nuPlan's thresholds, in one place: the comfort bounds of `ego_is_comfortable` and the
//! CLS-NR metric constants that the simulator's scoring, the safety stage's scoring
//! post-processor and stop profile, and the scenario generator's comfort filter all read.
//! (nuPlan-devkit `nuplan/planning/metrics/evaluation_metrics/common/ego_is_comfortable.py`
//! and the metric configs under `nuplan/planning/script/config/common/simulation_metric/`.)

/// Longitudinal acceleration bounds, m/s^2.
pub const MIN_LON_ACCEL_MPS2: f64 = -4.05;
pub const MAX_LON_ACCEL_MPS2: f64 = 2.40;
/// |Lateral acceleration|, m/s^2.
pub const MAX_ABS_LAT_ACCEL_MPS2: f64 = 4.89;
/// |Jerk| (the norm of the acceleration's derivative), m/s^3.
pub const MAX_ABS_JERK_MPS3: f64 = 8.37;
/// |Longitudinal jerk|, m/s^3.
pub const MAX_ABS_LON_JERK_MPS3: f64 = 4.13;
/// |Yaw rate|, rad/s.
pub const MAX_ABS_YAW_RATE_RADPS: f64 = 0.95;
/// |Yaw acceleration|, rad/s^2.
pub const MAX_ABS_YAW_ACCEL_RADPS2: f64 = 1.93;
/// The least time to collision the TTC metric accepts, s.
pub const TTC_LEAST_MIN_S: f64 = 0.95;
/// The overspeed at which the speed-limit score reaches 0, m/s.
pub const MAX_OVERSPEED_MPS: f64 = 2.23;
/// How far a corner of the ego's box may be outside the drivable area before the drivable-area
/// compliance fails, m.
pub const MAX_DRIVABLE_VIOLATION_M: f64 = 0.3;
/// The driving-direction compliance: metres driven against the lane's direction within
/// [`DRIVING_DIRECTION_HORIZON_S`] below which the multiplier is 1, and below which it is 0.5
/// (0 beyond).
pub const DRIVING_DIRECTION_COMPLIANCE_M: f64 = 2.0;
pub const DRIVING_DIRECTION_VIOLATION_M: f64 = 6.0;
/// The driving-direction window, s.
pub const DRIVING_DIRECTION_HORIZON_S: f64 = 1.0;
