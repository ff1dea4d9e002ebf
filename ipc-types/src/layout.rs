//! Byte layouts of every message, described as data so other languages (the Python example
//! post-processor, tools) can map the same shared memory without a hand-written copy. The
//! description is part of `contract.json` and of the contract hash.

use crate::capacity::*;
use crate::channels::*;
use crate::control::*;
use crate::inputs::*;
use crate::messages::*;
use core::mem::{align_of, offset_of, size_of};

/// One field of a `#[repr(C)]` struct: element type (a primitive such as `f32`, or the name of
/// another struct in the layout table), array shape (empty for a scalar) and byte offset.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct FieldLayout {
    pub name: &'static str,
    pub ty: String,
    pub shape: Vec<usize>,
    pub offset: usize,
}

/// One struct: its fields in declaration order, size and alignment.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct StructLayout {
    pub name: String,
    pub size: usize,
    pub align: usize,
    pub fields: Vec<FieldLayout>,
}

fn field(name: &'static str, offset: usize, ty: &str, shape: &[usize]) -> FieldLayout {
    FieldLayout {
        name,
        ty: ty.to_string(),
        shape: shape.to_vec(),
        offset,
    }
}

macro_rules! layout {
    ($t:ty, $name:expr, { $( $f:ident : $ty:expr, [$($d:expr),*] );* $(;)? }) => {
        StructLayout {
            name: $name.to_string(),
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![ $( field(stringify!($f), offset_of!($t, $f), &$ty, &[$($d),*]) ),* ],
        }
    };
}

fn polyline_name<const N: usize>() -> String {
    format!("Polyline{N}")
}

fn polyline<const N: usize>() -> StructLayout {
    layout!(Polyline<N>, polyline_name::<N>(), {
        count: "u32", []; _pad: "u32", []; points: "f32", [N, 2];
    })
}

