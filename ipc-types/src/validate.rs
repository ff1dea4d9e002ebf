//! Validation of every message: finite values, counts within capacity, masks consistent, codes in
//! range, time moving forward. A receiver calls these before it trusts a sample; a failure is a
//! rejected frame with a reason, never a panic.

use crate::capacity::*;
use crate::inputs::*;
use crate::messages::*;

/// Why a message was refused. `Copy`, small, with a `Display`; callers match on it.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ValidationError {
    #[error("contract hash {found:#018x} differs from this build's {expected:#018x}")]
    ContractHash { expected: u64, found: u64 },
    #[error("{field}: count {count} exceeds capacity {capacity}")]
    CountOverCapacity {
        field: &'static str,
        count: u32,
        capacity: u32,
    },
    #[error("{field}[{index}]: value is NaN or infinite")]
    NonFinite { field: &'static str, index: u32 },
    #[error("{field}[{index}]: mask byte {value} is neither 0 nor 1")]
    BadMask {
        field: &'static str,
        index: u32,
        value: u8,
    },
    #[error("{field}[{index}]: code {value} is out of range")]
    BadCode {
        field: &'static str,
        index: u32,
        value: u32,
    },
    #[error("{field}[{index}]: mask does not match the count or the per-point mask")]
    InconsistentMask { field: &'static str, index: u32 },
    #[error("frame {frame_id}: time {time_us} us does not move forward from {previous_us} us")]
    TimeNotForward {
        frame_id: u64,
        time_us: i64,
        previous_us: i64,
    },
    #[error("{field}: time {time_us} us does not move forward from {previous_us} us")]
    InputTimeNotForward {
        field: &'static str,
        time_us: i64,
        previous_us: i64,
    },
    #[error("frame id {frame_id} does not move forward from {previous}")]
    FrameIdNotForward { frame_id: u64, previous: u64 },
    #[error("the current ego state (last history step) is not valid")]
    NoCurrentEgoState,
    /// A finite f64 the model's f32 tensors cannot hold (found by fuzzing: such a frame passed
    /// and the tensorizer's output check refused it).
    #[error("{field}[{index}]: {value:e} is finite but beyond the f32 range the model reads")]
    BeyondF32 {
        field: &'static str,
        index: u32,
        value: f64,
    },
    #[error("{field}: {value} is outside [{min}, {max}]")]
    OutOfRange {
        field: &'static str,
        value: f32,
        min: f32,
        max: f32,
    },
    #[error("header flag {flag}: {detail}")]
    FlagConflict {
        flag: &'static str,
        detail: &'static str,
    },
}

type Result<T = ()> = core::result::Result<T, ValidationError>;

fn finite_all(field: &'static str, values: &[f32]) -> Result {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(ValidationError::NonFinite {
            field,
            index: i as u32,
        }),
    }
}

/// Finite, and within what an f32 holds: every f64 of a message ends up in the model's f32
/// tensors (directly or as a difference of two of them).
fn finite_all64(field: &'static str, values: &[f64]) -> Result {
    for (i, &v) in values.iter().enumerate() {
        if !v.is_finite() {
            return Err(ValidationError::NonFinite {
                field,
                index: i as u32,
            });
        }
        if v.abs() > f32::MAX as f64 {
            return Err(ValidationError::BeyondF32 {
                field,
                index: i as u32,
                value: v,
            });
        }
    }
    Ok(())
}

fn mask_all(field: &'static str, values: &[u8]) -> Result {
    match values.iter().position(|&v| v > 1) {
        None => Ok(()),
        Some(i) => Err(ValidationError::BadMask {
            field,
            index: i as u32,
            value: values[i],
        }),
    }
}

fn count(field: &'static str, count: u32, capacity: usize) -> Result {
    if count as usize > capacity {
        Err(ValidationError::CountOverCapacity {
            field,
            count,
            capacity: capacity as u32,
        })
    } else {
        Ok(())
    }
}

fn code(field: &'static str, index: usize, value: u8, max: u8) -> Result {
    if value > max {
        Err(ValidationError::BadCode {
            field,
            index: index as u32,
            value: value as u32,
        })
    } else {
        Ok(())
    }
}

fn map_state(field: &'static str, s: &MapState) -> Result {
    finite_all64(field, &[s.x, s.y, s.heading, s.vx, s.vy])
}

fn polyline<const N: usize>(field: &'static str, p: &Polyline<N>) -> Result {
    count(field, p.count, N)?;
    finite_all(field, p.points[..p.count as usize].as_flattened())
}

