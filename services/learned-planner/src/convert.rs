//! Between the simulator's ego (rear axle) and the pipeline's ego (the point the log records).
//!
//! The simulator moves the rear-axle centre and reads every logged track, the ego's included, as
//! box centres (`sim::logged_ego_state` subtracts `rear_axle_to_center_m`). The model was trained
//! on frames from `FrameBuilder::build_logged`, whose ego history is the logged point as is, so
//! its ego frame and its trajectories are about that point. To show the network in closed loop
//! the input it was trained on, the simulated ego is handed over at the logged point, and the
//! answer is moved back to the rear axle for the tracker. The conversion itself is sim's
//! ([`sim::VehicleParams::rear_axle_from_center`], [`sim::TrajectoryPoint::from_center`]), the
//! same one the scoring post-processor uses.

use ipc_types::{MapState, SafeTrajectory, T_F, TRAJ_CH};
use sim::{EgoState, Trajectory, TrajectoryPoint, VehicleParams};

/// The simulated ego as the log would have recorded it: box centre, centre velocity in the map
/// frame (rear-axle speed plus yaw rate x lever arm), heading wrapped to (-pi, pi].
pub fn logged_point_state(ego: &EgoState, params: &VehicleParams) -> MapState {
    let c = ego.center(params);
    let [v_lon, v_lat] = ego.center_velocity_body(params);
    let (s, co) = ego.pose.heading_rad.sin_cos();
    MapState {
        x: c[0],
        y: c[1],
        heading: sim::wrap_angle(ego.pose.heading_rad),
        vx: co * v_lon - s * v_lat,
        vy: s * v_lon + co * v_lat,
    }
}

/// The published plan (map frame, logged reference point, t = 1..T_F) as the tracker's
/// rear-axle trajectory, written into `out` (its allocation is reused).
pub fn safe_to_trajectory(
    safe: &SafeTrajectory,
    params: &VehicleParams,
    dt_s: f64,
    out: &mut Trajectory,
) {
    out.dt_s = dt_s;
    out.points.clear();
    out.points.extend(
        safe.points
            .iter()
            .map(|p| TrajectoryPoint::from_center(*p, params)),
    );
    debug_assert_eq!(out.points.len(), T_F);
}

/// One candidate (ego frame, logged reference point) in the map frame at the rear axle.
pub fn candidate_to_trajectory(
    map_from_ego: [f64; 3],
    candidate: &[[f32; TRAJ_CH]; T_F],
    params: &VehicleParams,
    dt_s: f64,
) -> Trajectory {
    let points = candidate
        .iter()
        .map(|p| TrajectoryPoint::from_center(safety::ego_to_map(map_from_ego, *p), params))
        .collect();
    Trajectory { dt_s, points }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::Pose2;

    #[test]
    fn the_logged_point_is_ahead_of_the_rear_axle_and_comes_back() {
        let params = VehicleParams::default();
        let d = params.rear_axle_to_center_m();
        assert!(d > 1.0, "Pacifica's lever arm is about 1.46 m, got {d}");
        // heading +y, 5 m/s, turning left at 0.2 rad/s
        let ego = EgoState {
            yaw_rate_radps: 0.2,
            ..EgoState::at(Pose2::new(10.0, 5.0, std::f64::consts::FRAC_PI_2), 5.0)
        };
        let m = logged_point_state(&ego, &params);
        assert!((m.x - 10.0).abs() < 1e-9, "{m:?}");
        assert!((m.y - (5.0 + d)).abs() < 1e-9, "{m:?}");
        // centre velocity: 5 m/s along +y plus 0.2 * d to the left of +y, i.e. along -x
        assert!((m.vy - 5.0).abs() < 1e-9, "{m:?}");
        assert!((m.vx + 0.2 * d).abs() < 1e-9, "{m:?}");
        let back = TrajectoryPoint::from_center([m.x, m.y, m.heading, 5.0], &params);
        assert!((back.x_m - 10.0).abs() < 1e-9 && (back.y_m - 5.0).abs() < 1e-9);
        assert_eq!(back.speed_mps, 5.0);
    }

    #[test]
    fn a_candidate_straight_ahead_lands_ahead_in_the_map() {
        let params = VehicleParams::default();
        let d = params.rear_axle_to_center_m();
        let mut c = [[0.0f32; TRAJ_CH]; T_F];
        for (k, p) in c.iter_mut().enumerate() {
            *p = [(k + 1) as f32, 0.0, 0.0, 10.0];
        }
        // ego (logged point) at (100, 0) facing -x
        let t = candidate_to_trajectory([100.0, 0.0, std::f64::consts::PI], &c, &params, 0.1);
        assert_eq!(t.points.len(), T_F);
        // 1 m ahead of the logged point = 99 m; the rear axle is d further back, at 99 + d
        assert!(
            (t.points[0].x_m - (99.0 + d)).abs() < 1e-6,
            "{:?}",
            t.points[0]
        );
        assert!(t.points[0].y_m.abs() < 1e-6);
        assert!((t.points[79].x_m - (20.0 + d)).abs() < 1e-4);
    }
}
