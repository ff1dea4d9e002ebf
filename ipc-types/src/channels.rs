//! Channel tables: what each feature channel of each tensor means, in which unit and frame.
//!
//! **Ego frame**: origin at the ego's reference point at the current step, x forward, y left,
//! headings counter-clockwise from +x, wrapped to (-pi, pi]. The reference point is the ego pose
//! the feed reports: in scenario files the ego's logged x, y, its box centre like every track's;
//! the simulator moves a rear-axle bicycle and converts to and from that point. Agents and
//! static objects are described by their box centre. These tables are the single source: the Python model reads them from the
//! generated `contract.json`, never from a hand-written copy.

/// One channel of a tensor: its index is its position in its table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Channel {
    pub name: &'static str,
    pub meaning: &'static str,
    pub unit: &'static str,
    pub frame: &'static str,
}

const fn ch(
    name: &'static str,
    meaning: &'static str,
    unit: &'static str,
    frame: &'static str,
) -> Channel {
    Channel {
        name,
        meaning,
        unit,
        frame,
    }
}

/// `FeatureTensors::ego_state[c]`: the ego's current state. Position and heading are zero by
/// construction in the ego frame and so are not channels.
///
/// | # | name | meaning | unit | frame |
/// |---|------|---------|------|-------|
/// | 0 | vx | longitudinal velocity | m/s | ego |
/// | 1 | vy | lateral velocity | m/s | ego |
/// | 2 | ax | longitudinal acceleration | m/s^2 | ego |
/// | 3 | ay | lateral acceleration | m/s^2 | ego |
/// | 4 | yaw_rate | yaw rate | rad/s | - |
/// | 5 | steering | front-wheel steering angle | rad | - |
/// | 6 | length | box length | m | - |
/// | 7 | width | box width | m | - |
pub const EGO_CHANNELS: [Channel; 8] = [
    ch("vx", "longitudinal velocity", "m/s", "ego"),
    ch("vy", "lateral velocity", "m/s", "ego"),
    ch("ax", "longitudinal acceleration", "m/s^2", "ego"),
    ch("ay", "lateral acceleration", "m/s^2", "ego"),
    ch("yaw_rate", "yaw rate", "rad/s", "-"),
    ch("steering", "front-wheel steering angle", "rad", "-"),
    ch("length", "box length", "m", "-"),
    ch("width", "box width", "m", "-"),
];
/// Number of ego channels.
pub const EGO_CH: usize = EGO_CHANNELS.len();
/// Indices of the ego channels the state-dropout encoder drops in training
/// (velocity, acceleration, yaw rate, steering).
pub const EGO_DROPOUT_CHANNELS: [usize; 6] = [0, 1, 2, 3, 4, 5];

/// `FeatureTensors::agents[a][t][c]`: one history step of one agent (t = 0 oldest,
/// t = T_H - 1 the current step).
///
/// | # | name | meaning | unit | frame |
/// |---|------|---------|------|-------|
/// | 0 | x | box centre x | m | ego |
/// | 1 | y | box centre y | m | ego |
/// | 2 | cos_h | cosine of heading | - | ego |
/// | 3 | sin_h | sine of heading | - | ego |
/// | 4 | vx | velocity x | m/s | ego |
/// | 5 | vy | velocity y | m/s | ego |
/// | 6 | length | box length | m | - |
/// | 7 | width | box width | m | - |
/// | 8 | is_vehicle | one-hot type | - | - |
/// | 9 | is_pedestrian | one-hot type | - | - |
/// | 10 | is_cyclist | one-hot type | - | - |
pub const AGENT_CHANNELS: [Channel; 11] = [
    ch("x", "box centre x", "m", "ego"),
    ch("y", "box centre y", "m", "ego"),
    ch("cos_h", "cosine of heading", "-", "ego"),
    ch("sin_h", "sine of heading", "-", "ego"),
    ch("vx", "velocity x", "m/s", "ego"),
    ch("vy", "velocity y", "m/s", "ego"),
    ch("length", "box length", "m", "-"),
    ch("width", "box width", "m", "-"),
    ch("is_vehicle", "one-hot type: vehicle (and other)", "-", "-"),
    ch("is_pedestrian", "one-hot type: pedestrian", "-", "-"),
    ch("is_cyclist", "one-hot type: cyclist", "-", "-"),
];
/// Number of agent channels.
pub const AGENT_CH: usize = AGENT_CHANNELS.len();

