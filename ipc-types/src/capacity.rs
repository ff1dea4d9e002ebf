//! Capacities: the fixed sizes of every tensor and message (see `../shared/DESIGN.md`).

/// History frames per agent at 0.1 s, the current one included.
pub const T_H: usize = 20;
/// Future steps at 0.1 s (8 s).
pub const T_F: usize = 80;
/// Agents kept in the model's input, nearest first.
pub const N_A: usize = 48;
/// Static objects kept in the model's input, nearest first.
pub const N_S: usize = 16;
/// Map polylines in the model's input (lane segments, crosswalks), route lanes first.
pub const N_M: usize = 96;
/// Points per polyline, resampled by arc length.
pub const L_P: usize = 20;
/// Points of the route reference line in the model's input, `REF_SPACING_M` apart by arc length.
pub const N_R: usize = 100;
/// Arc-length spacing of the reference line's points, metres.
pub const REF_SPACING_M: f64 = 2.0;
/// Index of the reference line's point at the ego's projection onto it: the line starts
/// `REF_ORIGIN_INDEX * REF_SPACING_M` metres behind the ego.
pub const REF_ORIGIN_INDEX: usize = 5;
/// Anchors / trajectory modes.
pub const K_A: usize = 24;
/// Scene types, in the paper's order (see [`crate::channels::SCENE_NAMES`]).
pub const N_SCENE: usize = 7;
/// Stages of the chain.
pub const N_STAGES: usize = 4;
/// Step length of history, future and the feed, seconds.
pub const DT_S: f64 = 0.1;

/// Agents a PerceptionFrame can carry (the tensorizer keeps the nearest N_A).
pub const FRAME_AGENTS: usize = 128;
/// Static objects a PerceptionFrame can carry.
pub const FRAME_STATICS: usize = 64;
/// Lanes a PerceptionFrame can carry.
pub const FRAME_LANES: usize = 256;
/// Points per lane centreline or boundary in a PerceptionFrame (longer ones are resampled).
pub const LANE_POINTS: usize = 64;
/// Crosswalk polygons a PerceptionFrame can carry.
pub const FRAME_CROSSWALKS: usize = 32;
/// Points per crosswalk polygon.
pub const CROSSWALK_POINTS: usize = 16;
/// Road-edge chunks a PerceptionFrame can carry.
pub const FRAME_ROAD_EDGES: usize = 64;
/// Points per road-edge chunk.
pub const ROAD_EDGE_POINTS: usize = 64;
