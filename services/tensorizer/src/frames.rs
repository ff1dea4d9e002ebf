//! Frame transforms shared by serving and training: map frame <-> ego frame.
//!
//! The ego frame has its origin at the ego's reference point (rear-axle centre, the pose the
//! feed reports) at the current step, x forward, y left. `ego_from_map * p_map = p_ego`.

use ipc_types::{FeatureTensors, MapState};
use nalgebra::{Isometry2, Point2, Vector2};

use kinematics::wrap_angle;

/// `map_from_ego` for an ego pose (x, y, heading) in the map frame.
pub fn map_from_ego_pose(x_m: f64, y_m: f64, heading_rad: f64) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(x_m, y_m), heading_rad)
}

/// `map_from_ego` as stored in a FeatureTensors (`map_from_ego` = [x, y, heading]).
pub fn map_from_ego_of(tensors: &FeatureTensors) -> Isometry2<f64> {
    let [x, y, h] = tensors.map_from_ego;
    map_from_ego_pose(x, y, h)
}

/// A map-frame state seen from the ego frame: position, heading and velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoFrameState {
    pub x_m: f64,
    pub y_m: f64,
    /// wrapped to (-pi, pi]
    pub heading_rad: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
}

impl EgoFrameState {
    /// Speed along the heading (negative when moving backwards), the `v` of `TRAJ_CHANNELS`.
    pub fn speed_along_heading_mps(&self) -> f64 {
        self.vx_mps * self.heading_rad.cos() + self.vy_mps * self.heading_rad.sin()
    }
}

/// Expresses a map-frame state in the ego frame of `ego_from_map`.
pub fn to_ego_frame(ego_from_map: &Isometry2<f64>, s: &MapState) -> EgoFrameState {
    let p = ego_from_map * Point2::new(s.x, s.y);
    let v = ego_from_map.rotation * Vector2::new(s.vx, s.vy);
    EgoFrameState {
        x_m: p.x,
        y_m: p.y,
        // the rotation's angle from its complex number: atan2, exact and branch-free
        heading_rad: wrap_angle(s.heading + ego_from_map.rotation.angle()),
        vx_mps: v.x,
        vy_mps: v.y,
    }
}
