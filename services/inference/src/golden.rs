//! The golden input of the warm-up run: a valid, plausible frame that every model must answer
//! with finite outputs before it may serve.

use ipc_types::prelude::*;

/// A valid FeatureTensors: the ego driving at 5 m/s on one straight vehicle lane along +x, no
/// agents, no static objects. Not all padding: a model whose attention masks out everything may
/// legitimately produce NaN there, while one real lane is the least any frame has.
pub fn golden_features() -> Box<FeatureTensors> {
    let mut f = FeatureTensors::boxed_zeroed();
    f.header.contract_hash = contract_hash();
    // vx, vy, ax, ay, yaw_rate, steering, length, width (see EGO_CHANNELS)
    f.ego_state = [5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4.8, 2.0];
    f.map_count = 1;
    f.map_mask[0] = 1;
    for (p, point) in f.map_points[0].iter_mut().enumerate() {
        let x = -10.0 + 2.5 * p as f32;
        // x, y, cos_d, sin_d, left_dx, left_dy, right_dx, right_dy (see MAP_POINT_CHANNELS)
        *point = [x, 0.0, 1.0, 0.0, 0.0, 1.75, 0.0, -1.75];
    }
    f.map_points_mask[0] = [1; L_P];
    // a vehicle lane on the route, 13.9 m/s limit, not in a junction, no traffic light
    f.map_attrs[0] = [1.0, 0.0, 0.0, 0.0, 1.0, 13.9, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    // the route's reference line runs along that lane
    f.set_straight_reference();
    f.reference_mask = [1; N_R];
    f
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_input_is_valid() {
        let f = golden_features();
        assert_eq!(validate_feature_tensors(&f, None), Ok(()));
        assert_eq!(f.map_attrs[0].len(), MAP_ATTR_CH);
    }
}
