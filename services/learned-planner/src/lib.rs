//! The EMoE network behind the simulator's planner interface, and the closed-loop evaluation of
//! learned and rule-based planners.
//!
//! [`EmoePlanner`] runs the pipeline's own library stages in process at every 10 Hz step:
//! `perception_adapter::FrameBuilder::build` (the simulated ego's history, the other agents
//! replayed from the log) -> `tensorizer::Tensorizer::tensorize` -> `inference::Model::infer`
//! (ONNX Runtime) -> `safety::Supervisor::on_candidates` ("basic" or "scoring") -> a map-frame
//! rear-axle [`sim::Trajectory`] for the simulator's tracker. No iceoryx2 link is opened.
//!
//! ```no_run
//! use learned_planner::{EmoePlanner, EmoePlannerConfig};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let world = sim::World::new(scenario::Scenario::load("../shared/data/real/some.json")?)?;
//! let mut planner = EmoePlanner::new(EmoePlannerConfig::new("models/build/emoe-untrained.onnx"))?;
//! let (record, _) = sim::run_one(&world, &mut planner, &Default::default(), &Default::default())?;
//! println!("{}: {:.1}", planner.model_version(), 100.0 * record.report.score);
//! # Ok(()) }
//! ```

mod convert;
pub mod dagger;
mod evaluation;
pub mod map_scaling;
mod planner;
mod top1;

pub use convert::{candidate_to_trajectory, logged_point_state, safe_to_trajectory};
pub use evaluation::{
    CustomPlanner, EvalError, EvalOptions, EvalOutcome, LearnedReport, PlannerFactory, PlannerSpec,
    RenderedRun, SpeedRow, check_specs, evaluate_set, report_path, safe_name, scenario_files,
};
pub use planner::{
    DEFAULT_MODEL_PATH, EmoeCounters, EmoePlanner, EmoePlannerConfig, EmoePlannerError, reason_name,
};
pub use top1::TopProbability;
