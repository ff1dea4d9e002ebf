//! The chain in one process (`chain::Chain`): the same library calls the stage binaries make
//! (validation, `Tensorizer::tensorize`, `Model::infer`, `Supervisor::on_candidates`), on heap
//! buffers instead of shared memory. The process tests compare the pipeline's SafeTrajectories with
//! this path's, byte for byte; the benchmark times both.

use crate::LauncherError;
use chain::{Chain, Validation};
use inference::{InferenceConfig, Model};
use ipc_link::PlannerConfig;
use ipc_types::{PerceptionFrame, PlanCandidates, SafeTrajectory};
use safety::Supervisor;
use tensorizer::{Tensorizer, TensorizerConfig};

/// Wall time of each step of one frame, nanoseconds (`ort_us`: the ONNX Runtime call alone).
pub type InProcessTimes = chain::ChainTimes;

/// The three library stages in sequence (`chain::Chain`), built from the config as the stage
/// binaries build theirs, validating between stages as they do.
pub struct InProcessChain {
    chain: Chain,
}

impl InProcessChain {
    /// Loads the model and builds the stages from the config, as the stage binaries do.
    pub fn new(config: &PlannerConfig) -> Result<Self, LauncherError> {
        let tc = TensorizerConfig::from_section(&config.tensorizer)?;
        let model_config = InferenceConfig::from_planner_section(&config.inference);
        let model = Model::load(&model_config).map_err(|source| LauncherError::Model {
            path: model_config.model_path.clone(),
            source,
        })?;
        let supervisor = Supervisor::new(safety::safety_config_from_section(&config.safety)?)
            .map_err(LauncherError::Safety)?;
        Ok(Self {
            chain: Chain::new(Tensorizer::new(tc), model, supervisor, Validation::Stages),
        })
    }

    pub fn model_version(&self) -> &str {
        self.chain.model().version()
    }

    /// The last frame's model output.
    pub fn candidates(&self) -> &PlanCandidates {
        self.chain.candidates()
    }

    /// One frame through the chain into `out`. Refuses a frame the tensorizer stage would
    /// refuse (the pipeline answers those with a fallback; this path is for valid input).
    pub fn run(
        &mut self,
        frame: &PerceptionFrame,
        out: &mut SafeTrajectory,
    ) -> Result<InProcessTimes, LauncherError> {
        // now_ns = 0: no deadline check (the pipeline runs with deadlines it meets)
        Ok(self.chain.run(frame, 0, out)?)
    }
}