/// Every struct of the contract, dependencies before their users.
pub fn layouts() -> Vec<StructLayout> {
    let lane_pl = polyline_name::<LANE_POINTS>();
    let cw_pl = polyline_name::<CROSSWALK_POINTS>();
    let edge_pl = polyline_name::<ROAD_EDGE_POINTS>();
    let mut v = vec![
        layout!(StageStamp, "StageStamp", { received_ns: "u64", []; published_ns: "u64", []; }),
        layout!(Header, "Header", {
            frame_id: "u64", []; scenario_time_us: "i64", []; deadline_ns: "u64", [];
            stamps: "StageStamp", [N_STAGES]; contract_hash: "u64", []; flags: "u32", [];
            _pad: "u32", []; model_version: "u8", [MODEL_VERSION_LEN];
        }),
        layout!(MapState, "MapState", {
            x: "f64", []; y: "f64", []; heading: "f64", []; vx: "f64", []; vy: "f64", [];
        }),
        layout!(FrameEgo, "FrameEgo", {
            history: "MapState", [T_H]; history_valid: "u8", [T_H]; _pad: "u8", [4];
            ax_mps2: "f64", []; ay_mps2: "f64", []; yaw_rate_radps: "f64", [];
            steering_rad: "f64", []; length_m: "f64", []; width_m: "f64", [];
        }),
        layout!(FrameAgent, "FrameAgent", {
            track_id: "u64", []; history: "MapState", [T_H]; history_valid: "u8", [T_H];
            agent_type: "u8", []; size_is_default: "u8", []; _pad: "u8", [2];
            length_m: "f32", []; width_m: "f32", [];
        }),
        layout!(FrameStatic, "FrameStatic", {
            track_id: "u64", []; x: "f64", []; y: "f64", []; heading: "f64", [];
            length_m: "f32", []; width_m: "f32", []; kind: "u8", []; _pad: "u8", [7];
        }),
        polyline::<LANE_POINTS>(),
    ];
    if CROSSWALK_POINTS != LANE_POINTS {
        v.push(polyline::<CROSSWALK_POINTS>());
    }
    if ROAD_EDGE_POINTS != LANE_POINTS && ROAD_EDGE_POINTS != CROSSWALK_POINTS {
        v.push(polyline::<ROAD_EDGE_POINTS>());
    }
    v.extend([
        layout!(FrameLane, "FrameLane", {
            lane_id: "u64", []; centerline: lane_pl, []; left_boundary: lane_pl, [];
            right_boundary: lane_pl, []; speed_limit_mps: "f32", []; has_speed_limit: "u8", [];
            kind: "u8", []; is_intersection: "u8", []; on_route: "u8", [];
            traffic_light: "u8", []; route_index: "u8", []; _pad: "u8", [6];
        }),
        layout!(PerceptionFrame, "PerceptionFrame", {
            header: "Header", []; ego: "FrameEgo", []; agent_count: "u32", [];
            static_count: "u32", []; lane_count: "u32", []; crosswalk_count: "u32", [];
            road_edge_count: "u32", []; _pad: "u32", []; agents: "FrameAgent", [FRAME_AGENTS];
            statics: "FrameStatic", [FRAME_STATICS]; lanes: "FrameLane", [FRAME_LANES];
            crosswalks: cw_pl, [FRAME_CROSSWALKS]; road_edges: edge_pl, [FRAME_ROAD_EDGES];
        }),
        layout!(FeatureTensors, "FeatureTensors", {
            header: "Header", []; map_from_ego: "f64", [3]; agent_count: "u32", [];
            static_count: "u32", []; map_count: "u32", []; _pad: "u32", [];
            agent_track_ids: "u64", [N_A]; ego_state: "f32", [EGO_CH];
            agents: "f32", [N_A, T_H, AGENT_CH]; agents_mask: "u8", [N_A, T_H];
            static_objects: "f32", [N_S, STATIC_CH]; static_mask: "u8", [N_S];
            map_points: "f32", [N_M, L_P, MAP_POINT_CH]; map_points_mask: "u8", [N_M, L_P];
            map_attrs: "f32", [N_M, MAP_ATTR_CH]; map_mask: "u8", [N_M];
            reference_line: "f32", [N_R, REF_CH]; reference_mask: "u8", [N_R];
        }),
        layout!(PlanCandidates, "PlanCandidates", {
            header: "Header", []; map_from_ego: "f64", [3]; candidate_count: "u32", [];
            routed_scene: "u32", []; trajectories: "f32", [K_A, T_F, TRAJ_CH];
            probabilities: "f32", [K_A]; scene_probabilities: "f32", [N_SCENE];
            inference_us: "u32", []; predictions: "f32", [N_A, T_F, PRED_CH - 1];
            prediction_mask: "u8", [N_A]; agent_track_ids: "u64", [N_A];
        }),
        layout!(SafeTrajectory, "SafeTrajectory", {
            header: "Header", []; points: "f64", [T_F, TRAJ_CH]; status: "u8", [];
            _pad: "u8", [3]; candidate_index: "i32", []; reasons: "u32", [];
            probability: "f32", [];
        }),
        layout!(ControlRequest, "ControlRequest", {
            contract_hash: "u64", []; kind: "u32", []; path_len: "u32", [];
            path: "u8", [CONTROL_PATH_CAP];
        }),
        layout!(ControlResponse, "ControlResponse", {
            contract_hash: "u64", []; kind: "u32", []; status: "u32", []; error: "u32", [];
            provider_flags: "u32", []; last_frame_id: "u64", []; frames: "u64", [];
            swaps: "u64", []; refusals: "u64", []; bad_requests: "u64", [];
            model_version: "u8", [MODEL_VERSION_LEN]; message_len: "u32", []; _pad: "u32", [];
            message: "u8", [CONTROL_MESSAGE_CAP];
        }),
        layout!(EgoStatus, "EgoStatus", {
            contract_hash: "u64", []; sequence: "u64", []; timestamp_us: "i64", [];
            x_m: "f64", []; y_m: "f64", []; heading_rad: "f64", []; vx_mps: "f64", [];
            vy_mps: "f64", []; ax_mps2: "f64", []; ay_mps2: "f64", [];
            yaw_rate_radps: "f64", []; steering_rad: "f64", []; length_m: "f64", [];
            width_m: "f64", [];
        }),
        layout!(TrackedObject, "TrackedObject", {
            track_id: "u64", []; x_m: "f64", []; y_m: "f64", []; heading_rad: "f64", [];
            vx_mps: "f64", []; vy_mps: "f64", []; length_m: "f32", []; width_m: "f32", [];
            object_type: "u8", []; size_is_default: "u8", []; _pad: "u8", [6];
        }),
        layout!(ObjectList, "ObjectList", {
            contract_hash: "u64", []; sequence: "u64", []; timestamp_us: "i64", [];
            count: "u32", []; over_capacity: "u8", []; _pad: "u8", [3];
            objects: "TrackedObject", [OBJECT_LIST_CAP];
        }),
    ]);
    v
}

/// The iceoryx2 type name of each message (the `#[type_name]` of its struct), which a
/// subscriber in another language must declare to connect.
pub const MESSAGE_TYPE_NAMES: [(&str, &str); 8] = [
    ("PerceptionFrame", "emoe::PerceptionFrame"),
    ("FeatureTensors", "emoe::FeatureTensors"),
    ("PlanCandidates", "emoe::PlanCandidates"),
    ("SafeTrajectory", "emoe::SafeTrajectory"),
    ("ControlRequest", "emoe::ControlRequest"),
    ("ControlResponse", "emoe::ControlResponse"),
    ("EgoStatus", "emoe::EgoStatus"),
    ("ObjectList", "emoe::ObjectList"),
];

