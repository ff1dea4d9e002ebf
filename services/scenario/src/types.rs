//! The serde types of scenario JSON v1 (`shared/data/SCENARIO_FORMAT.md`).
//!
//! Field names on the wire are the format's; the Rust names carry units where the format's
//! name does not (`dt` -> `dt_s`, `length` -> `length_m`). Unknown fields are ignored, as the
//! format asks of readers that do not use them.

use serde::{Deserialize, Serialize};

/// The value of the top-level `format` field.
pub const FORMAT_NAME: &str = "scenario-json";
/// The version this crate reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// A point in the scenario's map frame, metres.
pub type Point2 = [f64; 2];

/// One scenario: a stretch of driving (recorded or generated) with its map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Always [`FORMAT_NAME`].
    pub format: String,
    /// Always [`FORMAT_VERSION`].
    pub version: u32,
    pub id: String,
    /// Where the scenario came from (`argoverse2-sensor`, `scenario-gen`, ...).
    #[serde(default)]
    pub source: String,
    #[serde(default)]
    pub license: String,
    /// Time between steps, seconds.
    #[serde(rename = "dt")]
    pub dt_s: f64,
    /// Length of every per-step array.
    pub num_steps: usize,
    /// Index of the ego in `agents`.
    pub ego_index: usize,
    pub agents: Vec<Agent>,
    pub lanes: Vec<Lane>,
    /// Polylines of the drivable area's border, or closed polygons of drivable areas.
    #[serde(default)]
    pub road_edges: Vec<Vec<Point2>>,
    /// Closed polygons of the road surface (carriageways up to the kerb, junction and
    /// roundabout areas), as nuPlan's roadblock and intersection polygons: the drivable area
    /// the simulator's metrics measure against, beside the lanes. An extension of format
    /// v1 (readers that do not know it ignore it); empty where the source has none.
    #[serde(default)]
    pub drivable_areas: Vec<Vec<Point2>>,
    /// Crosswalk polygons.
    #[serde(default)]
    pub crosswalks: Vec<Vec<Point2>>,
    /// Lane ids the ego is meant to follow; `None` for recorded data (see
    /// [`Scenario::route_or_derived`]).
    #[serde(default)]
    pub route: Option<Vec<String>>,
    /// Traffic-light states per lane and step, as nuPlan's per-lane-connector status: the
    /// light that governs entering the lane (a junction's connector lanes), one state per step.
    /// An extension of format v1 (readers that do not know it ignore it); lanes not listed, and
    /// every lane of a source without lights, are `unknown`.
    #[serde(default)]
    pub traffic_lights: Vec<TrafficLight>,
}

/// The light of one lane over the scenario (see [`Scenario::traffic_lights`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrafficLight {
    pub lane_id: String,
    /// One state per step (length `num_steps`).
    pub state: Vec<LightState>,
}

/// A traffic light's state at one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LightState {
    #[default]
    Unknown,
    Green,
    Yellow,
    Red,
}

/// Type of a tracked object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AgentType {
    Vehicle,
    Pedestrian,
    Cyclist,
    /// Cones, barriers, bollards, signs, parked objects that never move.
    Static,
    Other,
}

impl AgentType {
    /// The name used in the format.
    pub fn as_str(self) -> &'static str {
        match self {
            AgentType::Vehicle => "vehicle",
            AgentType::Pedestrian => "pedestrian",
            AgentType::Cyclist => "cyclist",
            AgentType::Static => "static",
            AgentType::Other => "other",
        }
    }
}

