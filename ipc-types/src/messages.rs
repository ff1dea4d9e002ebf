//! The messages exchanged between stages: `#[repr(C)]`, fixed capacity, explicit counts and
//! validity masks, so they can be written in place into iceoryx2's loaned shared memory.
//!
//! Masks and flags are `u8` (0 or 1), never `bool`: a byte written by another process that is
//! neither 0 nor 1 must be a validation error, not undefined behaviour.
//!
//! Build these structs in place (`Box::new_zeroed`, or iceoryx2's `loan_uninit` followed by
//! [`zeroed_in_place`](crate::zeroed_in_place)), never on the stack: they are hundreds of KiB.

use crate::capacity::*;
use crate::channels::{
    AGENT_CH, EGO_CH, MAP_ATTR_CH, MAP_POINT_CH, PRED_CH, REF_CH, STATIC_CH, TRAJ_CH,
};
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// The stages of the chain, in order; index into [`Header::stamps`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Stage {
    Adapter = 0,
    Tensorizer = 1,
    Inference = 2,
    Safety = 3,
}

impl Stage {
    pub const ALL: [Stage; N_STAGES] = [
        Stage::Adapter,
        Stage::Tensorizer,
        Stage::Inference,
        Stage::Safety,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Adapter => "perception-adapter",
            Stage::Tensorizer => "tensorizer",
            Stage::Inference => "inference",
            Stage::Safety => "safety",
        }
    }
}

/// When one stage received and published a frame, in `CLOCK_MONOTONIC` nanoseconds (shared by
/// all processes of one host). 0 where the stage has not seen the frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct StageStamp {
    pub received_ns: u64,
    pub published_ns: u64,
}

/// Header flag bits (`Header::flags`).
pub mod flags {
    /// Some input was dropped for lack of capacity (more agents, lanes, ... than fit).
    pub const TRUNCATED: u32 = 1 << 0;
    /// Inference ran on the CPU execution provider.
    pub const PROVIDER_CPU: u32 = 1 << 1;
    /// Inference ran on the CUDA execution provider.
    pub const PROVIDER_CUDA: u32 = 1 << 2;
    /// The published trajectory is a fallback, not a model candidate.
    pub const FALLBACK: u32 = 1 << 3;
    /// The chain missed the frame's deadline somewhere before this message.
    pub const DEADLINE_MISSED: u32 = 1 << 4;
    /// The route was derived from the ego's logged path (the feed had none).
    pub const ROUTE_DERIVED: u32 = 1 << 5;
    /// Set by the inference stage on PlanCandidates it answered without running the model:
    /// the input failed validation, the frame was already past its deadline, or a newer frame
    /// was waiting (load shedding). `candidate_count` is then 0 and the model version empty.
    /// The safety stage refuses such candidates with reason [`super::reason::INFERENCE_SKIPPED`]
    /// and publishes its fallback at once instead of waiting for the deadline. A model run
    /// that failed (non-finite output, an ONNX Runtime error) is not a skip: count 0, no flag,
    /// reason `NO_CANDIDATES`.
    pub const INFERENCE_SKIPPED: u32 = 1 << 6;
    /// Set by the perception adapter in live mode on a frame built without fresh inputs (no
    /// EgoStatus, or no ObjectList, for more than `[adapter].stale_after_cycles` cycles): the
    /// frame holds the last known state. The safety stage refuses its candidates with reason
    /// [`super::reason::STALE_INPUT`] and publishes its fallback.
    pub const STALE_INPUT: u32 = 1 << 7;

    /// Every flag bit with its name: the one table `contract.json` (and through it the Python
    /// side and the C header) and the recorder read.
    pub const NAMES: [(u32, &str); 8] = [
        (TRUNCATED, "TRUNCATED"),
        (PROVIDER_CPU, "PROVIDER_CPU"),
        (PROVIDER_CUDA, "PROVIDER_CUDA"),
        (FALLBACK, "FALLBACK"),
        (DEADLINE_MISSED, "DEADLINE_MISSED"),
        (ROUTE_DERIVED, "ROUTE_DERIVED"),
        (INFERENCE_SKIPPED, "INFERENCE_SKIPPED"),
        (STALE_INPUT, "STALE_INPUT"),
    ];
}

/// Length of the model-version string in [`Header::model_version`].
pub const MODEL_VERSION_LEN: usize = 48;

