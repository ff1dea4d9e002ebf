//! The ego vehicle: nuPlan's Pacifica parameters, the ego state at the rear axle and the
//! kinematic bicycle model with first-order actuator delays (nuPlan's `KinematicBicycleModel`).

use crate::geometry::{OrientedBox, Pose2, wrap_angle};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Vehicle geometry and actuator model. The reference point is the rear-axle centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehicleParams {
    pub width_m: f64,
    /// Rear axle to the front bumper.
    pub front_length_m: f64,
    /// Rear axle to the rear bumper.
    pub rear_length_m: f64,
    pub wheel_base_m: f64,
    /// Time constant of the first-order lag on the acceleration command.
    pub accel_time_constant_s: f64,
    /// Time constant of the first-order lag on the steering angle.
    pub steering_time_constant_s: f64,
    pub max_steering_angle_rad: f64,
}

impl VehicleParams {
    /// nuPlan's `get_pacifica_parameters()` with the motion model's defaults.
    pub const fn pacifica() -> Self {
        Self {
            width_m: 2.297,
            front_length_m: 4.049,
            rear_length_m: 1.127,
            wheel_base_m: 3.089,
            accel_time_constant_s: 0.2,
            steering_time_constant_s: 0.05,
            max_steering_angle_rad: PI / 3.0,
        }
    }

    pub fn length_m(&self) -> f64 {
        self.front_length_m + self.rear_length_m
    }

    /// Distance from the rear axle forward to the box centre.
    pub fn rear_axle_to_center_m(&self) -> f64 {
        0.5 * (self.front_length_m - self.rear_length_m)
    }

    /// The rear-axle pose of this vehicle when its box centre is at `center`: the one
    /// conversion from the reference point of logs, tracks and the pipeline's contract (box
    /// centre) to the simulator's (rear axle). The heading is the same at both points.
    pub fn rear_axle_from_center(&self, center: Pose2) -> Pose2 {
        let [x, y] = center.offset(-self.rear_axle_to_center_m(), 0.0);
        Pose2::new(x, y, center.heading_rad)
    }

    /// The box-centre pose of this vehicle when its rear axle is at `rear_axle`: the inverse of
    /// [`VehicleParams::rear_axle_from_center`].
    pub fn center_from_rear_axle(&self, rear_axle: Pose2) -> Pose2 {
        let [x, y] = rear_axle.offset(self.rear_axle_to_center_m(), 0.0);
        Pose2::new(x, y, rear_axle.heading_rad)
    }
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self::pacifica()
    }
}

/// The ego's state, referenced at the rear axle (as nuPlan's `EgoState.rear_axle`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EgoState {
    /// Rear-axle pose in the map frame.
    pub pose: Pose2,
    /// Longitudinal speed of the rear axle (the bicycle has no lateral slip there).
    pub speed_mps: f64,
    /// Longitudinal acceleration of the rear axle (after the actuator lag).
    pub accel_mps2: f64,
    pub steering_angle_rad: f64,
    pub steering_rate_radps: f64,
    pub yaw_rate_radps: f64,
    pub yaw_accel_radps2: f64,
}

impl EgoState {
    /// The rear-axle state of a vehicle whose box centre is at `center`, moving at `speed_mps`
    /// along its heading; accelerations, steering and yaw rate zero (set them after). The
    /// longitudinal speed is the same at both points: the lever arm only adds a lateral part.
    pub fn from_center(center: Pose2, speed_mps: f64, params: &VehicleParams) -> Self {
        Self::at(params.rear_axle_from_center(center), speed_mps)
    }

    /// The footprint box.
    pub fn footprint(&self, params: &VehicleParams) -> OrientedBox {
        OrientedBox::new(self.center_pose(params), params.length_m(), params.width_m)
    }

    /// Box centre position.
    pub fn center(&self, params: &VehicleParams) -> [f64; 2] {
        let c = self.center_pose(params);
        [c.x_m, c.y_m]
    }

    /// Box centre pose (the heading is the rear axle's).
    pub fn center_pose(&self, params: &VehicleParams) -> Pose2 {
        params.center_from_rear_axle(self.pose)
    }

    /// Velocity of the box centre in the body frame (longitudinal, lateral): the rear axle's
    /// velocity plus yaw rate x lever arm.
    pub fn center_velocity_body(&self, params: &VehicleParams) -> [f64; 2] {
        [
            self.speed_mps,
            self.yaw_rate_radps * params.rear_axle_to_center_m(),
        ]
    }

    /// Speed of the box centre (nuPlan's `dynamic_car_state.speed`).
    pub fn center_speed_mps(&self, params: &VehicleParams) -> f64 {
        let v = self.center_velocity_body(params);
        (v[0] * v[0] + v[1] * v[1]).sqrt()
    }

    /// Acceleration of the box centre in the body frame, shifted from the rear axle the way
    /// nuPlan's `DynamicCarState.build_from_rear_axle` does: centripetal term on x, angular
    /// acceleration term on y. As in nuPlan, the rear axle's own lateral acceleration is zero
    /// (the body-frame derivative of a slip-free velocity), so `v * yaw_rate` does not appear.
    pub fn center_accel_body(&self, params: &VehicleParams) -> [f64; 2] {
        let d = params.rear_axle_to_center_m();
        [
            self.accel_mps2 - self.yaw_rate_radps * self.yaw_rate_radps * d,
            self.yaw_accel_radps2 * d,
        ]
    }

    /// An ego state at rest or moving steadily at a given pose (accelerations and steering zero).
    pub fn at(pose: Pose2, speed_mps: f64) -> Self {
        Self {
            pose,
            speed_mps,
            ..Default::default()
        }
    }
}