/// `FeatureTensors::static_objects[s][c]`.
///
/// | # | name | meaning | unit | frame |
/// |---|------|---------|------|-------|
/// | 0 | x | box centre x | m | ego |
/// | 1 | y | box centre y | m | ego |
/// | 2 | cos_h | cosine of heading | - | ego |
/// | 3 | sin_h | sine of heading | - | ego |
/// | 4 | length | box length | m | - |
/// | 5 | width | box width | m | - |
/// | 6 | is_barrier | one-hot: cone, barrier, bollard, sign | - | - |
/// | 7 | is_parked_vehicle | one-hot: parked vehicle | - | - |
/// | 8 | is_other | one-hot: other | - | - |
pub const STATIC_CHANNELS: [Channel; 9] = [
    ch("x", "box centre x", "m", "ego"),
    ch("y", "box centre y", "m", "ego"),
    ch("cos_h", "cosine of heading", "-", "ego"),
    ch("sin_h", "sine of heading", "-", "ego"),
    ch("length", "box length", "m", "-"),
    ch("width", "box width", "m", "-"),
    ch(
        "is_barrier",
        "one-hot: cone, barrier, bollard, sign",
        "-",
        "-",
    ),
    ch("is_parked_vehicle", "one-hot: parked vehicle", "-", "-"),
    ch("is_other", "one-hot: other static object", "-", "-"),
];
/// Number of static-object channels.
pub const STATIC_CH: usize = STATIC_CHANNELS.len();

/// `FeatureTensors::map_points[m][p][c]`: one point of a polyline resampled by arc length to
/// L_P points. Boundary offsets are from the centreline point to the nearest boundary point.
///
/// | # | name | meaning | unit | frame |
/// |---|------|---------|------|-------|
/// | 0 | x | point x | m | ego |
/// | 1 | y | point y | m | ego |
/// | 2 | cos_d | cosine of the polyline direction at the point | - | ego |
/// | 3 | sin_d | sine of the polyline direction at the point | - | ego |
/// | 4 | left_dx | offset to left boundary, x (0 where unknown) | m | ego |
/// | 5 | left_dy | offset to left boundary, y | m | ego |
/// | 6 | right_dx | offset to right boundary, x | m | ego |
/// | 7 | right_dy | offset to right boundary, y | m | ego |
pub const MAP_POINT_CHANNELS: [Channel; 8] = [
    ch("x", "point x", "m", "ego"),
    ch("y", "point y", "m", "ego"),
    ch(
        "cos_d",
        "cosine of the polyline direction at the point",
        "-",
        "ego",
    ),
    ch(
        "sin_d",
        "sine of the polyline direction at the point",
        "-",
        "ego",
    ),
    ch(
        "left_dx",
        "offset to the left boundary, x (0 where unknown)",
        "m",
        "ego",
    ),
    ch(
        "left_dy",
        "offset to the left boundary, y (0 where unknown)",
        "m",
        "ego",
    ),
    ch(
        "right_dx",
        "offset to the right boundary, x (0 where unknown)",
        "m",
        "ego",
    ),
    ch(
        "right_dy",
        "offset to the right boundary, y (0 where unknown)",
        "m",
        "ego",
    ),
];
/// Number of per-point map channels.
pub const MAP_POINT_CH: usize = MAP_POINT_CHANNELS.len();

/// `FeatureTensors::reference_line[r][c]`: the route reference line, resampled by arc length
/// (`REF_SPACING_M` apart, the ego's projection at `REF_ORIGIN_INDEX`).
///
/// | # | name | meaning | unit | frame |
/// |---|------|---------|------|-------|
/// | 0 | x | point x | m | ego |
/// | 1 | y | point y | m | ego |
/// | 2 | cos_d | cosine of the line's direction at the point | - | ego |
/// | 3 | sin_d | sine of the line's direction at the point | - | ego |
pub const REF_POINT_CHANNELS: [Channel; 4] = [
    ch("x", "point x", "m", "ego"),
    ch("y", "point y", "m", "ego"),
    ch(
        "cos_d",
        "cosine of the line's direction at the point",
        "-",
        "ego",
    ),
    ch(
        "sin_d",
        "sine of the line's direction at the point",
        "-",
        "ego",
    ),
];
/// Number of reference-line channels.
pub const REF_CH: usize = REF_POINT_CHANNELS.len();