/// The header every message carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct Header {
    /// Monotonic per feed; the same id follows one frame through the whole chain.
    pub frame_id: u64,
    /// Scenario (or vehicle) time of the frame, microseconds.
    pub scenario_time_us: i64,
    /// The chain's deadline for this frame: `stamps[Adapter].published_ns + deadline`.
    pub deadline_ns: u64,
    /// Receive and publish stamps per stage, indexed by [`Stage`].
    pub stamps: [StageStamp; N_STAGES],
    /// The contract hash the producer was built for (see [`crate::contract_hash`]).
    pub contract_hash: u64,
    /// Bit set of [`flags`].
    pub flags: u32,
    pub _pad: u32,
    /// NUL-padded UTF-8 version of the model that produced the message (empty before inference).
    pub model_version: [u8; MODEL_VERSION_LEN],
}

impl Header {
    /// The model version as text (up to the first NUL), or `None` when it is not UTF-8.
    pub fn model_version_str(&self) -> Option<&str> {
        nul_padded_str(&self.model_version)
    }

    /// Sets the model version, truncated to [`MODEL_VERSION_LEN`] bytes at a char boundary.
    pub fn set_model_version(&mut self, version: &str) {
        write_nul_padded(&mut self.model_version, version);
    }

    pub fn stamp(&self, stage: Stage) -> &StageStamp {
        &self.stamps[stage as usize]
    }

    pub fn stamp_mut(&mut self, stage: Stage) -> &mut StageStamp {
        &mut self.stamps[stage as usize]
    }
}

/// The text of a NUL-padded UTF-8 field (up to the first NUL), or `None` when it is not UTF-8.
pub(crate) fn nul_padded_str(bytes: &[u8]) -> Option<&str> {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    core::str::from_utf8(&bytes[..end]).ok()
}

/// Writes `text` into a NUL-padded field, truncated at a char boundary; returns the bytes used.
pub(crate) fn write_nul_padded(field: &mut [u8], text: &str) -> usize {
    let mut n = text.len().min(field.len());
    while !text.is_char_boundary(n) {
        n -= 1;
    }
    field.fill(0);
    field[..n].copy_from_slice(&text.as_bytes()[..n]);
    n
}

/// Agent type codes (`FrameAgent::agent_type`).
pub mod agent_type {
    pub const VEHICLE: u8 = 0;
    pub const PEDESTRIAN: u8 = 1;
    pub const CYCLIST: u8 = 2;
    pub const OTHER: u8 = 3;
    pub const MAX: u8 = OTHER;
}

/// Static-object kind codes (`FrameStatic::kind`).
pub mod static_kind {
    pub const BARRIER: u8 = 0;
    pub const PARKED_VEHICLE: u8 = 1;
    pub const OTHER: u8 = 2;
    pub const MAX: u8 = OTHER;
}

/// Lane kind codes (`FrameLane::kind`).
pub mod lane_kind {
    pub const VEHICLE: u8 = 0;
    pub const BIKE: u8 = 1;
    pub const BUS: u8 = 2;
    pub const MAX: u8 = BUS;
}

/// Traffic-light codes (`FrameLane::traffic_light`).
pub mod traffic_light {
    pub const UNKNOWN: u8 = 0;
    pub const GREEN: u8 = 1;
    pub const YELLOW: u8 = 2;
    pub const RED: u8 = 3;
    pub const MAX: u8 = RED;
}

/// Tri-state for map facts a source may not give (`FrameLane::is_intersection`).
pub mod tristate {
    pub const NO: u8 = 0;
    pub const YES: u8 = 1;
    pub const UNKNOWN: u8 = 2;
}

/// A kinematic state in the map frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct MapState {
    /// m, map frame
    pub x: f64,
    /// m, map frame
    pub y: f64,
    /// rad, map frame, wrapped to (-pi, pi]
    pub heading: f64,
    /// m/s, map frame
    pub vx: f64,
    /// m/s, map frame
    pub vy: f64,
}

/// The ego's state and history. The pose is the ego's reference point: the pose the feed
/// reports (scenario files: the box centre, like every track).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct FrameEgo {
    /// History, t = 0 oldest, t = T_H - 1 the current step.
    pub history: [MapState; T_H],
    pub history_valid: [u8; T_H],
    pub _pad: [u8; 4],
    /// m/s^2, ego frame
    pub ax_mps2: f64,
    /// m/s^2, ego frame
    pub ay_mps2: f64,
    /// rad/s
    pub yaw_rate_radps: f64,
    /// rad, front wheel
    pub steering_rad: f64,
    /// m
    pub length_m: f64,
    /// m
    pub width_m: f64,
}

