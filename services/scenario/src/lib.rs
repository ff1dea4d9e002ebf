//! Scenario JSON v1 and its bincode twin: types, loading with field-naming errors, route
//! derivation, map queries, scene labels and interaction intervals.
//!
//! ```no_run
//! # fn main() -> Result<(), scenario::ScenarioError> {
//! let scenario = scenario::Scenario::load("../shared/data/real/some.json")?;
//! let route = scenario.route_or_derived();
//! let ego = scenario.ego();
//! # Ok(()) }
//! ```

mod error;
mod geometry;
mod interaction;
mod io;
mod labels;
mod map;
mod route;
mod spatial;
mod synthetic;
mod types;
mod validate;

pub use error::{ScenarioError, ValidationError};
pub use geometry::{
    Projection, polyline_length_m, polyline_point_at, project_onto_polyline, wrap_angle,
};
pub use interaction::{
    Interaction, InteractionConfig, InteractionKind, SampleLabels, interaction_intervals,
    label_sample,
};
pub use io::scenario_files;
pub use labels::{LabelConfig, SCENARIO_LABEL_STEP, SceneLabel, SceneLabeller, SceneType};
pub use map::{
    DEFAULT_HALF_LANE_WIDTH_M, LaneGraph, LaneIndex, LaneMatch, SHARED_BOUNDARY_MAX_SPACING_M,
};
pub use spatial::{Aabb, BoxGrid, aabb_of, aabb_overlap};
pub use synthetic::GridCity;
pub use types::{
    Agent, AgentType, FORMAT_NAME, FORMAT_VERSION, Lane, LaneKind, LightState, Point2, Scenario,
    TrafficLight,
};