/// `FeatureTensors::map_attrs[m][c]`: per-polyline attributes.
///
/// | # | name | meaning | unit | frame |
/// |---|------|---------|------|-------|
/// | 0 | is_vehicle_lane | one-hot kind | - | - |
/// | 1 | is_bike_lane | one-hot kind | - | - |
/// | 2 | is_bus_lane | one-hot kind | - | - |
/// | 3 | is_crosswalk | one-hot kind | - | - |
/// | 4 | on_route | lane is on the route | - | - |
/// | 5 | speed_limit | speed limit, 0 where unknown | m/s | - |
/// | 6 | has_speed_limit | speed limit known | - | - |
/// | 7 | is_intersection | lane is inside a junction | - | - |
/// | 8 | tl_unknown | traffic light unknown or none | - | - |
/// | 9 | tl_green | traffic light green | - | - |
/// | 10 | tl_yellow | traffic light yellow | - | - |
/// | 11 | tl_red | traffic light red | - | - |
pub const MAP_ATTR_CHANNELS: [Channel; 12] = [
    ch("is_vehicle_lane", "one-hot kind: vehicle lane", "-", "-"),
    ch("is_bike_lane", "one-hot kind: bike lane", "-", "-"),
    ch("is_bus_lane", "one-hot kind: bus lane", "-", "-"),
    ch("is_crosswalk", "one-hot kind: crosswalk", "-", "-"),
    ch("on_route", "lane is on the route", "-", "-"),
    ch("speed_limit", "speed limit, 0 where unknown", "m/s", "-"),
    ch("has_speed_limit", "speed limit known", "-", "-"),
    ch("is_intersection", "lane is inside a junction", "-", "-"),
    ch("tl_unknown", "traffic light unknown or none", "-", "-"),
    ch("tl_green", "traffic light green", "-", "-"),
    ch("tl_yellow", "traffic light yellow", "-", "-"),
    ch("tl_red", "traffic light red", "-", "-"),
];
/// Number of per-polyline map attributes.
pub const MAP_ATTR_CH: usize = MAP_ATTR_CHANNELS.len();

/// A planned or predicted trajectory point in `PlanCandidates` and `SafeTrajectory`.
///
/// | # | name | meaning | unit | frame |
/// |---|------|---------|------|-------|
/// | 0 | x | reference point x | m | ego (PlanCandidates), map (SafeTrajectory) |
/// | 1 | y | reference point y | m | same |
/// | 2 | heading | heading | rad | same |
/// | 3 | v | speed along the heading | m/s | - |
pub const TRAJ_CHANNELS: [Channel; 4] = [
    ch("x", "reference point x", "m", "ego"),
    ch("y", "reference point y", "m", "ego"),
    ch("heading", "heading, wrapped to (-pi, pi]", "rad", "ego"),
    ch("v", "speed along the heading", "m/s", "-"),
];
/// Number of trajectory channels.
pub const TRAJ_CH: usize = TRAJ_CHANNELS.len();

/// Channels of the model's raw trajectory output `trajectories[b][k][t][c]`
/// (heading as cos/sin so the regression is continuous; the inference stage turns it into an
/// angle).
pub const MODEL_TRAJ_CHANNELS: [Channel; 5] = [
    ch("x", "reference point x", "m", "ego"),
    ch("y", "reference point y", "m", "ego"),
    ch("cos_h", "cosine of heading", "-", "ego"),
    ch("sin_h", "sine of heading", "-", "ego"),
    ch("v", "speed along the heading", "m/s", "-"),
];
/// Number of channels of the model's trajectory output.
pub const MODEL_TRAJ_CH: usize = MODEL_TRAJ_CHANNELS.len();

/// Channels of the model's agent-prediction output `predictions[b][a][t][c]`.
pub const PRED_CHANNELS: [Channel; 4] = [
    ch("x", "box centre x", "m", "ego"),
    ch("y", "box centre y", "m", "ego"),
    ch("cos_h", "cosine of heading", "-", "ego"),
    ch("sin_h", "sine of heading", "-", "ego"),
];
/// Number of channels of the model's prediction output.
pub const PRED_CH: usize = PRED_CHANNELS.len();