/// Checks a header against this build's contract and, where given, the previous frame's header.
/// Frame ids must grow and scenario time must not go back.
pub fn validate_header(h: &Header, previous: Option<&Header>) -> Result {
    let expected = crate::contract_hash();
    if h.contract_hash != expected {
        return Err(ValidationError::ContractHash {
            expected,
            found: h.contract_hash,
        });
    }
    if let Some(p) = previous {
        if h.frame_id <= p.frame_id {
            return Err(ValidationError::FrameIdNotForward {
                frame_id: h.frame_id,
                previous: p.frame_id,
            });
        }
        if h.scenario_time_us < p.scenario_time_us {
            return Err(ValidationError::TimeNotForward {
                frame_id: h.frame_id,
                time_us: h.scenario_time_us,
                previous_us: p.scenario_time_us,
            });
        }
    }
    Ok(())
}

/// Validates a PerceptionFrame (counts, finite values, codes, masks, the current ego state).
/// Values beyond the counts are not read.
pub fn validate_perception_frame(f: &PerceptionFrame, previous: Option<&Header>) -> Result {
    validate_header(&f.header, previous)?;
    mask_all("ego.history_valid", &f.ego.history_valid)?;
    if f.ego.history_valid[T_H - 1] != 1 {
        return Err(ValidationError::NoCurrentEgoState);
    }
    for (t, s) in f.ego.history.iter().enumerate() {
        if f.ego.history_valid[t] == 1 {
            map_state("ego.history", s)?;
        }
    }
    finite_all64(
        "ego",
        &[
            f.ego.ax_mps2,
            f.ego.ay_mps2,
            f.ego.yaw_rate_radps,
            f.ego.steering_rad,
            f.ego.length_m,
            f.ego.width_m,
        ],
    )?;
    count("agent_count", f.agent_count, FRAME_AGENTS)?;
    count("static_count", f.static_count, FRAME_STATICS)?;
    count("lane_count", f.lane_count, FRAME_LANES)?;
    count("crosswalk_count", f.crosswalk_count, FRAME_CROSSWALKS)?;
    count("road_edge_count", f.road_edge_count, FRAME_ROAD_EDGES)?;
    for (i, a) in f.agents[..f.agent_count as usize].iter().enumerate() {
        mask_all("agents.history_valid", &a.history_valid)?;
        code("agents.agent_type", i, a.agent_type, agent_type::MAX)?;
        code("agents.size_is_default", i, a.size_is_default, 1)?;
        finite_all("agents.size", &[a.length_m, a.width_m])?;
        for (t, s) in a.history.iter().enumerate() {
            if a.history_valid[t] == 1 {
                map_state("agents.history", s)?;
            }
        }
    }
    for (i, s) in f.statics[..f.static_count as usize].iter().enumerate() {
        code("statics.kind", i, s.kind, static_kind::MAX)?;
        finite_all64("statics.pose", &[s.x, s.y, s.heading])?;
        finite_all("statics.size", &[s.length_m, s.width_m])?;
    }
    for (i, l) in f.lanes[..f.lane_count as usize].iter().enumerate() {
        polyline("lanes.centerline", &l.centerline)?;
        polyline("lanes.left_boundary", &l.left_boundary)?;
        polyline("lanes.right_boundary", &l.right_boundary)?;
        if l.centerline.count < 2 {
            return Err(ValidationError::InconsistentMask {
                field: "lanes.centerline",
                index: i as u32,
            });
        }
        code("lanes.kind", i, l.kind, lane_kind::MAX)?;
        code(
            "lanes.is_intersection",
            i,
            l.is_intersection,
            tristate::UNKNOWN,
        )?;
        code("lanes.on_route", i, l.on_route, 1)?;
        code("lanes.has_speed_limit", i, l.has_speed_limit, 1)?;
        code(
            "lanes.traffic_light",
            i,
            l.traffic_light,
            traffic_light::MAX,
        )?;
        if l.has_speed_limit == 1 {
            finite_all("lanes.speed_limit_mps", &[l.speed_limit_mps])?;
        }
    }
    for c in &f.crosswalks[..f.crosswalk_count as usize] {
        polyline("crosswalks", c)?;
    }
    for e in &f.road_edges[..f.road_edge_count as usize] {
        polyline("road_edges", e)?;
    }
    Ok(())
}

