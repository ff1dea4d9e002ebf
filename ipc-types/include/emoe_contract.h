/* emoe_contract.h: the EMoE pipeline's shared-memory contract for C and C++.
 * GENERATED from ipc-types by `cargo run -p ipc-types --bin gen-contract`; do not edit
 * (a test fails when it drifts from the Rust types). The structs are the #[repr(C)]
 * messages of x86-64 / aarch64 Linux; every size, alignment and offset is checked below.
 * Check EMOE_CONTRACT_HASH against a message's contract_hash before reading it. */
#ifndef EMOE_CONTRACT_H
#define EMOE_CONTRACT_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
#define EMOE_STATIC_ASSERT(c, m) static_assert(c, m)
#define EMOE_ALIGNOF(t) alignof(t)
extern "C" {
#else
#define EMOE_STATIC_ASSERT(c, m) _Static_assert(c, m)
#define EMOE_ALIGNOF(t) _Alignof(t)
#endif

#define EMOE_CONTRACT_VERSION 1u
#define EMOE_CONTRACT_HASH UINT64_C(0x487e23ee9da22698)
#define EMOE_CONTRACT_HASH_HEX "487e23ee9da22698"
#define EMOE_DT_S 0.1

/* capacities */
#define EMOE_CROSSWALK_POINTS 16u
#define EMOE_FRAME_AGENTS 128u
#define EMOE_FRAME_CROSSWALKS 32u
#define EMOE_FRAME_LANES 256u
#define EMOE_FRAME_ROAD_EDGES 64u
#define EMOE_FRAME_STATICS 64u
#define EMOE_K_A 24u
#define EMOE_LANE_POINTS 64u
#define EMOE_L_P 20u
#define EMOE_N_A 48u
#define EMOE_N_M 96u
#define EMOE_N_R 100u
#define EMOE_N_S 16u
#define EMOE_N_SCENE 7u
#define EMOE_OBJECT_LIST_CAP 192u
#define EMOE_ROAD_EDGE_POINTS 64u
#define EMOE_T_F 80u
#define EMOE_T_H 20u

/* channel indices of the last axis of each tensor, and the channel counts */
#define EMOE_AGENT_CH_X 0u /* box centre x, m */
#define EMOE_AGENT_CH_Y 1u /* box centre y, m */
#define EMOE_AGENT_CH_COS_H 2u /* cosine of heading, - */
#define EMOE_AGENT_CH_SIN_H 3u /* sine of heading, - */
#define EMOE_AGENT_CH_VX 4u /* velocity x, m/s */
#define EMOE_AGENT_CH_VY 5u /* velocity y, m/s */
#define EMOE_AGENT_CH_LENGTH 6u /* box length, m */
#define EMOE_AGENT_CH_WIDTH 7u /* box width, m */
#define EMOE_AGENT_CH_IS_VEHICLE 8u /* one-hot type: vehicle (and other), - */
#define EMOE_AGENT_CH_IS_PEDESTRIAN 9u /* one-hot type: pedestrian, - */
#define EMOE_AGENT_CH_IS_CYCLIST 10u /* one-hot type: cyclist, - */
#define EMOE_AGENT_CHANNELS 11u
#define EMOE_EGO_CH_VX 0u /* longitudinal velocity, m/s */
#define EMOE_EGO_CH_VY 1u /* lateral velocity, m/s */
#define EMOE_EGO_CH_AX 2u /* longitudinal acceleration, m/s^2 */
#define EMOE_EGO_CH_AY 3u /* lateral acceleration, m/s^2 */
#define EMOE_EGO_CH_YAW_RATE 4u /* yaw rate, rad/s */
#define EMOE_EGO_CH_STEERING 5u /* front-wheel steering angle, rad */
#define EMOE_EGO_CH_LENGTH 6u /* box length, m */
#define EMOE_EGO_CH_WIDTH 7u /* box width, m */
#define EMOE_EGO_CHANNELS 8u
#define EMOE_MAP_ATTR_CH_IS_VEHICLE_LANE 0u /* one-hot kind: vehicle lane, - */
#define EMOE_MAP_ATTR_CH_IS_BIKE_LANE 1u /* one-hot kind: bike lane, - */
#define EMOE_MAP_ATTR_CH_IS_BUS_LANE 2u /* one-hot kind: bus lane, - */
#define EMOE_MAP_ATTR_CH_IS_CROSSWALK 3u /* one-hot kind: crosswalk, - */
#define EMOE_MAP_ATTR_CH_ON_ROUTE 4u /* lane is on the route, - */
#define EMOE_MAP_ATTR_CH_SPEED_LIMIT 5u /* speed limit, 0 where unknown, m/s */
#define EMOE_MAP_ATTR_CH_HAS_SPEED_LIMIT 6u /* speed limit known, - */
#define EMOE_MAP_ATTR_CH_IS_INTERSECTION 7u /* lane is inside a junction, - */
#define EMOE_MAP_ATTR_CH_TL_UNKNOWN 8u /* traffic light unknown or none, - */
#define EMOE_MAP_ATTR_CH_TL_GREEN 9u /* traffic light green, - */
#define EMOE_MAP_ATTR_CH_TL_YELLOW 10u /* traffic light yellow, - */
#define EMOE_MAP_ATTR_CH_TL_RED 11u /* traffic light red, - */
#define EMOE_MAP_ATTR_CHANNELS 12u
#define EMOE_MAP_POINT_CH_X 0u /* point x, m */
#define EMOE_MAP_POINT_CH_Y 1u /* point y, m */
#define EMOE_MAP_POINT_CH_COS_D 2u /* cosine of the polyline direction at the point, - */
#define EMOE_MAP_POINT_CH_SIN_D 3u /* sine of the polyline direction at the point, - */
#define EMOE_MAP_POINT_CH_LEFT_DX 4u /* offset to the left boundary, x (0 where unknown), m */
#define EMOE_MAP_POINT_CH_LEFT_DY 5u /* offset to the left boundary, y (0 where unknown), m */
#define EMOE_MAP_POINT_CH_RIGHT_DX 6u /* offset to the right boundary, x (0 where unknown), m */
#define EMOE_MAP_POINT_CH_RIGHT_DY 7u /* offset to the right boundary, y (0 where unknown), m */
#define EMOE_MAP_POINT_CHANNELS 8u
#define EMOE_MODEL_TRAJ_CH_X 0u /* reference point x, m */
#define EMOE_MODEL_TRAJ_CH_Y 1u /* reference point y, m */
#define EMOE_MODEL_TRAJ_CH_COS_H 2u /* cosine of heading, - */
#define EMOE_MODEL_TRAJ_CH_SIN_H 3u /* sine of heading, - */
#define EMOE_MODEL_TRAJ_CH_V 4u /* speed along the heading, m/s */
#define EMOE_MODEL_TRAJ_CHANNELS 5u
#define EMOE_PREDICTION_CH_X 0u /* box centre x, m */
#define EMOE_PREDICTION_CH_Y 1u /* box centre y, m */
#define EMOE_PREDICTION_CH_COS_H 2u /* cosine of heading, - */
#define EMOE_PREDICTION_CH_SIN_H 3u /* sine of heading, - */
#define EMOE_PREDICTION_CHANNELS 4u
#define EMOE_REFERENCE_CH_X 0u /* point x, m */
#define EMOE_REFERENCE_CH_Y 1u /* point y, m */
#define EMOE_REFERENCE_CH_COS_D 2u /* cosine of the line's direction at the point, - */
#define EMOE_REFERENCE_CH_SIN_D 3u /* sine of the line's direction at the point, - */
#define EMOE_REFERENCE_CHANNELS 4u
#define EMOE_STATIC_CH_X 0u /* box centre x, m */
#define EMOE_STATIC_CH_Y 1u /* box centre y, m */
#define EMOE_STATIC_CH_COS_H 2u /* cosine of heading, - */
#define EMOE_STATIC_CH_SIN_H 3u /* sine of heading, - */
#define EMOE_STATIC_CH_LENGTH 4u /* box length, m */
#define EMOE_STATIC_CH_WIDTH 5u /* box width, m */
#define EMOE_STATIC_CH_IS_BARRIER 6u /* one-hot: cone, barrier, bollard, sign, - */
#define EMOE_STATIC_CH_IS_PARKED_VEHICLE 7u /* one-hot: parked vehicle, - */
#define EMOE_STATIC_CH_IS_OTHER 8u /* one-hot: other static object, - */
#define EMOE_STATIC_CHANNELS 9u
#define EMOE_TRAJ_CH_X 0u /* reference point x, m */
#define EMOE_TRAJ_CH_Y 1u /* reference point y, m */
#define EMOE_TRAJ_CH_HEADING 2u /* heading, wrapped to (-pi, pi], rad */
#define EMOE_TRAJ_CH_V 3u /* speed along the heading, m/s */
#define EMOE_TRAJ_CHANNELS 4u

/* scene types (PlanCandidates.routed_scene) */
#define EMOE_SCENE_LEFT_TURN_JUNCTION 0u
#define EMOE_SCENE_STRAIGHT_JUNCTION 1u
#define EMOE_SCENE_RIGHT_TURN_JUNCTION 2u
#define EMOE_SCENE_STRAIGHT 3u
#define EMOE_SCENE_ROUNDABOUT 4u
#define EMOE_SCENE_U_TURN 5u
#define EMOE_SCENE_OTHER 6u

/* services (the default names; config/planner.toml [services] may rename them) */
#define EMOE_SERVICE_PERCEPTION_FRAME "emoe/perception_frame"
#define EMOE_SERVICE_FEATURE_TENSORS "emoe/feature_tensors"
#define EMOE_SERVICE_PLAN_CANDIDATES "emoe/plan_candidates"
#define EMOE_SERVICE_SAFE_TRAJECTORY "emoe/safe_trajectory"
#define EMOE_SERVICE_INFERENCE_CONTROL "emoe/inference_control"
#define EMOE_SERVICE_EGO_STATUS "emoe/ego_status"
#define EMOE_SERVICE_OBJECT_LIST "emoe/object_list"

/* iceoryx2 payload type names of the messages */
#define EMOE_TYPE_NAME_CONTROLREQUEST "emoe::ControlRequest"
#define EMOE_TYPE_NAME_CONTROLRESPONSE "emoe::ControlResponse"
#define EMOE_TYPE_NAME_EGOSTATUS "emoe::EgoStatus"
#define EMOE_TYPE_NAME_FEATURETENSORS "emoe::FeatureTensors"
#define EMOE_TYPE_NAME_OBJECTLIST "emoe::ObjectList"
#define EMOE_TYPE_NAME_PERCEPTIONFRAME "emoe::PerceptionFrame"
#define EMOE_TYPE_NAME_PLANCANDIDATES "emoe::PlanCandidates"
#define EMOE_TYPE_NAME_SAFETRAJECTORY "emoe::SafeTrajectory"

/* Header.flags bits */
#define EMOE_FLAG_TRUNCATED 0x1u
#define EMOE_FLAG_PROVIDER_CPU 0x2u
#define EMOE_FLAG_PROVIDER_CUDA 0x4u
#define EMOE_FLAG_FALLBACK 0x8u
#define EMOE_FLAG_DEADLINE_MISSED 0x10u
#define EMOE_FLAG_ROUTE_DERIVED 0x20u
#define EMOE_FLAG_INFERENCE_SKIPPED 0x40u
#define EMOE_FLAG_STALE_INPUT 0x80u

/* SafeTrajectory.status */
#define EMOE_PLAN_STATUS_CANDIDATE 0u
#define EMOE_PLAN_STATUS_LAST_VALID 1u
#define EMOE_PLAN_STATUS_STOP 2u
#define EMOE_PLAN_STATUS_EMERGENCY_STOP 3u

/* SafeTrajectory.reasons bits */
#define EMOE_REASON_NON_FINITE 0x1u
#define EMOE_REASON_KINEMATIC_LIMIT 0x2u
#define EMOE_REASON_NO_CANDIDATES 0x4u
#define EMOE_REASON_DEADLINE_MISSED 0x8u
#define EMOE_REASON_FRAME_MISMATCH 0x10u
#define EMOE_REASON_STALE_INPUT 0x20u
#define EMOE_REASON_INVALID_MESSAGE 0x40u
#define EMOE_REASON_COLLISION_RISK 0x80u
#define EMOE_REASON_OFF_ROAD 0x100u
#define EMOE_REASON_UPSTREAM_SILENT 0x200u
#define EMOE_REASON_WRONG_WAY 0x400u
#define EMOE_REASON_INFERENCE_SKIPPED 0x800u

/* Header.stamps index of each stage */
#define EMOE_STAGE_PERCEPTION_ADAPTER 0u
#define EMOE_STAGE_TENSORIZER 1u
#define EMOE_STAGE_INFERENCE 2u
#define EMOE_STAGE_SAFETY 3u

/* object types (FrameAgent.agent_type, TrackedObject.object_type) */
#define EMOE_OBJECT_TYPE_VEHICLE 0u
#define EMOE_OBJECT_TYPE_PEDESTRIAN 1u
#define EMOE_OBJECT_TYPE_CYCLIST 2u
#define EMOE_OBJECT_TYPE_OTHER 3u
#define EMOE_OBJECT_TYPE_STATIC 4u

/* the inference control service */
#define EMOE_CONTROL_PATH_CAP 1024u
#define EMOE_CONTROL_MESSAGE_CAP 256u

/* ControlRequest.kind */
#define EMOE_CONTROL_KIND_STATUS 1u
#define EMOE_CONTROL_KIND_LOAD_MODEL 2u

/* ControlResponse.status */
#define EMOE_CONTROL_STATUS_OK 0u
#define EMOE_CONTROL_STATUS_REFUSED 1u
#define EMOE_CONTROL_STATUS_BAD_REQUEST 2u

/* ControlResponse.error */
#define EMOE_CONTROL_ERROR_NONE 0u
#define EMOE_CONTROL_ERROR_UNKNOWN_KIND 1u
#define EMOE_CONTROL_ERROR_CONTRACT_HASH 2u
#define EMOE_CONTROL_ERROR_EMPTY_PATH 3u
#define EMOE_CONTROL_ERROR_PATH_TOO_LONG 4u
#define EMOE_CONTROL_ERROR_PATH_NOT_UTF8 5u
#define EMOE_CONTROL_ERROR_PATH_HAS_NUL 6u
#define EMOE_CONTROL_ERROR_TRAILING_BYTES 7u
#define EMOE_CONTROL_ERROR_NOT_FOUND 8u
#define EMOE_CONTROL_ERROR_BUSY 9u
#define EMOE_CONTROL_ERROR_MODEL_RUNTIME 32u
#define EMOE_CONTROL_ERROR_MODEL_NOT_A_FILE 33u
#define EMOE_CONTROL_ERROR_MODEL_READ 34u
#define EMOE_CONTROL_ERROR_MODEL_NOT_ONNX 35u
#define EMOE_CONTROL_ERROR_MODEL_TRUNCATED 36u
#define EMOE_CONTROL_ERROR_MODEL_UNSUPPORTED_FORMAT 37u
#define EMOE_CONTROL_ERROR_MODEL_MISSING_METADATA 38u
#define EMOE_CONTROL_ERROR_MODEL_CONTRACT_HASH 39u
#define EMOE_CONTROL_ERROR_MODEL_BAD_VERSION 40u
#define EMOE_CONTROL_ERROR_MODEL_WRONG_IO 41u
#define EMOE_CONTROL_ERROR_MODEL_NON_FINITE_OUTPUT 42u
#define EMOE_CONTROL_ERROR_MODEL_ORT 43u

/* the structs, dependencies first */

typedef struct EmoeStageStamp {
    uint64_t received_ns;
    uint64_t published_ns;
} EmoeStageStamp;

typedef struct EmoeHeader {
    uint64_t frame_id;
    int64_t scenario_time_us;
    uint64_t deadline_ns;
    EmoeStageStamp stamps[4];
    uint64_t contract_hash;
    uint32_t flags;
    uint32_t _pad;
    uint8_t model_version[48];
} EmoeHeader;

typedef struct EmoeMapState {
    double x;
    double y;
    double heading;
    double vx;
    double vy;
} EmoeMapState;

typedef struct EmoeFrameEgo {
    EmoeMapState history[20];
    uint8_t history_valid[20];
    uint8_t _pad[4];
    double ax_mps2;
    double ay_mps2;
    double yaw_rate_radps;
    double steering_rad;
    double length_m;
    double width_m;
} EmoeFrameEgo;

typedef struct EmoeFrameAgent {
    uint64_t track_id;
    EmoeMapState history[20];
    uint8_t history_valid[20];
    uint8_t agent_type;
    uint8_t size_is_default;
    uint8_t _pad[2];
    float length_m;
    float width_m;
} EmoeFrameAgent;

typedef struct EmoeFrameStatic {
    uint64_t track_id;
    double x;
    double y;
    double heading;
    float length_m;
    float width_m;
    uint8_t kind;
    uint8_t _pad[7];
} EmoeFrameStatic;

typedef struct EmoePolyline64 {
    uint32_t count;
    uint32_t _pad;
    float points[64][2];
} EmoePolyline64;

typedef struct EmoePolyline16 {
    uint32_t count;
    uint32_t _pad;
    float points[16][2];
} EmoePolyline16;

typedef struct EmoeFrameLane {
    uint64_t lane_id;
    EmoePolyline64 centerline;
    EmoePolyline64 left_boundary;
    EmoePolyline64 right_boundary;
    float speed_limit_mps;
    uint8_t has_speed_limit;
    uint8_t kind;
    uint8_t is_intersection;
    uint8_t on_route;
    uint8_t traffic_light;
    uint8_t route_index;
    uint8_t _pad[6];
} EmoeFrameLane;

typedef struct EmoePerceptionFrame {
    EmoeHeader header;
    EmoeFrameEgo ego;
    uint32_t agent_count;
    uint32_t static_count;
    uint32_t lane_count;
    uint32_t crosswalk_count;
    uint32_t road_edge_count;
    uint32_t _pad;
    EmoeFrameAgent agents[128];
    EmoeFrameStatic statics[64];
    EmoeFrameLane lanes[256];
    EmoePolyline16 crosswalks[32];
    EmoePolyline64 road_edges[64];
} EmoePerceptionFrame;

typedef struct EmoeFeatureTensors {
    EmoeHeader header;
    double map_from_ego[3];
    uint32_t agent_count;
    uint32_t static_count;
    uint32_t map_count;
    uint32_t _pad;
    uint64_t agent_track_ids[48];
    float ego_state[8];
    float agents[48][20][11];
    uint8_t agents_mask[48][20];
    float static_objects[16][9];
    uint8_t static_mask[16];
    float map_points[96][20][8];
    uint8_t map_points_mask[96][20];
    float map_attrs[96][12];
    uint8_t map_mask[96];
    float reference_line[100][4];
    uint8_t reference_mask[100];
} EmoeFeatureTensors;

typedef struct EmoePlanCandidates {
    EmoeHeader header;
    double map_from_ego[3];
    uint32_t candidate_count;
    uint32_t routed_scene;
    float trajectories[24][80][4];
    float probabilities[24];
    float scene_probabilities[7];
    uint32_t inference_us;
    float predictions[48][80][3];
    uint8_t prediction_mask[48];
    uint64_t agent_track_ids[48];
} EmoePlanCandidates;

typedef struct EmoeSafeTrajectory {
    EmoeHeader header;
    double points[80][4];
    uint8_t status;
    uint8_t _pad[3];
    int32_t candidate_index;
    uint32_t reasons;
    float probability;
} EmoeSafeTrajectory;

typedef struct EmoeControlRequest {
    uint64_t contract_hash;
    uint32_t kind;
    uint32_t path_len;
    uint8_t path[1024];
} EmoeControlRequest;

typedef struct EmoeControlResponse {
    uint64_t contract_hash;
    uint32_t kind;
    uint32_t status;
    uint32_t error;
    uint32_t provider_flags;
    uint64_t last_frame_id;
    uint64_t frames;
    uint64_t swaps;
    uint64_t refusals;
    uint64_t bad_requests;
    uint8_t model_version[48];
    uint32_t message_len;
    uint32_t _pad;
    uint8_t message[256];
} EmoeControlResponse;

typedef struct EmoeEgoStatus {
    uint64_t contract_hash;
    uint64_t sequence;
    int64_t timestamp_us;
    double x_m;
    double y_m;
    double heading_rad;
    double vx_mps;
    double vy_mps;
    double ax_mps2;
    double ay_mps2;
    double yaw_rate_radps;
    double steering_rad;
    double length_m;
    double width_m;
} EmoeEgoStatus;

typedef struct EmoeTrackedObject {
    uint64_t track_id;
    double x_m;
    double y_m;
    double heading_rad;
    double vx_mps;
    double vy_mps;
    float length_m;
    float width_m;
    uint8_t object_type;
    uint8_t size_is_default;
    uint8_t _pad[6];
} EmoeTrackedObject;

typedef struct EmoeObjectList {
    uint64_t contract_hash;
    uint64_t sequence;
    int64_t timestamp_us;
    uint32_t count;
    uint8_t over_capacity;
    uint8_t _pad[3];
    EmoeTrackedObject objects[192];
} EmoeObjectList;

/* the layout checks: a compiler that lays these out otherwise stops here */
EMOE_STATIC_ASSERT(offsetof(EmoeStageStamp, received_ns) == 0, "EmoeStageStamp.received_ns offset");
EMOE_STATIC_ASSERT(offsetof(EmoeStageStamp, published_ns) == 8, "EmoeStageStamp.published_ns offset");
EMOE_STATIC_ASSERT(sizeof(EmoeStageStamp) == 16, "EmoeStageStamp size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeStageStamp) == 8, "EmoeStageStamp alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeHeader, frame_id) == 0, "EmoeHeader.frame_id offset");
EMOE_STATIC_ASSERT(offsetof(EmoeHeader, scenario_time_us) == 8, "EmoeHeader.scenario_time_us offset");
EMOE_STATIC_ASSERT(offsetof(EmoeHeader, deadline_ns) == 16, "EmoeHeader.deadline_ns offset");
EMOE_STATIC_ASSERT(offsetof(EmoeHeader, stamps) == 24, "EmoeHeader.stamps offset");
EMOE_STATIC_ASSERT(offsetof(EmoeHeader, contract_hash) == 88, "EmoeHeader.contract_hash offset");
EMOE_STATIC_ASSERT(offsetof(EmoeHeader, flags) == 96, "EmoeHeader.flags offset");
EMOE_STATIC_ASSERT(offsetof(EmoeHeader, _pad) == 100, "EmoeHeader._pad offset");
EMOE_STATIC_ASSERT(offsetof(EmoeHeader, model_version) == 104, "EmoeHeader.model_version offset");
EMOE_STATIC_ASSERT(sizeof(EmoeHeader) == 152, "EmoeHeader size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeHeader) == 8, "EmoeHeader alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeMapState, x) == 0, "EmoeMapState.x offset");
EMOE_STATIC_ASSERT(offsetof(EmoeMapState, y) == 8, "EmoeMapState.y offset");
EMOE_STATIC_ASSERT(offsetof(EmoeMapState, heading) == 16, "EmoeMapState.heading offset");
EMOE_STATIC_ASSERT(offsetof(EmoeMapState, vx) == 24, "EmoeMapState.vx offset");
EMOE_STATIC_ASSERT(offsetof(EmoeMapState, vy) == 32, "EmoeMapState.vy offset");
EMOE_STATIC_ASSERT(sizeof(EmoeMapState) == 40, "EmoeMapState size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeMapState) == 8, "EmoeMapState alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameEgo, history) == 0, "EmoeFrameEgo.history offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameEgo, history_valid) == 800, "EmoeFrameEgo.history_valid offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameEgo, _pad) == 820, "EmoeFrameEgo._pad offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameEgo, ax_mps2) == 824, "EmoeFrameEgo.ax_mps2 offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameEgo, ay_mps2) == 832, "EmoeFrameEgo.ay_mps2 offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameEgo, yaw_rate_radps) == 840, "EmoeFrameEgo.yaw_rate_radps offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameEgo, steering_rad) == 848, "EmoeFrameEgo.steering_rad offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameEgo, length_m) == 856, "EmoeFrameEgo.length_m offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameEgo, width_m) == 864, "EmoeFrameEgo.width_m offset");
EMOE_STATIC_ASSERT(sizeof(EmoeFrameEgo) == 872, "EmoeFrameEgo size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeFrameEgo) == 8, "EmoeFrameEgo alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameAgent, track_id) == 0, "EmoeFrameAgent.track_id offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameAgent, history) == 8, "EmoeFrameAgent.history offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameAgent, history_valid) == 808, "EmoeFrameAgent.history_valid offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameAgent, agent_type) == 828, "EmoeFrameAgent.agent_type offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameAgent, size_is_default) == 829, "EmoeFrameAgent.size_is_default offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameAgent, _pad) == 830, "EmoeFrameAgent._pad offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameAgent, length_m) == 832, "EmoeFrameAgent.length_m offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameAgent, width_m) == 836, "EmoeFrameAgent.width_m offset");
EMOE_STATIC_ASSERT(sizeof(EmoeFrameAgent) == 840, "EmoeFrameAgent size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeFrameAgent) == 8, "EmoeFrameAgent alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameStatic, track_id) == 0, "EmoeFrameStatic.track_id offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameStatic, x) == 8, "EmoeFrameStatic.x offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameStatic, y) == 16, "EmoeFrameStatic.y offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameStatic, heading) == 24, "EmoeFrameStatic.heading offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameStatic, length_m) == 32, "EmoeFrameStatic.length_m offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameStatic, width_m) == 36, "EmoeFrameStatic.width_m offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameStatic, kind) == 40, "EmoeFrameStatic.kind offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameStatic, _pad) == 41, "EmoeFrameStatic._pad offset");
EMOE_STATIC_ASSERT(sizeof(EmoeFrameStatic) == 48, "EmoeFrameStatic size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeFrameStatic) == 8, "EmoeFrameStatic alignment");
EMOE_STATIC_ASSERT(offsetof(EmoePolyline64, count) == 0, "EmoePolyline64.count offset");
EMOE_STATIC_ASSERT(offsetof(EmoePolyline64, _pad) == 4, "EmoePolyline64._pad offset");
EMOE_STATIC_ASSERT(offsetof(EmoePolyline64, points) == 8, "EmoePolyline64.points offset");
EMOE_STATIC_ASSERT(sizeof(EmoePolyline64) == 520, "EmoePolyline64 size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoePolyline64) == 4, "EmoePolyline64 alignment");
EMOE_STATIC_ASSERT(offsetof(EmoePolyline16, count) == 0, "EmoePolyline16.count offset");
EMOE_STATIC_ASSERT(offsetof(EmoePolyline16, _pad) == 4, "EmoePolyline16._pad offset");
EMOE_STATIC_ASSERT(offsetof(EmoePolyline16, points) == 8, "EmoePolyline16.points offset");
EMOE_STATIC_ASSERT(sizeof(EmoePolyline16) == 136, "EmoePolyline16 size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoePolyline16) == 4, "EmoePolyline16 alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, lane_id) == 0, "EmoeFrameLane.lane_id offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, centerline) == 8, "EmoeFrameLane.centerline offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, left_boundary) == 528, "EmoeFrameLane.left_boundary offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, right_boundary) == 1048, "EmoeFrameLane.right_boundary offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, speed_limit_mps) == 1568, "EmoeFrameLane.speed_limit_mps offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, has_speed_limit) == 1572, "EmoeFrameLane.has_speed_limit offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, kind) == 1573, "EmoeFrameLane.kind offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, is_intersection) == 1574, "EmoeFrameLane.is_intersection offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, on_route) == 1575, "EmoeFrameLane.on_route offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, traffic_light) == 1576, "EmoeFrameLane.traffic_light offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, route_index) == 1577, "EmoeFrameLane.route_index offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFrameLane, _pad) == 1578, "EmoeFrameLane._pad offset");
EMOE_STATIC_ASSERT(sizeof(EmoeFrameLane) == 1584, "EmoeFrameLane size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeFrameLane) == 8, "EmoeFrameLane alignment");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, header) == 0, "EmoePerceptionFrame.header offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, ego) == 152, "EmoePerceptionFrame.ego offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, agent_count) == 1024, "EmoePerceptionFrame.agent_count offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, static_count) == 1028, "EmoePerceptionFrame.static_count offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, lane_count) == 1032, "EmoePerceptionFrame.lane_count offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, crosswalk_count) == 1036, "EmoePerceptionFrame.crosswalk_count offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, road_edge_count) == 1040, "EmoePerceptionFrame.road_edge_count offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, _pad) == 1044, "EmoePerceptionFrame._pad offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, agents) == 1048, "EmoePerceptionFrame.agents offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, statics) == 108568, "EmoePerceptionFrame.statics offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, lanes) == 111640, "EmoePerceptionFrame.lanes offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, crosswalks) == 517144, "EmoePerceptionFrame.crosswalks offset");
EMOE_STATIC_ASSERT(offsetof(EmoePerceptionFrame, road_edges) == 521496, "EmoePerceptionFrame.road_edges offset");
EMOE_STATIC_ASSERT(sizeof(EmoePerceptionFrame) == 554776, "EmoePerceptionFrame size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoePerceptionFrame) == 8, "EmoePerceptionFrame alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, header) == 0, "EmoeFeatureTensors.header offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, map_from_ego) == 152, "EmoeFeatureTensors.map_from_ego offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, agent_count) == 176, "EmoeFeatureTensors.agent_count offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, static_count) == 180, "EmoeFeatureTensors.static_count offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, map_count) == 184, "EmoeFeatureTensors.map_count offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, _pad) == 188, "EmoeFeatureTensors._pad offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, agent_track_ids) == 192, "EmoeFeatureTensors.agent_track_ids offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, ego_state) == 576, "EmoeFeatureTensors.ego_state offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, agents) == 608, "EmoeFeatureTensors.agents offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, agents_mask) == 42848, "EmoeFeatureTensors.agents_mask offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, static_objects) == 43808, "EmoeFeatureTensors.static_objects offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, static_mask) == 44384, "EmoeFeatureTensors.static_mask offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, map_points) == 44400, "EmoeFeatureTensors.map_points offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, map_points_mask) == 105840, "EmoeFeatureTensors.map_points_mask offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, map_attrs) == 107760, "EmoeFeatureTensors.map_attrs offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, map_mask) == 112368, "EmoeFeatureTensors.map_mask offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, reference_line) == 112464, "EmoeFeatureTensors.reference_line offset");
EMOE_STATIC_ASSERT(offsetof(EmoeFeatureTensors, reference_mask) == 114064, "EmoeFeatureTensors.reference_mask offset");
EMOE_STATIC_ASSERT(sizeof(EmoeFeatureTensors) == 114168, "EmoeFeatureTensors size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeFeatureTensors) == 8, "EmoeFeatureTensors alignment");
EMOE_STATIC_ASSERT(offsetof(EmoePlanCandidates, header) == 0, "EmoePlanCandidates.header offset");
EMOE_STATIC_ASSERT(offsetof(EmoePlanCandidates, map_from_ego) == 152, "EmoePlanCandidates.map_from_ego offset");
EMOE_STATIC_ASSERT(offsetof(EmoePlanCandidates, candidate_count) == 176, "EmoePlanCandidates.candidate_count offset");
EMOE_STATIC_ASSERT(offsetof(EmoePlanCandidates, routed_scene) == 180, "EmoePlanCandidates.routed_scene offset");
EMOE_STATIC_ASSERT(offsetof(EmoePlanCandidates, trajectories) == 184, "EmoePlanCandidates.trajectories offset");
EMOE_STATIC_ASSERT(offsetof(EmoePlanCandidates, probabilities) == 30904, "EmoePlanCandidates.probabilities offset");
EMOE_STATIC_ASSERT(offsetof(EmoePlanCandidates, scene_probabilities) == 31000, "EmoePlanCandidates.scene_probabilities offset");
EMOE_STATIC_ASSERT(offsetof(EmoePlanCandidates, inference_us) == 31028, "EmoePlanCandidates.inference_us offset");
EMOE_STATIC_ASSERT(offsetof(EmoePlanCandidates, predictions) == 31032, "EmoePlanCandidates.predictions offset");
EMOE_STATIC_ASSERT(offsetof(EmoePlanCandidates, prediction_mask) == 77112, "EmoePlanCandidates.prediction_mask offset");
EMOE_STATIC_ASSERT(offsetof(EmoePlanCandidates, agent_track_ids) == 77160, "EmoePlanCandidates.agent_track_ids offset");
EMOE_STATIC_ASSERT(sizeof(EmoePlanCandidates) == 77544, "EmoePlanCandidates size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoePlanCandidates) == 8, "EmoePlanCandidates alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeSafeTrajectory, header) == 0, "EmoeSafeTrajectory.header offset");
EMOE_STATIC_ASSERT(offsetof(EmoeSafeTrajectory, points) == 152, "EmoeSafeTrajectory.points offset");
EMOE_STATIC_ASSERT(offsetof(EmoeSafeTrajectory, status) == 2712, "EmoeSafeTrajectory.status offset");
EMOE_STATIC_ASSERT(offsetof(EmoeSafeTrajectory, _pad) == 2713, "EmoeSafeTrajectory._pad offset");
EMOE_STATIC_ASSERT(offsetof(EmoeSafeTrajectory, candidate_index) == 2716, "EmoeSafeTrajectory.candidate_index offset");
EMOE_STATIC_ASSERT(offsetof(EmoeSafeTrajectory, reasons) == 2720, "EmoeSafeTrajectory.reasons offset");
EMOE_STATIC_ASSERT(offsetof(EmoeSafeTrajectory, probability) == 2724, "EmoeSafeTrajectory.probability offset");
EMOE_STATIC_ASSERT(sizeof(EmoeSafeTrajectory) == 2728, "EmoeSafeTrajectory size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeSafeTrajectory) == 8, "EmoeSafeTrajectory alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeControlRequest, contract_hash) == 0, "EmoeControlRequest.contract_hash offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlRequest, kind) == 8, "EmoeControlRequest.kind offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlRequest, path_len) == 12, "EmoeControlRequest.path_len offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlRequest, path) == 16, "EmoeControlRequest.path offset");
EMOE_STATIC_ASSERT(sizeof(EmoeControlRequest) == 1040, "EmoeControlRequest size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeControlRequest) == 8, "EmoeControlRequest alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, contract_hash) == 0, "EmoeControlResponse.contract_hash offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, kind) == 8, "EmoeControlResponse.kind offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, status) == 12, "EmoeControlResponse.status offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, error) == 16, "EmoeControlResponse.error offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, provider_flags) == 20, "EmoeControlResponse.provider_flags offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, last_frame_id) == 24, "EmoeControlResponse.last_frame_id offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, frames) == 32, "EmoeControlResponse.frames offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, swaps) == 40, "EmoeControlResponse.swaps offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, refusals) == 48, "EmoeControlResponse.refusals offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, bad_requests) == 56, "EmoeControlResponse.bad_requests offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, model_version) == 64, "EmoeControlResponse.model_version offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, message_len) == 112, "EmoeControlResponse.message_len offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, _pad) == 116, "EmoeControlResponse._pad offset");
EMOE_STATIC_ASSERT(offsetof(EmoeControlResponse, message) == 120, "EmoeControlResponse.message offset");
EMOE_STATIC_ASSERT(sizeof(EmoeControlResponse) == 376, "EmoeControlResponse size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeControlResponse) == 8, "EmoeControlResponse alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, contract_hash) == 0, "EmoeEgoStatus.contract_hash offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, sequence) == 8, "EmoeEgoStatus.sequence offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, timestamp_us) == 16, "EmoeEgoStatus.timestamp_us offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, x_m) == 24, "EmoeEgoStatus.x_m offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, y_m) == 32, "EmoeEgoStatus.y_m offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, heading_rad) == 40, "EmoeEgoStatus.heading_rad offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, vx_mps) == 48, "EmoeEgoStatus.vx_mps offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, vy_mps) == 56, "EmoeEgoStatus.vy_mps offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, ax_mps2) == 64, "EmoeEgoStatus.ax_mps2 offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, ay_mps2) == 72, "EmoeEgoStatus.ay_mps2 offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, yaw_rate_radps) == 80, "EmoeEgoStatus.yaw_rate_radps offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, steering_rad) == 88, "EmoeEgoStatus.steering_rad offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, length_m) == 96, "EmoeEgoStatus.length_m offset");
EMOE_STATIC_ASSERT(offsetof(EmoeEgoStatus, width_m) == 104, "EmoeEgoStatus.width_m offset");
EMOE_STATIC_ASSERT(sizeof(EmoeEgoStatus) == 112, "EmoeEgoStatus size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeEgoStatus) == 8, "EmoeEgoStatus alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeTrackedObject, track_id) == 0, "EmoeTrackedObject.track_id offset");
EMOE_STATIC_ASSERT(offsetof(EmoeTrackedObject, x_m) == 8, "EmoeTrackedObject.x_m offset");
EMOE_STATIC_ASSERT(offsetof(EmoeTrackedObject, y_m) == 16, "EmoeTrackedObject.y_m offset");
EMOE_STATIC_ASSERT(offsetof(EmoeTrackedObject, heading_rad) == 24, "EmoeTrackedObject.heading_rad offset");
EMOE_STATIC_ASSERT(offsetof(EmoeTrackedObject, vx_mps) == 32, "EmoeTrackedObject.vx_mps offset");
EMOE_STATIC_ASSERT(offsetof(EmoeTrackedObject, vy_mps) == 40, "EmoeTrackedObject.vy_mps offset");
EMOE_STATIC_ASSERT(offsetof(EmoeTrackedObject, length_m) == 48, "EmoeTrackedObject.length_m offset");
EMOE_STATIC_ASSERT(offsetof(EmoeTrackedObject, width_m) == 52, "EmoeTrackedObject.width_m offset");
EMOE_STATIC_ASSERT(offsetof(EmoeTrackedObject, object_type) == 56, "EmoeTrackedObject.object_type offset");
EMOE_STATIC_ASSERT(offsetof(EmoeTrackedObject, size_is_default) == 57, "EmoeTrackedObject.size_is_default offset");
EMOE_STATIC_ASSERT(offsetof(EmoeTrackedObject, _pad) == 58, "EmoeTrackedObject._pad offset");
EMOE_STATIC_ASSERT(sizeof(EmoeTrackedObject) == 64, "EmoeTrackedObject size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeTrackedObject) == 8, "EmoeTrackedObject alignment");
EMOE_STATIC_ASSERT(offsetof(EmoeObjectList, contract_hash) == 0, "EmoeObjectList.contract_hash offset");
EMOE_STATIC_ASSERT(offsetof(EmoeObjectList, sequence) == 8, "EmoeObjectList.sequence offset");
EMOE_STATIC_ASSERT(offsetof(EmoeObjectList, timestamp_us) == 16, "EmoeObjectList.timestamp_us offset");
EMOE_STATIC_ASSERT(offsetof(EmoeObjectList, count) == 24, "EmoeObjectList.count offset");
EMOE_STATIC_ASSERT(offsetof(EmoeObjectList, over_capacity) == 28, "EmoeObjectList.over_capacity offset");
EMOE_STATIC_ASSERT(offsetof(EmoeObjectList, _pad) == 29, "EmoeObjectList._pad offset");
EMOE_STATIC_ASSERT(offsetof(EmoeObjectList, objects) == 32, "EmoeObjectList.objects offset");
EMOE_STATIC_ASSERT(sizeof(EmoeObjectList) == 12320, "EmoeObjectList size");
EMOE_STATIC_ASSERT(EMOE_ALIGNOF(EmoeObjectList) == 8, "EmoeObjectList alignment");

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* EMOE_CONTRACT_H */