/// One tracked agent with its history in the map frame (box centre).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct FrameAgent {
    /// The feed's track id (stable over frames).
    pub track_id: u64,
    pub history: [MapState; T_H],
    pub history_valid: [u8; T_H],
    /// [`agent_type`]
    pub agent_type: u8,
    /// 1 where the source had no box size and length/width are per-type defaults
    pub size_is_default: u8,
    pub _pad: [u8; 2],
    pub length_m: f32,
    pub width_m: f32,
}

/// A static object (cone, barrier, parked vehicle) in the map frame (box centre).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct FrameStatic {
    pub track_id: u64,
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub length_m: f32,
    pub width_m: f32,
    /// [`static_kind`]
    pub kind: u8,
    pub _pad: [u8; 7],
}

/// A polyline of up to `N` points in the map frame (f32 is enough: 1 mm at 16 km).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct Polyline<const N: usize> {
    pub count: u32,
    pub _pad: u32,
    pub points: [[f32; 2]; N],
}

/// A lane segment with its boundaries and attributes.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct FrameLane {
    /// The map's lane id.
    pub lane_id: u64,
    pub centerline: Polyline<LANE_POINTS>,
    /// count 0 where the source has no boundary
    pub left_boundary: Polyline<LANE_POINTS>,
    pub right_boundary: Polyline<LANE_POINTS>,
    /// m/s; meaningful only where `has_speed_limit` is 1
    pub speed_limit_mps: f32,
    pub has_speed_limit: u8,
    /// [`lane_kind`]
    pub kind: u8,
    /// [`tristate`]
    pub is_intersection: u8,
    /// 1 where the lane is on the ego's route
    pub on_route: u8,
    /// [`traffic_light`]
    pub traffic_light: u8,
    /// The lane's place in the ego's route, counted from 1 in driving order: where the route goes
    /// on in the lane beside (a lane change), the next lane's index is one more. 0 where the lane
    /// is not on the route or the feed does not know the order (then only `on_route` is set);
    /// 255 for the 255th lane of the route and beyond.
    pub route_index: u8,
    pub _pad: [u8; 6],
}

/// What perception and localisation know at one step, in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("emoe::PerceptionFrame")]
pub struct PerceptionFrame {
    pub header: Header,
    pub ego: FrameEgo,
    pub agent_count: u32,
    pub static_count: u32,
    pub lane_count: u32,
    pub crosswalk_count: u32,
    pub road_edge_count: u32,
    pub _pad: u32,
    pub agents: [FrameAgent; FRAME_AGENTS],
    pub statics: [FrameStatic; FRAME_STATICS],
    pub lanes: [FrameLane; FRAME_LANES],
    pub crosswalks: [Polyline<CROSSWALK_POINTS>; FRAME_CROSSWALKS],
    /// Drivable-area borders, long edges split into chunks of `ROAD_EDGE_POINTS`.
    pub road_edges: [Polyline<ROAD_EDGE_POINTS>; FRAME_ROAD_EDGES],
}

/// Exactly what the model takes, in the ego frame, padded to capacity with masks. The channel
/// tables in [`crate::channels`] say what each last-axis index means.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("emoe::FeatureTensors")]
pub struct FeatureTensors {
    pub header: Header,
    /// The ego pose in the map frame (x m, y m, heading rad): `map_from_ego`.
    pub map_from_ego: [f64; 3],
    pub agent_count: u32,
    pub static_count: u32,
    pub map_count: u32,
    pub _pad: u32,
    /// Track ids of the agents in `agents`, nearest first (0 in padding).
    pub agent_track_ids: [u64; N_A],
    pub ego_state: [f32; EGO_CH],
    pub agents: [[[f32; AGENT_CH]; T_H]; N_A],
    pub agents_mask: [[u8; T_H]; N_A],
    pub static_objects: [[f32; STATIC_CH]; N_S],
    pub static_mask: [u8; N_S],
    pub map_points: [[[f32; MAP_POINT_CH]; L_P]; N_M],
    pub map_points_mask: [[u8; L_P]; N_M],
    pub map_attrs: [[f32; MAP_ATTR_CH]; N_M],
    pub map_mask: [u8; N_M],
    /// The route's reference line from `REF_ORIGIN_INDEX * REF_SPACING_M` behind the ego's
    /// projection onto it, channels [`crate::channels::REF_POINT_CHANNELS`]. Every point is
    /// geometry the model may decode along; where the lanes end it continues straight.
    pub reference_line: [[f32; REF_CH]; N_R],
    /// 1 where the reference point lies on a lane of the frame, 0 where the line was continued
    /// straight (behind the ego, past the last lane, or no lane near the ego at all).
    pub reference_mask: [u8; N_R],
}

