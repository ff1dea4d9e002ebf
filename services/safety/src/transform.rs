//! Ego frame -> map frame.

/// Wraps an angle to (-pi, pi]: the one definition, `kinematics::wrap_angle` (exact for angles
/// already in range, a non-finite angle returned as it is).
pub use kinematics::wrap_angle;

/// A trajectory point (x, y, heading, v) from the ego frame into the map frame, with
/// `map_from_ego` = the ego pose in the map frame (x m, y m, heading rad).
pub fn ego_to_map(map_from_ego: [f64; 3], p: [f32; 4]) -> [f64; 4] {
    let [ox, oy, oh] = map_from_ego;
    let (s, c) = oh.sin_cos();
    let (x, y) = (f64::from(p[0]), f64::from(p[1]));
    [
        ox + c * x - s * y,
        oy + s * x + c * y,
        wrap_angle(oh + f64::from(p[2])),
        f64::from(p[3]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wraps_into_half_open_interval() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-2.0 * PI - 0.25) + 0.25).abs() < 1e-12);
        // exact in range (wrapping twice changes nothing); a non-finite angle stays what it is
        assert_eq!(wrap_angle(-0.1), -0.1);
        assert_eq!(wrap_angle(wrap_angle(7.5)), wrap_angle(7.5));
        assert!(wrap_angle(f64::NAN).is_nan());
        assert_eq!(wrap_angle(f64::INFINITY), f64::INFINITY);
    }

    #[test]
    fn rotates_then_translates() {
        // ego at (10, 5) facing +y: a point 2 m ahead, 1 m left is at (9, 7) heading +y + 0.1
        let p = ego_to_map([10.0, 5.0, PI / 2.0], [2.0, 1.0, 0.1, 3.0]);
        assert!((p[0] - 9.0).abs() < 1e-9, "{p:?}");
        assert!((p[1] - 7.0).abs() < 1e-9, "{p:?}");
        assert!((p[2] - (PI / 2.0 + 0.1)).abs() < 1e-6);
        assert_eq!(p[3], 3.0);
    }
}