/// Bytes of a primitive field type of the layout table (`"f32"`, `"u64"`, ...); `None` for the
/// name of a struct.
pub fn primitive_size(ty: &str) -> Option<usize> {
    Some(match ty {
        "u8" | "i8" => 1,
        "u16" | "i16" => 2,
        "u32" | "i32" | "f32" => 4,
        "u64" | "i64" | "f64" => 8,
        _ => return None,
    })
}

/// A run of `count` primitives of type `ty` at byte `offset` of a message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PrimitiveRun {
    pub offset: usize,
    pub ty: String,
    pub count: usize,
}

/// The message `name` of the layout table flattened into runs of primitives, in byte order,
/// nested structs and arrays of them expanded (adjacent runs of one type merged): what a
/// field-by-field serialiser walks. `None` for a name the table does not have.
pub fn primitive_runs(name: &str) -> Option<Vec<PrimitiveRun>> {
    let table = layouts();
    let mut runs: Vec<PrimitiveRun> = Vec::new();
    fn walk(
        table: &[StructLayout],
        name: &str,
        base: usize,
        runs: &mut Vec<PrimitiveRun>,
    ) -> Option<()> {
        let s = table.iter().find(|s| s.name == name)?;
        for f in &s.fields {
            let n: usize = f.shape.iter().product();
            if let Some(size) = primitive_size(&f.ty) {
                let offset = base + f.offset;
                match runs.last_mut() {
                    Some(last) if last.ty == f.ty && last.offset + last.count * size == offset => {
                        last.count += n;
                    }
                    _ => runs.push(PrimitiveRun {
                        offset,
                        ty: f.ty.clone(),
                        count: n,
                    }),
                }
            } else {
                let inner = table.iter().find(|s| s.name == f.ty)?;
                for i in 0..n {
                    walk(table, &f.ty, base + f.offset + i * inner.size, runs)?;
                }
            }
        }
        Some(())
    }
    walk(&table, name, 0, &mut runs)?;
    Some(runs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitive_runs_cover_every_byte_of_every_message_once() {
        // no implicit padding inside a message: the runs tile it, up to the trailing bytes that
        // round its size to its alignment (FeatureTensors has 4)
        for (name, _) in MESSAGE_TYPE_NAMES {
            let (size, align) = layouts()
                .iter()
                .find(|s| s.name == name)
                .map(|s| (s.size, s.align))
                .expect("in the table");
            let runs = primitive_runs(name).expect("flattens");
            let mut at = 0;
            for r in &runs {
                assert_eq!(r.offset, at, "{name}: gap or overlap at {at}");
                at += r.count * primitive_size(&r.ty).expect("primitive");
            }
            assert!(
                at <= size && size - at < align,
                "{name}: {at} of {size} bytes"
            );
        }
        assert!(primitive_runs("NoSuchMessage").is_none());
    }

    #[test]
    fn type_names_are_the_derived_ones() {
        use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
        // SAFETY: type_name only returns the static name given by #[type_name].
        let derived = unsafe {
            [
                PerceptionFrame::type_name(),
                FeatureTensors::type_name(),
                PlanCandidates::type_name(),
                SafeTrajectory::type_name(),
                ControlRequest::type_name(),
                ControlResponse::type_name(),
                EgoStatus::type_name(),
                ObjectList::type_name(),
            ]
        };
        for ((_, name), d) in MESSAGE_TYPE_NAMES.iter().zip(derived) {
            assert_eq!(*name, d);
        }
    }

    #[test]
    fn service_table_names_known_message_types() {
        for s in crate::SERVICES {
            for t in [s.request, s.response]
                .into_iter()
                .filter(|t| !t.is_empty())
            {
                assert!(
                    MESSAGE_TYPE_NAMES.iter().any(|(_, n)| *n == t),
                    "service {}: {t} is not a contract message",
                    s.key
                );
            }
        }
    }

    /// Each described field must fit between its offset and the next one's, and the fields
    /// must cover the struct but for alignment padding: a field whose type was written wrong
    /// (or a field added to the struct and not here) breaks this.
    #[test]
    fn described_fields_tile_the_structs() {
        let all = layouts();
        let size_of_ty = |ty: &str| -> usize {
            primitive_size(ty)
                .or_else(|| all.iter().find(|s| s.name == ty).map(|s| s.size))
                .unwrap_or_else(|| panic!("unknown type {ty}"))
        };
        for s in &all {
            let mut end = 0usize;
            for f in &s.fields {
                assert!(
                    f.offset >= end,
                    "{}.{} overlaps the previous field",
                    s.name,
                    f.name
                );
                let elem = size_of_ty(&f.ty);
                // a gap is only allowed as alignment padding before this field
                assert!(
                    f.offset - end < elem.min(8),
                    "{}.{}: unexplained gap",
                    s.name,
                    f.name
                );
                end = f.offset + elem * f.shape.iter().product::<usize>();
            }
            assert!(
                end <= s.size && s.size - end < s.align,
                "{}: fields do not cover it",
                s.name
            );
        }
    }
}
