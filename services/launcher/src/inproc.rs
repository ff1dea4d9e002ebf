//! The chain in one process: the same library calls the stage binaries make (validation,
//! `Tensorizer::tensorize`, `Model::infer`, `Supervisor::on_candidates`), on heap buffers
//! instead of shared memory. The process tests compare the pipeline's SafeTrajectories with
//! this path's, byte for byte; the benchmark times both.

use crate::LauncherError;
use inference::{InferenceConfig, Model};
use ipc_link::PlannerConfig;
use ipc_types::{
    FeatureTensors, Header, PerceptionFrame, PlanCandidates, SafeTrajectory, Zeroable,
    monotonic_ns, validate_feature_tensors, validate_perception_frame,
};
use safety::Supervisor;
use tensorizer::{Tensorizer, TensorizerConfig};

/// Wall time of each step of one frame, nanoseconds (`ort_us`: the ONNX Runtime call alone).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct InProcessTimes {
    pub tensorizer_ns: u64,
    pub inference_ns: u64,
    pub ort_us: u32,
    pub safety_ns: u64,
    pub total_ns: u64,
}

/// The three library stages in sequence, with the state the stage processes keep (previous
/// headers, the supervisor's last safe plan).
pub struct InProcessChain {
    tensorizer: Tensorizer,
    model: Model,
    supervisor: Supervisor,
    features: Box<FeatureTensors>,
    candidates: Box<PlanCandidates>,
    previous_frame: Option<Header>,
    previous_features: Option<Header>,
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
            tensorizer: Tensorizer::new(tc),
            model,
            supervisor,
            features: FeatureTensors::boxed_zeroed(),
            candidates: PlanCandidates::boxed_zeroed(),
            previous_frame: None,
            previous_features: None,
        })
    }

    pub fn model_version(&self) -> &str {
        self.model.version()
    }

    /// One frame through the chain into `out`. Refuses a frame the tensorizer stage would
    /// refuse (the pipeline answers those with a fallback; this path is for valid input).
    pub fn run(
        &mut self,
        frame: &PerceptionFrame,
        out: &mut SafeTrajectory,
    ) -> Result<InProcessTimes, LauncherError> {
        let t0 = monotonic_ns();
        let frame_id = frame.header.frame_id;
        validate_perception_frame(frame, self.previous_frame.as_ref()).map_err(|source| {
            LauncherError::Invalid {
                what: "PerceptionFrame",
                frame_id,
                source,
            }
        })?;
        self.previous_frame = Some(frame.header);
        self.tensorizer
            .tensorize(frame, &mut self.features)
            .map_err(|source| LauncherError::Tensorize { frame_id, source })?;
        let t1 = monotonic_ns();
        validate_feature_tensors(&self.features, self.previous_features.as_ref()).map_err(
            |source| LauncherError::Invalid {
                what: "FeatureTensors",
                frame_id,
                source,
            },
        )?;
        self.previous_features = Some(self.features.header);
        let stats = self
            .model
            .infer(&self.features, &mut self.candidates)
            .map_err(|source| LauncherError::Inference { frame_id, source })?;
        let t2 = monotonic_ns();
        // now_ns = 0: no deadline check (the pipeline runs with deadlines it meets)
        self.supervisor
            .on_candidates(&self.candidates, Some(frame), 0, out);
        let t3 = monotonic_ns();
        Ok(InProcessTimes {
            tensorizer_ns: t1 - t0,
            inference_ns: t2 - t1,
            ort_us: stats.ort_us,
            safety_ns: t3 - t2,
            total_ns: t3 - t0,
        })
    }
}
