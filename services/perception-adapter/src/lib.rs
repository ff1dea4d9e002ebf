//! Feeds -> PerceptionFrame: the frame builder that turns a scenario at one step into what
//! perception and localisation would report (the replay feed and the closed-loop simulator
//! both use it), the replay schedule (real time, N x, or as fast as the chain takes them), and
//! the live feed ([`LiveFeed`]): a vehicle's EgoStatus and ObjectList over a map file, with the
//! histories kept here, into the same frame builder (`docs/vehicle.md`).
//!
//! ```no_run
//! use ipc_types::prelude::*;
//! use perception_adapter::{FrameBuilder, FrameBuilderConfig};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let scenario = scenario::Scenario::load("../shared/data/real/some.json")?;
//! let mut builder = FrameBuilder::new(&scenario, FrameBuilderConfig::default())?;
//! let mut frame = PerceptionFrame::boxed_zeroed();
//! let stats = builder.build_logged(19, 1, &mut frame)?;
//! validate_perception_frame(&frame, None)?;
//! # Ok(()) }
//! ```

mod builder;
mod config;
mod error;
mod live;
mod replay;
mod resample;

pub use builder::{
    EgoDynamics, EgoInput, FrameBuilder, FrameStats, PreparedMap, agent_index_of,
    derive_ego_dynamics, lane_id_of, step_time_us, track_id_of,
};
pub use config::FrameBuilderConfig;
pub use error::BuildError;
pub use live::{
    CycleOutcome, InputRefusal, LiveConfig, LiveCounters, LiveFeed, LiveMap, LiveMapError,
    LiveTrigger, LiveTriggerParseError, MAX_TRACKS, MapWatcher, ReplayInputs, StepMerge,
    copy_object_list, logged_object_list,
};
pub use replay::{ReplayDecision, ReplayMode, ReplayModeParseError, ReplaySchedule};