/// Validates FeatureTensors: finite everywhere, masks 0/1 and consistent with the counts
/// (a polyline is valid exactly when one of its points is), padding all zero.
pub fn validate_feature_tensors(f: &FeatureTensors, previous: Option<&Header>) -> Result {
    validate_header(&f.header, previous)?;
    count("agent_count", f.agent_count, N_A)?;
    count("static_count", f.static_count, N_S)?;
    count("map_count", f.map_count, N_M)?;
    finite_all64("map_from_ego", &f.map_from_ego)?;
    finite_all("ego_state", &f.ego_state)?;
    finite_all("agents", f.agents.as_flattened().as_flattened())?;
    finite_all("static_objects", f.static_objects.as_flattened())?;
    finite_all("map_points", f.map_points.as_flattened().as_flattened())?;
    finite_all("map_attrs", f.map_attrs.as_flattened())?;
    mask_all("agents_mask", f.agents_mask.as_flattened())?;
    mask_all("static_mask", &f.static_mask)?;
    mask_all("map_points_mask", f.map_points_mask.as_flattened())?;
    mask_all("map_mask", &f.map_mask)?;
    finite_all("reference_line", f.reference_line.as_flattened())?;
    mask_all("reference_mask", &f.reference_mask)?;
    // the decoder walks along the line: its direction must be a unit vector and its points no
    // farther apart than the arc-length spacing (a chord is never longer than its arc; it is
    // shorter where the line turns), or a plan decoded along it lands somewhere else
    for r in &f.reference_line {
        let norm = r[2].hypot(r[3]);
        if (norm - 1.0).abs() > 1e-3 {
            return Err(ValidationError::OutOfRange {
                field: "reference_line direction norm",
                value: norm,
                min: 0.999,
                max: 1.001,
            });
        }
    }
    let spacing = REF_SPACING_M as f32;
    for w in f.reference_line.windows(2) {
        let step = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        if !(0.0..=1.01 * spacing).contains(&step) {
            return Err(ValidationError::OutOfRange {
                field: "reference_line spacing",
                value: step,
                min: 0.0,
                max: 1.01 * spacing,
            });
        }
    }
    for (i, m) in f.agents_mask.iter().enumerate() {
        let any = m.contains(&1);
        if any != (i < f.agent_count as usize) {
            return Err(ValidationError::InconsistentMask {
                field: "agents_mask",
                index: i as u32,
            });
        }
    }
    for (i, &m) in f.static_mask.iter().enumerate() {
        if (m == 1) != (i < f.static_count as usize) {
            return Err(ValidationError::InconsistentMask {
                field: "static_mask",
                index: i as u32,
            });
        }
    }
    for (i, (&m, pts)) in f.map_mask.iter().zip(&f.map_points_mask).enumerate() {
        let any = pts.contains(&1);
        if (m == 1) != (i < f.map_count as usize) || any != (m == 1) {
            return Err(ValidationError::InconsistentMask {
                field: "map_mask",
                index: i as u32,
            });
        }
    }
    Ok(())
}

/// Validates PlanCandidates: finite trajectories and probabilities within [0, 1], a scene index
/// in range, masks 0/1, no candidates where the header says inference was skipped. An empty
/// candidate set is valid here (the safety stage falls back).
pub fn validate_plan_candidates(p: &PlanCandidates, previous: Option<&Header>) -> Result {
    validate_header(&p.header, previous)?;
    count("candidate_count", p.candidate_count, K_A)?;
    if p.header.flags & flags::INFERENCE_SKIPPED != 0 && p.candidate_count != 0 {
        return Err(ValidationError::FlagConflict {
            flag: "INFERENCE_SKIPPED",
            detail: "set on candidates with candidate_count > 0",
        });
    }
    let k = p.candidate_count as usize;
    finite_all64("map_from_ego", &p.map_from_ego)?;
    finite_all(
        "trajectories",
        p.trajectories[..k].as_flattened().as_flattened(),
    )?;
    finite_all("probabilities", &p.probabilities[..k])?;
    finite_all("scene_probabilities", &p.scene_probabilities)?;
    for &pr in p.probabilities[..k].iter().chain(&p.scene_probabilities) {
        if !(0.0..=1.0).contains(&pr) {
            return Err(ValidationError::OutOfRange {
                field: "probabilities",
                value: pr,
                min: 0.0,
                max: 1.0,
            });
        }
    }
    if p.routed_scene as usize >= N_SCENE {
        return Err(ValidationError::BadCode {
            field: "routed_scene",
            index: 0,
            value: p.routed_scene,
        });
    }
    mask_all("prediction_mask", &p.prediction_mask)?;
    for (a, pred) in p.predictions.iter().enumerate() {
        if p.prediction_mask[a] == 1 {
            finite_all("predictions", pred.as_flattened())?;
        }
    }
    Ok(())
}

