//! The contract as data: a JSON description of capacities, channel tables, model inputs and
//! outputs and message sizes, and the hash over it that every exported model carries.

use crate::capacity::*;
use crate::channels::*;
use crate::control::*;
use crate::inputs::*;
use crate::messages::*;
use core::mem::size_of;
use serde_json::{Value, json};

/// Version of the contract; bump it on any change of meaning that the layout does not show.
pub const CONTRACT_VERSION: u32 = 1;

/// One tensor of the model's interface (batch axis first, not listed in `shape`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct TensorSpec {
    pub name: &'static str,
    pub dtype: &'static str,
    /// Shape without the leading batch axis.
    pub shape: Vec<usize>,
    /// Name of the channel table of the last axis, if any.
    pub channels: Option<&'static str>,
}

fn spec(
    name: &'static str,
    dtype: &'static str,
    shape: &[usize],
    channels: Option<&'static str>,
) -> TensorSpec {
    TensorSpec {
        name,
        dtype,
        shape: shape.to_vec(),
        channels,
    }
}

/// The model's inputs, in order; `FeatureTensors` holds each under the same name.
pub fn model_inputs() -> Vec<TensorSpec> {
    vec![
        spec("ego_state", "float32", &[EGO_CH], Some("ego")),
        spec("agents", "float32", &[N_A, T_H, AGENT_CH], Some("agent")),
        spec("agents_mask", "uint8", &[N_A, T_H], None),
        spec(
            "static_objects",
            "float32",
            &[N_S, STATIC_CH],
            Some("static"),
        ),
        spec("static_mask", "uint8", &[N_S], None),
        spec(
            "map_points",
            "float32",
            &[N_M, L_P, MAP_POINT_CH],
            Some("map_point"),
        ),
        spec("map_points_mask", "uint8", &[N_M, L_P], None),
        spec(
            "map_attrs",
            "float32",
            &[N_M, MAP_ATTR_CH],
            Some("map_attr"),
        ),
        spec("map_mask", "uint8", &[N_M], None),
        spec(
            "reference_line",
            "float32",
            &[N_R, REF_CH],
            Some("reference"),
        ),
        spec("reference_mask", "uint8", &[N_R], None),
    ]
}

/// The model's outputs, in order.
pub fn model_outputs() -> Vec<TensorSpec> {
    vec![
        spec(
            "trajectories",
            "float32",
            &[K_A, T_F, MODEL_TRAJ_CH],
            Some("model_traj"),
        ),
        spec("probabilities", "float32", &[K_A], None),
        spec("scene_probabilities", "float32", &[N_SCENE], None),
        spec(
            "predictions",
            "float32",
            &[N_A, T_F, PRED_CH],
            Some("prediction"),
        ),
    ]
}

fn description_without_hash() -> Value {
    json!({
        "format": "emoe-contract",
        "version": CONTRACT_VERSION,
        "frames": {
            "ego": "origin at the ego reference point at the current step, x forward, y left; the reference point is the ego pose the feed reports (scenario files: the box centre, like every track; the simulator converts to and from its rear-axle state)",
            "agents": "box centre",
            "angles": "radians, counter-clockwise from +x, wrapped to (-pi, pi]",
            "history_order": "t = 0 oldest, t = T_H - 1 current",
        },
        "dt_s": DT_S,
        "reference_line": {
            "spacing_m": REF_SPACING_M,
            "origin_index": REF_ORIGIN_INDEX,
            "meaning": "the route's centreline by arc length from origin_index * spacing_m behind the ego's projection onto it; continued straight where no lane is (reference_mask 0); where the route goes on in the lane beside (FrameLane.route_index), blended over to that lane from where the ego is",
        },
        "capacities": {
            "T_H": T_H, "T_F": T_F, "N_A": N_A, "N_S": N_S, "N_M": N_M, "L_P": L_P,
            "K_A": K_A, "N_SCENE": N_SCENE, "N_R": N_R,
            "FRAME_AGENTS": FRAME_AGENTS, "FRAME_STATICS": FRAME_STATICS, "FRAME_LANES": FRAME_LANES,
            "LANE_POINTS": LANE_POINTS, "FRAME_CROSSWALKS": FRAME_CROSSWALKS,
            "CROSSWALK_POINTS": CROSSWALK_POINTS, "FRAME_ROAD_EDGES": FRAME_ROAD_EDGES,
            "ROAD_EDGE_POINTS": ROAD_EDGE_POINTS, "OBJECT_LIST_CAP": OBJECT_LIST_CAP,
        },
        "channels": {
            "ego": EGO_CHANNELS, "agent": AGENT_CHANNELS, "static": STATIC_CHANNELS,
            "map_point": MAP_POINT_CHANNELS, "map_attr": MAP_ATTR_CHANNELS, "reference": REF_POINT_CHANNELS,
            "traj": TRAJ_CHANNELS, "model_traj": MODEL_TRAJ_CHANNELS, "prediction": PRED_CHANNELS,
        },
        "ego_dropout_channels": EGO_DROPOUT_CHANNELS,
        "scenes": SCENE_NAMES,
        "model_inputs": model_inputs(),
        "model_outputs": model_outputs(),
        "layouts": crate::layout::layouts(),
        "type_names": crate::layout::MESSAGE_TYPE_NAMES.iter().map(|(m, t)| (m.to_string(), Value::String(t.to_string()))).collect::<serde_json::Map<_, _>>(),
        "message_sizes": {
            "Header": size_of::<Header>(),
            "PerceptionFrame": size_of::<PerceptionFrame>(),
            "FeatureTensors": size_of::<FeatureTensors>(),
            "PlanCandidates": size_of::<PlanCandidates>(),
            "SafeTrajectory": size_of::<SafeTrajectory>(),
            "ControlRequest": size_of::<ControlRequest>(),
            "ControlResponse": size_of::<ControlResponse>(),
            "EgoStatus": size_of::<EgoStatus>(),
            "ObjectList": size_of::<ObjectList>(),
        },
        "object_types": {
            "VEHICLE": object_type::VEHICLE, "PEDESTRIAN": object_type::PEDESTRIAN,
            "CYCLIST": object_type::CYCLIST, "OTHER": object_type::OTHER,
            "STATIC": object_type::STATIC,
        },
        "services": SERVICES,
        "control": {
            "path_cap": CONTROL_PATH_CAP,
            "message_cap": CONTROL_MESSAGE_CAP,
            "kinds": { "status": control_kind::STATUS, "load_model": control_kind::LOAD_MODEL },
            "status": { "ok": ControlStatus::Ok as u32, "refused": ControlStatus::Refused as u32, "bad_request": ControlStatus::BadRequest as u32 },
            "errors": ControlErrorKind::ALL.iter().map(|k| (k.name().to_string(), Value::from(*k as u32))).collect::<serde_json::Map<_, _>>(),
        },
        "header_flags": flags::NAMES.iter().map(|(v, n)| (n.to_string(), Value::from(*v))).collect::<serde_json::Map<_, _>>(),
        // SafeTrajectory.status and .reasons, name -> value, from the tables the Rust side
        // prints with (plan_status::NAMES, reason::NAMES)
        "plan_status": plan_status::NAMES.iter().map(|(v, n)| (n.to_string(), Value::from(*v))).collect::<serde_json::Map<_, _>>(),
        // Header.stamps index -> stage
        "stages": Stage::ALL.iter().map(|s| (s.name().to_string(), Value::from(*s as u32))).collect::<serde_json::Map<_, _>>(),
        "reasons": reason::NAMES.iter().map(|(v, n)| (n.to_string(), Value::from(*v))).collect::<serde_json::Map<_, _>>(),
    })
}