/// One agent's track. Per-step values are meaningless where `valid[t]` is false; on the wire
/// they may be numbers or `null` there (read as NaN).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Agent {
    pub id: String,
    #[serde(rename = "type")]
    pub agent_type: AgentType,
    /// Box length along the heading, metres.
    #[serde(rename = "length")]
    pub length_m: f64,
    /// Box width, metres.
    #[serde(rename = "width")]
    pub width_m: f64,
    /// The source had no box size; `length_m`/`width_m` are per-type defaults.
    #[serde(default)]
    pub size_is_default: bool,
    /// Box centre x per step, metres (map frame).
    #[serde(with = "nan_as_null")]
    pub x: Vec<f64>,
    /// Box centre y per step, metres (map frame).
    #[serde(with = "nan_as_null")]
    pub y: Vec<f64>,
    /// Heading per step, radians counter-clockwise from +x.
    #[serde(with = "nan_as_null")]
    pub heading: Vec<f64>,
    /// Velocity x per step, m/s (map frame).
    #[serde(with = "nan_as_null")]
    pub vx: Vec<f64>,
    /// Velocity y per step, m/s (map frame).
    #[serde(with = "nan_as_null")]
    pub vy: Vec<f64>,
    pub valid: Vec<bool>,
}

impl Agent {
    /// Whether the agent is observed at step `t` (false past the end).
    pub fn is_valid(&self, t: usize) -> bool {
        self.valid.get(t).copied().unwrap_or(false)
    }

    /// Position at step `t`, if observed.
    pub fn position(&self, t: usize) -> Option<Point2> {
        if !self.is_valid(t) {
            return None;
        }
        Some([*self.x.get(t)?, *self.y.get(t)?])
    }

    /// Position and heading at step `t`, if observed.
    pub fn pose(&self, t: usize) -> Option<(Point2, f64)> {
        Some((self.position(t)?, *self.heading.get(t)?))
    }

    /// Speed at step `t` in m/s, if observed.
    pub fn speed_mps(&self, t: usize) -> Option<f64> {
        if !self.is_valid(t) {
            return None;
        }
        Some(self.vx.get(t)?.hypot(*self.vy.get(t)?))
    }

    /// Number of steps in the track.
    pub fn num_steps(&self) -> usize {
        self.valid.len()
    }
}

/// Lane kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LaneKind {
    Vehicle,
    Bike,
    Bus,
}

/// One lane of the map with its connectivity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lane {
    pub id: String,
    pub kind: LaneKind,
    /// Centre polyline in driving direction, metres.
    pub centerline: Vec<Point2>,
    #[serde(default)]
    pub left_boundary: Option<Vec<Point2>>,
    #[serde(default)]
    pub right_boundary: Option<Vec<Point2>>,
    #[serde(default)]
    pub successors: Vec<String>,
    #[serde(default)]
    pub predecessors: Vec<String>,
    #[serde(default)]
    pub left_neighbors: Vec<String>,
    #[serde(default)]
    pub right_neighbors: Vec<String>,
    /// `None` where unknown.
    #[serde(default)]
    pub speed_limit_mps: Option<f64>,
    /// `None` where the source does not say; [`crate::LaneGraph::is_intersection`] derives it.
    #[serde(default)]
    pub is_intersection: Option<bool>,
    /// An extra field (allowed by v1) that generated maps set on roundabout lanes; `None` for
    /// sources that do not say (the labeller then uses a loop heuristic).
    #[serde(default)]
    pub is_roundabout: Option<bool>,
}

impl Lane {
    /// Length of the centreline, metres.
    pub fn length_m(&self) -> f64 {
        crate::geometry::polyline_length_m(&self.centerline)
    }
}

/// Per-step float arrays: NaN is written as `null` (JSON has no NaN) and `null` is read as NaN,
/// so invalid steps may hold either. Serialised as a sequence of `Option<f64>` for every
/// format, so the bincode twin round-trips too.
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer, ser::SerializeSeq};

    pub fn serialize<S: Serializer>(values: &[f64], serializer: S) -> Result<S::Ok, S::Error> {
        let mut seq = serializer.serialize_seq(Some(values.len()))?;
        for v in values {
            let item = if v.is_nan() { None } else { Some(*v) };
            seq.serialize_element(&item)?;
        }
        seq.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<f64>, D::Error> {
        let raw = Vec::<Option<f64>>::deserialize(deserializer)?;
        Ok(raw.into_iter().map(|v| v.unwrap_or(f64::NAN)).collect())
    }
}
