//! Hand-built PerceptionFrames for the tensorizer's tests.
#![allow(dead_code)]

use ipc_types::prelude::*;

/// A valid frame with the ego at `(x, y)` heading `heading`, moving at `(vx, vy)` (map frame).
pub fn frame_with_ego(x: f64, y: f64, heading: f64, vx: f64, vy: f64) -> Box<PerceptionFrame> {
    let mut f = PerceptionFrame::boxed_zeroed();
    f.header.contract_hash = contract_hash();
    f.header.frame_id = 7;
    f.header.scenario_time_us = 700_000;
    for t in 0..T_H {
        let back = (T_H - 1 - t) as f64 * DT_S;
        f.ego.history[t] = MapState {
            x: x - vx * back,
            y: y - vy * back,
            heading,
            vx,
            vy,
        };
        f.ego.history_valid[t] = 1;
    }
    f.ego.length_m = 4.8;
    f.ego.width_m = 2.0;
    f
}

/// Adds an agent standing at `(x, y)` with `heading`, valid over the whole history.
pub fn push_agent(f: &mut PerceptionFrame, track_id: u64, x: f64, y: f64, heading: f64) -> usize {
    let i = f.agent_count as usize;
    let a = &mut f.agents[i];
    a.track_id = track_id;
    for t in 0..T_H {
        a.history[t] = MapState {
            x,
            y,
            heading,
            vx: 0.0,
            vy: 0.0,
        };
        a.history_valid[t] = 1;
    }
    a.agent_type = agent_type::VEHICLE;
    a.length_m = 4.5;
    a.width_m = 1.9;
    f.agent_count += 1;
    i
}

pub fn push_static(f: &mut PerceptionFrame, track_id: u64, x: f64, y: f64, kind: u8) -> usize {
    let i = f.static_count as usize;
    f.statics[i] = FrameStatic {
        track_id,
        x,
        y,
        heading: 0.0,
        length_m: 0.5,
        width_m: 0.5,
        kind,
        _pad: [0; 7],
    };
    f.static_count += 1;
    i
}

pub fn set_polyline<const N: usize>(p: &mut Polyline<N>, points: &[[f32; 2]]) {
    p.count = points.len() as u32;
    p.points[..points.len()].copy_from_slice(points);
}

/// Adds a straight vehicle lane from `a` to `b` (map frame) with `n` points and boundaries
/// `half_width` to either side.
pub fn push_lane(
    f: &mut PerceptionFrame,
    lane_id: u64,
    a: [f32; 2],
    b: [f32; 2],
    n: usize,
    half_width: f32,
) -> usize {
    let i = f.lane_count as usize;
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = (dx * dx + dy * dy).sqrt();
    let (nx, ny) = (-dy / len * half_width, dx / len * half_width);
    let pts: Vec<[f32; 2]> = (0..n)
        .map(|k| {
            let u = k as f32 / (n - 1) as f32;
            [a[0] + u * dx, a[1] + u * dy]
        })
        .collect();
    let left: Vec<[f32; 2]> = pts.iter().map(|p| [p[0] + nx, p[1] + ny]).collect();
    let right: Vec<[f32; 2]> = pts.iter().map(|p| [p[0] - nx, p[1] - ny]).collect();
    let lane = &mut f.lanes[i];
    lane.lane_id = lane_id;
    set_polyline(&mut lane.centerline, &pts);
    set_polyline(&mut lane.left_boundary, &left);
    set_polyline(&mut lane.right_boundary, &right);
    lane.kind = lane_kind::VEHICLE;
    lane.is_intersection = tristate::UNKNOWN;
    lane.traffic_light = traffic_light::UNKNOWN;
    f.lane_count += 1;
    i
}

pub fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol
}

/// The bytes of a FeatureTensors, for bit-identity checks.
pub fn bytes(t: &FeatureTensors) -> &[u8] {
    // SAFETY: FeatureTensors is repr(C) plain data; reading its bytes (padding included: the
    // tensorizer writes every byte) is sound for a fully initialised value.
    unsafe {
        core::slice::from_raw_parts(
            (t as *const FeatureTensors).cast::<u8>(),
            core::mem::size_of::<FeatureTensors>(),
        )
    }
}

/// Tensorizes `frame` with the default config; the frame must be valid and so must the output.
pub fn run(frame: &PerceptionFrame) -> (Box<FeatureTensors>, tensorizer::TensorizeStats) {
    let mut out = FeatureTensors::boxed_zeroed();
    let mut t = tensorizer::Tensorizer::new(tensorizer::TensorizerConfig::default());
    let stats = t.tensorize(frame, &mut out).expect("valid frame");
    validate_feature_tensors(&out, None).expect("output validates");
    (out, stats)
}