/// The command a tracker gives the motion model.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Command {
    pub accel_mps2: f64,
    pub steering_rate_radps: f64,
}

/// nuPlan's kinematic bicycle model about the rear axle, with low-pass filters on acceleration
/// and steering angle, forward-Euler integrated.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct KinematicBicycle {
    pub params: VehicleParams,
}

impl KinematicBicycle {
    pub fn new(params: VehicleParams) -> Self {
        Self { params }
    }

    /// Propagates `state` by `dt_s` under the ideal `command`.
    pub fn propagate(&self, state: &EgoState, command: Command, dt_s: f64) -> EgoState {
        let p = &self.params;
        // First-order lags: the actuators reach the ideal values only gradually.
        let ideal_steering = state.steering_angle_rad + dt_s * command.steering_rate_radps;
        let accel = state.accel_mps2
            + dt_s / (dt_s + p.accel_time_constant_s) * (command.accel_mps2 - state.accel_mps2);
        let steering_filtered = state.steering_angle_rad
            + dt_s / (dt_s + p.steering_time_constant_s)
                * (ideal_steering - state.steering_angle_rad);
        let steering_rate = (steering_filtered - state.steering_angle_rad) / dt_s;

        let v = state.speed_mps;
        let h = state.pose.heading_rad;
        let yaw_dot = v * state.steering_angle_rad.tan() / p.wheel_base_m;
        let x = state.pose.x_m + dt_s * v * h.cos();
        let y = state.pose.y_m + dt_s * v * h.sin();
        let heading = wrap_angle(h + dt_s * yaw_dot);
        let speed = v + dt_s * accel;
        let steering = (state.steering_angle_rad + dt_s * steering_rate)
            .clamp(-p.max_steering_angle_rad, p.max_steering_angle_rad);
        let yaw_rate = speed * steering.tan() / p.wheel_base_m;
        EgoState {
            pose: Pose2::new(x, y, heading),
            speed_mps: speed,
            accel_mps2: accel,
            steering_angle_rad: steering,
            steering_rate_radps: steering_rate,
            yaw_rate_radps: yaw_rate,
            yaw_accel_radps2: (yaw_rate - state.yaw_rate_radps) / dt_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacifica_geometry() {
        let p = VehicleParams::pacifica();
        assert!((p.length_m() - 5.176).abs() < 1e-9);
        assert!((p.rear_axle_to_center_m() - 1.461).abs() < 1e-9);
        let s = EgoState::at(Pose2::new(0.0, 0.0, 0.0), 0.0);
        let c = s.footprint(&p).corners();
        assert!((c[0][0] - 4.049).abs() < 1e-9 && (c[0][1] - 1.1485).abs() < 1e-9);
        assert!((c[2][0] + 1.127).abs() < 1e-9 && (c[2][1] + 1.1485).abs() < 1e-9);
    }

    #[test]
    fn centre_and_rear_axle_convert_both_ways() {
        let p = VehicleParams::pacifica();
        let d = p.rear_axle_to_center_m();
        // heading +y: the rear axle is d behind the centre, along -y
        let centre = Pose2::new(10.0, 5.0, PI / 2.0);
        let rear = p.rear_axle_from_center(centre);
        assert!((rear.x_m - 10.0).abs() < 1e-12 && (rear.y_m - (5.0 - d)).abs() < 1e-12);
        assert_eq!(rear.heading_rad, centre.heading_rad);
        let back = p.center_from_rear_axle(rear);
        assert!((back.x_m - centre.x_m).abs() < 1e-12 && (back.y_m - centre.y_m).abs() < 1e-12);
        let s = EgoState::from_center(centre, 4.0, &p);
        assert_eq!((s.pose, s.speed_mps), (rear, 4.0));
        assert_eq!(s.footprint(&p).center, back);
    }

    #[test]
    fn acceleration_lags_behind_the_command() {
        let m = KinematicBicycle::new(VehicleParams::pacifica());
        let mut s = EgoState::at(Pose2::new(0.0, 0.0, 0.0), 5.0);
        let cmd = Command {
            accel_mps2: 2.0,
            steering_rate_radps: 0.0,
        };
        s = m.propagate(&s, cmd, 0.1);
        // One step of the 0.2 s lag at 0.1 s reaches a third of the command.
        assert!((s.accel_mps2 - 2.0 / 3.0).abs() < 1e-12);
        for _ in 0..30 {
            s = m.propagate(&s, cmd, 0.1);
        }
        assert!((s.accel_mps2 - 2.0).abs() < 1e-3);
        assert!(s.pose.y_m.abs() < 1e-12 && s.pose.x_m > 15.0);
    }

    #[test]
    fn steering_is_clipped_and_turns_left() {
        let m = KinematicBicycle::new(VehicleParams::pacifica());
        let mut s = EgoState::at(Pose2::new(0.0, 0.0, 0.0), 3.0);
        let cmd = Command {
            accel_mps2: 0.0,
            steering_rate_radps: 5.0,
        };
        for _ in 0..20 {
            s = m.propagate(&s, cmd, 0.1);
        }
        assert!((s.steering_angle_rad - PI / 3.0).abs() < 1e-12);
        assert!(s.pose.heading_rad > 0.5 && s.pose.y_m > 0.0);
        let expected_yaw_rate = 3.0 * (PI / 3.0).tan() / 3.089;
        assert!((s.yaw_rate_radps - expected_yaw_rate).abs() < 1e-9);
    }
}