impl FeatureTensors {
    /// Writes the reference line of a frame with no lane near the ego: straight ahead along the
    /// ego's heading (the x axis), `reference_mask` all 0.
    pub fn set_straight_reference(&mut self) {
        for (r, point) in self.reference_line.iter_mut().enumerate() {
            let x = (r as f64 - REF_ORIGIN_INDEX as f64) * REF_SPACING_M;
            *point = [x as f32, 0.0, 1.0, 0.0];
        }
        self.reference_mask = [0; N_R];
    }
}

/// The network's output for one frame: all K_A candidates in the ego frame.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("emoe::PlanCandidates")]
pub struct PlanCandidates {
    pub header: Header,
    /// Copied from the FeatureTensors: the ego pose the candidates are relative to.
    pub map_from_ego: [f64; 3],
    /// Number of valid candidates (K_A for a model output, 0 where inference failed).
    pub candidate_count: u32,
    /// Router's argmax, index into [`crate::channels::SCENE_NAMES`].
    pub routed_scene: u32,
    /// [k][t][c] with c in [`crate::channels::TRAJ_CHANNELS`], ego frame.
    pub trajectories: [[[f32; TRAJ_CH]; T_F]; K_A],
    /// Softmax over candidates.
    pub probabilities: [f32; K_A],
    /// Softmax over scene types.
    pub scene_probabilities: [f32; N_SCENE],
    /// Inference wall time of the ONNX Runtime call, microseconds.
    pub inference_us: u32,
    /// [a][t][c] with c = x, y, heading (ego frame), agent order as in FeatureTensors.
    pub predictions: [[[f32; PRED_CH - 1]; T_F]; N_A],
    pub prediction_mask: [u8; N_A],
    pub agent_track_ids: [u64; N_A],
}

/// SafeTrajectory status (`SafeTrajectory::status`).
pub mod plan_status {
    /// A model candidate that passed every check.
    pub const CANDIDATE: u8 = 0;
    /// The last safe plan, shifted in time.
    pub const LAST_VALID: u8 = 1;
    /// A comfortable stop.
    pub const STOP: u8 = 2;
    /// An emergency stop (imminent collision).
    pub const EMERGENCY_STOP: u8 = 3;
    pub const MAX: u8 = EMERGENCY_STOP;

    /// Every status with its name: the one table the run files, the reports and (through
    /// `contract.json`) the Python side read.
    pub const NAMES: [(u8, &str); 4] = [
        (CANDIDATE, "candidate"),
        (LAST_VALID, "last_valid"),
        (STOP, "stop"),
        (EMERGENCY_STOP, "emergency_stop"),
    ];

    /// The name of one status (`"unknown"` for a code the table does not have).
    pub fn name(status: u8) -> &'static str {
        NAMES
            .iter()
            .find(|(s, _)| *s == status)
            .map_or("unknown", |(_, n)| n)
    }
}

/// Reason bits (`SafeTrajectory::reasons`): why the published plan is what it is.
pub mod reason {
    pub const NONE: u32 = 0;
    pub const NON_FINITE: u32 = 1 << 0;
    pub const KINEMATIC_LIMIT: u32 = 1 << 1;
    pub const NO_CANDIDATES: u32 = 1 << 2;
    pub const DEADLINE_MISSED: u32 = 1 << 3;
    pub const FRAME_MISMATCH: u32 = 1 << 4;
    pub const STALE_INPUT: u32 = 1 << 5;
    pub const INVALID_MESSAGE: u32 = 1 << 6;
    pub const COLLISION_RISK: u32 = 1 << 7;
    pub const OFF_ROAD: u32 = 1 << 8;
    pub const UPSTREAM_SILENT: u32 = 1 << 9;
    /// The plan drives against the lanes' direction (nuPlan's driving-direction check).
    pub const WRONG_WAY: u32 = 1 << 10;
    /// The inference stage did not run the model for this frame (header flag
    /// [`super::flags::INFERENCE_SKIPPED`]).
    pub const INFERENCE_SKIPPED: u32 = 1 << 11;