/// Validates a SafeTrajectory: finite points, a known status, a candidate index that agrees
/// with the status.
pub fn validate_safe_trajectory(s: &SafeTrajectory, previous: Option<&Header>) -> Result {
    validate_header(&s.header, previous)?;
    finite_all64("points", s.points.as_flattened())?;
    code("status", 0, s.status, plan_status::MAX)?;
    let is_candidate = s.status == plan_status::CANDIDATE;
    if is_candidate != (s.candidate_index >= 0) || s.candidate_index >= K_A as i32 {
        return Err(ValidationError::BadCode {
            field: "candidate_index",
            index: 0,
            value: s.candidate_index as u32,
        });
    }
    finite_all("probability", &[s.probability])?;
    Ok(())
}

fn hash_matches(found: u64) -> Result {
    let expected = crate::contract_hash();
    if found != expected {
        return Err(ValidationError::ContractHash { expected, found });
    }
    Ok(())
}

fn time_forward(field: &'static str, time_us: i64, previous_us: Option<i64>) -> Result {
    match previous_us {
        Some(p) if time_us <= p => Err(ValidationError::InputTimeNotForward {
            field,
            time_us,
            previous_us: p,
        }),
        _ => Ok(()),
    }
}

fn positive(field: &'static str, value: f64) -> Result {
    // also refuses NaN: no comparison holds for it
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::OutOfRange {
            field,
            value: value as f32,
            min: 0.0,
            max: f32::MAX,
        })
    }
}

/// Validates an EgoStatus: this build's contract hash, finite values, a positive box, and a
/// timestamp later than `previous_us` (the last accepted one), where given.
pub fn validate_ego_status(e: &EgoStatus, previous_us: Option<i64>) -> Result {
    hash_matches(e.contract_hash)?;
    finite_all64(
        "ego_status",
        &[
            e.x_m,
            e.y_m,
            e.heading_rad,
            e.vx_mps,
            e.vy_mps,
            e.ax_mps2,
            e.ay_mps2,
            e.yaw_rate_radps,
            e.steering_rad,
            e.length_m,
            e.width_m,
        ],
    )?;
    positive("ego_status.length_m", e.length_m)?;
    positive("ego_status.width_m", e.width_m)?;
    time_forward("ego_status.timestamp_us", e.timestamp_us, previous_us)
}

/// Validates an ObjectList: this build's contract hash, a count within [`OBJECT_LIST_CAP`],
/// the over-capacity flag 0 or 1, and per object a non-zero track id (unique in the list), a
/// known type, finite values and a positive box; the timestamp later than `previous_us`.
/// Values beyond the count are not read.
pub fn validate_object_list(l: &ObjectList, previous_us: Option<i64>) -> Result {
    hash_matches(l.contract_hash)?;
    count("object_list.count", l.count, OBJECT_LIST_CAP)?;
    code("object_list.over_capacity", 0, l.over_capacity, 1)?;
    time_forward("object_list.timestamp_us", l.timestamp_us, previous_us)?;
    let objects = l.objects();
    for (i, o) in objects.iter().enumerate() {
        if o.track_id == 0 {
            return Err(ValidationError::BadCode {
                field: "objects.track_id",
                index: i as u32,
                value: 0,
            });
        }
        code("objects.object_type", i, o.object_type, object_type::MAX)?;
        code("objects.size_is_default", i, o.size_is_default, 1)?;
        finite_all64(
            "objects.pose",
            &[o.x_m, o.y_m, o.heading_rad, o.vx_mps, o.vy_mps],
        )
        .map_err(|_| ValidationError::NonFinite {
            field: "objects.pose",
            index: i as u32,
        })?;
        positive("objects.length_m", f64::from(o.length_m))?;
        positive("objects.width_m", f64::from(o.width_m))?;
    }
    // duplicate ids would make two tracks of one: O(n^2) over at most OBJECT_LIST_CAP objects,
    // no allocation
    for (i, o) in objects.iter().enumerate() {
        if objects[..i].iter().any(|p| p.track_id == o.track_id) {
            return Err(ValidationError::BadCode {
                field: "objects.track_id (duplicate)",
                index: i as u32,
                value: o.track_id as u32,
            });
        }
    }
    Ok(())
}