/// FNV-1a, 64 bit: stable across platforms and languages, enough to tell layouts apart.
const fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut i = 0;
    while i < bytes.len() {
        h ^= bytes[i] as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
        i += 1;
    }
    h
}

/// The contract hash: FNV-1a 64 over the canonical (key-sorted, compact) JSON description.
/// Every exported model carries it; the inference stage refuses a model whose hash differs.
pub fn contract_hash() -> u64 {
    static HASH: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *HASH.get_or_init(|| {
        // serde_json's default map is a BTreeMap: keys serialise sorted, so this is canonical.
        let canonical = serde_json::to_string(&description_without_hash()).unwrap_or_default();
        fnv1a64(canonical.as_bytes())
    })
}

/// The hash as the text stored in model metadata and `contract.json`.
pub fn contract_hash_hex() -> String {
    format!("{:016x}", contract_hash())
}

/// The full JSON description, hash included, as written to `models/emoe/contract.json`.
pub fn contract_json() -> String {
    let mut d = description_without_hash();
    d["contract_hash"] = Value::String(contract_hash_hex());
    let mut s = serde_json::to_string_pretty(&d).unwrap_or_default();
    s.push('\n');
    s
}

/// Where the generated contract lives in the repository, relative to this crate.
pub const CONTRACT_JSON_PATH: &str = "../models/emoe/contract.json";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv_known_vectors() {
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
    }

    #[test]
    fn committed_contract_json_matches_this_build() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(CONTRACT_JSON_PATH);
        let on_disk = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        assert!(
            on_disk == contract_json(),
            "{} drifted from ipc-types: run `cargo run -p ipc-types --bin gen-contract`",
            path.display()
        );
    }

    #[test]
    fn inputs_match_feature_tensors_layout() {
        // every model input is a field of FeatureTensors with the same number of elements
        let f = FeatureTensors::boxed_zeroed();
        let sizes = [
            ("ego_state", size_of_val(&f.ego_state) / 4),
            ("agents", size_of_val(&f.agents) / 4),
            ("agents_mask", size_of_val(&f.agents_mask)),
            ("static_objects", size_of_val(&f.static_objects) / 4),
            ("static_mask", size_of_val(&f.static_mask)),
            ("map_points", size_of_val(&f.map_points) / 4),
            ("map_points_mask", size_of_val(&f.map_points_mask)),
            ("map_attrs", size_of_val(&f.map_attrs) / 4),
            ("map_mask", size_of_val(&f.map_mask)),
            ("reference_line", size_of_val(&f.reference_line) / 4),
            ("reference_mask", size_of_val(&f.reference_mask)),
        ];
        let inputs = model_inputs();
        assert_eq!(inputs.len(), sizes.len());
        for (spec, (name, n)) in inputs.iter().zip(sizes) {
            assert_eq!(spec.name, name);
            assert_eq!(spec.shape.iter().product::<usize>(), n, "{name}");
        }
    }
}
