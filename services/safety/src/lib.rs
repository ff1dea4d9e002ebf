//! PlanCandidates -> SafeTrajectory: the [`PostProcessor`] trait and its default ("basic":
//! kinematic limits, at-fault collisions and the drivable area, an emergency brake), and the [`Supervisor`] that answers every frame: with a checked
//! candidate, else the last safe plan shifted in time while enough of it is left, else a
//! comfortable stop.
//!
//! ```
//! use ipc_types::prelude::*;
//! use safety::{SafetyConfig, Supervisor};
//! let mut supervisor = Supervisor::new(SafetyConfig::default()).expect("basic exists");
//! let mut candidates = PlanCandidates::boxed_zeroed();
//! candidates.header.contract_hash = contract_hash();
//! let mut out = SafeTrajectory::boxed_zeroed();
//! // no candidates: a fallback, with the reason
//! let outcome = supervisor.on_candidates(&candidates, None, 0, &mut out);
//! assert_eq!(outcome.status, plan_status::STOP);
//! assert_ne!(outcome.reasons & reason::NO_CANDIDATES, 0);
//! ```
//!
//! Frames: candidates are in the ego frame at the current step (x forward, y left, reference
//! point = the ego pose the feed reports: the box centre, as in the contract's `frames`); the
//! published trajectory is in the map frame, `map_from_ego` applied, about the same point.
//! Points are t = 1..T_F at 0.1 s after the header's scenario time. The "scoring"
//! post-processor simulates at the rear axle and converts both ways (see its module).

mod basic;
mod checks;
mod digest;
mod error;
mod helpers;
mod limits;
mod retime;
mod scoring;
mod section;
mod stage;
mod stop;
mod supervisor;
mod transform;

pub use basic::BasicPostProcessor;
pub use checks::CheckConfig;
pub use digest::{ANSWERS_DIGEST_START, fold_answer};
pub use error::{NoCandidate, SafetyError};
pub use limits::{KinematicLimits, Limit, Violation, check_candidate};
pub use scoring::{ScoringConfig, ScoringPostProcessor};
pub use section::{SectionError, safety_config_from_section};
pub use stage::{Answers, BookCounters, FrameBook};
pub use stop::{StartState, StopProfile, comfortable_stop};
pub use supervisor::{Outcome, SafetyConfig, Supervisor};
pub use transform::{ego_to_map, wrap_angle};

use ipc_types::{PerceptionFrame, PlanCandidates, SafeTrajectory};

/// What a post-processor chose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// [`ipc_types::plan_status`]: `CANDIDATE`, or `EMERGENCY_STOP` when the post-processor
    /// wrote a braking trajectory itself.
    pub status: u8,
    /// Index of the chosen candidate, -1 when none was taken as is.
    pub candidate_index: i32,
    /// Learned probability of the chosen candidate (0 for none).
    pub probability: f32,
    /// [`ipc_types::reason`] bits: why better-ranked candidates were passed over.
    pub reasons: u32,
}

/// An in-process post-processor: picks (or builds) the trajectory to drive from the candidates.
///
/// Implementations write `out.points` (map frame, see the crate docs) and return what they
/// chose; the [`Supervisor`] writes the header, status, index, probability and reasons, checks
/// the input before calling, and falls back when `process` returns [`NoCandidate`]. They are
/// chosen by name in [`SafetyConfig::post_processor`] (see [`post_processor_by_name`]).
pub trait PostProcessor: Send {
    /// The name config uses to choose it.
    fn name(&self) -> &'static str;

    /// Chooses from `candidates` (already validated: finite, counts in range, frame id matching
    /// `frame` when given). `frame` is the perception frame the candidates answer, when the
    /// stage has it (agents, map, ego state).
    fn process(
        &mut self,
        candidates: &PlanCandidates,
        frame: Option<&PerceptionFrame>,
        out: &mut SafeTrajectory,
    ) -> Result<Choice, NoCandidate>;
}

/// The names [`post_processor_by_name`] knows.
pub const POST_PROCESSORS: [&str; 2] = ["basic", "scoring"];

/// Builds the post-processor `name` (one of [`POST_PROCESSORS`]).
pub fn post_processor_by_name(
    name: &str,
    config: &SafetyConfig,
) -> Result<Box<dyn PostProcessor>, SafetyError> {
    match name {
        "basic" => Ok(Box::new(BasicPostProcessor::new(
            config.limits,
            config.checks,
        ))),
        "scoring" => Ok(Box::new(
            ScoringPostProcessor::new(config.limits, config.scoring)
                .with_red_light_max_decel(config.checks.red_light_max_decel_mps2),
        )),
        _ => Err(SafetyError::UnknownPostProcessor),
    }
}