    /// Every reason bit with its name: the one table the run files, the learned planner's
    /// counters, the reports and (through `contract.json`) the Python side read.
    pub const NAMES: [(u32, &str); 12] = [
        (NON_FINITE, "non_finite"),
        (KINEMATIC_LIMIT, "kinematic_limit"),
        (NO_CANDIDATES, "no_candidates"),
        (DEADLINE_MISSED, "deadline_missed"),
        (FRAME_MISMATCH, "frame_mismatch"),
        (STALE_INPUT, "stale_input"),
        (INVALID_MESSAGE, "invalid_message"),
        (COLLISION_RISK, "collision_risk"),
        (OFF_ROAD, "off_road"),
        (UPSTREAM_SILENT, "upstream_silent"),
        (WRONG_WAY, "wrong_way"),
        (INFERENCE_SKIPPED, "inference_skipped"),
    ];

    /// The name of one reason bit (`"unknown"` for a bit the table does not have).
    pub fn name(bit: u32) -> &'static str {
        NAMES
            .iter()
            .find(|(b, _)| *b == bit)
            .map_or("unknown", |(_, n)| n)
    }
}

/// The plan the controller drives, in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("emoe::SafeTrajectory")]
pub struct SafeTrajectory {
    pub header: Header,
    /// [t][c] with c in [`crate::channels::TRAJ_CHANNELS`], map frame, t = 1..T_F at 0.1 s
    /// after `header.scenario_time_us`.
    pub points: [[f64; TRAJ_CH]; T_F],
    /// [`plan_status`]
    pub status: u8,
    pub _pad: [u8; 3],
    /// Index of the chosen candidate; -1 for a fallback.
    pub candidate_index: i32,
    /// Bit set of [`reason`].
    pub reasons: u32,
    /// Learned probability of the chosen candidate (0 for a fallback).
    pub probability: f32,
}

/// Zeroes a value in place. All the message types are plain data for which all-zero bytes are a
/// valid (empty) value, so a loaned uninitialised sample can be cleared without a stack copy.
///
/// # Safety
/// Implement only for `repr(C)` types made of integers, floats and arrays of them (no
/// references, no enums with invalid bit patterns, no padding-sensitive invariants): the
/// default methods write zero bytes and treat them as a valid value.
pub unsafe trait Zeroable: Sized {
    /// Writes zeroes over `*slot` and returns it as initialised.
    fn zeroed_in_place(slot: &mut core::mem::MaybeUninit<Self>) -> &mut Self {
        // SAFETY: implemented only for repr(C) types made of integers, floats and arrays of them,
        // for which the all-zero bit pattern is a valid value.
        unsafe {
            core::ptr::write_bytes(slot.as_mut_ptr(), 0, 1);
            slot.assume_init_mut()
        }
    }

    /// A zeroed value on the heap, never on the stack.
    fn boxed_zeroed() -> Box<Self> {
        // SAFETY: as above: all-zero bytes are a valid value of Self.
        unsafe { Box::<Self>::new_zeroed().assume_init() }
    }
}

// SAFETY: repr(C), integers, floats and arrays of them only.
unsafe impl Zeroable for PerceptionFrame {}
// SAFETY: repr(C), integers, floats and arrays of them only.
unsafe impl Zeroable for FeatureTensors {}
// SAFETY: repr(C), integers, floats and arrays of them only.
unsafe impl Zeroable for PlanCandidates {}
// SAFETY: repr(C), integers, floats and arrays of them only.
unsafe impl Zeroable for SafeTrajectory {}

/// Zeroes a message in place; see [`Zeroable`].
pub fn zeroed_in_place<T: Zeroable>(slot: &mut core::mem::MaybeUninit<T>) -> &mut T {
    T::zeroed_in_place(slot)
}

// Compile-time layout checks: a change here is a contract change (and changes the hash).
const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<StageStamp>() == 16);
    assert!(size_of::<Header>() == 8 * 3 + 16 * N_STAGES + 8 + 8 + MODEL_VERSION_LEN);
    assert!(align_of::<Header>() == 8);
    assert!(size_of::<MapState>() == 40);
    assert!(size_of::<FrameAgent>().is_multiple_of(8));
    assert!(size_of::<FrameLane>().is_multiple_of(8));
    assert!(align_of::<PerceptionFrame>() == 8);
    assert!(align_of::<FeatureTensors>() == 8);
    assert!(align_of::<PlanCandidates>() == 8);
    assert!(align_of::<SafeTrajectory>() == 8);
    // the model tensors are dense: no padding between rows, so ONNX Runtime can read them in place
    assert!(size_of::<[[[f32; AGENT_CH]; T_H]; N_A]>() == 4 * AGENT_CH * T_H * N_A);
    assert!(size_of::<[[[f32; MAP_POINT_CH]; L_P]; N_M]>() == 4 * MAP_POINT_CH * L_P * N_M);
    assert!(size_of::<PerceptionFrame>() < 4 * 1024 * 1024);
};