/// Scene types in the paper's order; `routed_scene` and the router's logits use this order.
pub const SCENE_NAMES: [&str; 7] = [
    "left_turn_junction",
    "straight_junction",
    "right_turn_junction",
    "straight",
    "roundabout",
    "u_turn",
    "other",
];

/// One iceoryx2 service of the pipeline: the `[services]` config key that names it, the
/// default name, the messaging pattern and the message types (the `#[type_name]`s). Every
/// publish-subscribe and request-response service is paired with an event service of the same
/// name, so a receiver (a subscriber, the server) sleeps in a WaitSet until something arrives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct ServiceSpec {
    pub key: &'static str,
    pub default_name: &'static str,
    /// `publish_subscribe` or `request_response`
    pub pattern: &'static str,
    /// The payload (publish-subscribe) or the request (request-response).
    pub request: &'static str,
    /// The response type of a request-response service; empty for publish-subscribe.
    pub response: &'static str,
    /// Which stage publishes (or serves) it.
    pub provider: &'static str,
}

/// Default name of the inference stage's control service (`[services].inference_control`).
pub const INFERENCE_CONTROL_SERVICE: &str = "emoe/inference_control";

/// Default name of the live feed's ego state service (`[services].ego_status`).
pub const EGO_STATUS_SERVICE: &str = "emoe/ego_status";
/// Default name of the live feed's tracked objects service (`[services].object_list`).
pub const OBJECT_LIST_SERVICE: &str = "emoe/object_list";

/// The pipeline's services, in chain order, then the control service, then the live feed's
/// inputs (published by the vehicle, or the replay publisher, into the adapter's live mode).
///
/// | key | default name | pattern | messages | provider |
/// |-----|--------------|---------|----------|----------|
/// | perception_frame | emoe/perception_frame | publish-subscribe | PerceptionFrame | perception-adapter |
/// | feature_tensors | emoe/feature_tensors | publish-subscribe | FeatureTensors | tensorizer |
/// | plan_candidates | emoe/plan_candidates | publish-subscribe | PlanCandidates | inference |
/// | safe_trajectory | emoe/safe_trajectory | publish-subscribe | SafeTrajectory | safety |
/// | inference_control | emoe/inference_control | request-response | ControlRequest -> ControlResponse | inference (server) |
/// | ego_status | emoe/ego_status | publish-subscribe | EgoStatus | vehicle (localisation) |
/// | object_list | emoe/object_list | publish-subscribe | ObjectList | vehicle (perception) |
pub const SERVICES: [ServiceSpec; 7] = [
    ServiceSpec {
        key: "perception_frame",
        default_name: "emoe/perception_frame",
        pattern: "publish_subscribe",
        request: "emoe::PerceptionFrame",
        response: "",
        provider: "perception-adapter",
    },
    ServiceSpec {
        key: "feature_tensors",
        default_name: "emoe/feature_tensors",
        pattern: "publish_subscribe",
        request: "emoe::FeatureTensors",
        response: "",
        provider: "tensorizer",
    },
    ServiceSpec {
        key: "plan_candidates",
        default_name: "emoe/plan_candidates",
        pattern: "publish_subscribe",
        request: "emoe::PlanCandidates",
        response: "",
        provider: "inference",
    },
    ServiceSpec {
        key: "safe_trajectory",
        default_name: "emoe/safe_trajectory",
        pattern: "publish_subscribe",
        request: "emoe::SafeTrajectory",
        response: "",
        provider: "safety",
    },
    ServiceSpec {
        key: "inference_control",
        default_name: INFERENCE_CONTROL_SERVICE,
        pattern: "request_response",
        request: "emoe::ControlRequest",
        response: "emoe::ControlResponse",
        provider: "inference",
    },
    ServiceSpec {
        key: "ego_status",
        default_name: EGO_STATUS_SERVICE,
        pattern: "publish_subscribe",
        request: "emoe::EgoStatus",
        response: "",
        provider: "vehicle",
    },
    ServiceSpec {
        key: "object_list",
        default_name: OBJECT_LIST_SERVICE,
        pattern: "publish_subscribe",
        request: "emoe::ObjectList",
        response: "",
        provider: "vehicle",
    },
];
