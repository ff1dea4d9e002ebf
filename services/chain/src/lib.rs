//! The planning chain in one call: the library stages the stage binaries run
//! (`Tensorizer::tensorize`, `Model::infer`, `Supervisor::on_candidates`), in sequence on heap
//! buffers instead of shared memory, with the state the stage processes keep between frames
//! (the previous headers, the supervisor's last safe plan).
//!
//! One composition, two users: the launcher's in-process reference (`InProcessChain`, which the
//! process tests compare with the pipeline byte for byte and the benchmark times) and the
//! closed-loop learned planner (`learned_planner::EmoePlanner`). Each builds the three stages
//! from its own configuration (the pipeline's `planner.toml`, the evaluation's planner spec)
//! and hands them over; the per-frame sequence is here only.

use inference::{InferError, Model};
use ipc_types::{
    FeatureTensors, Header, PerceptionFrame, PlanCandidates, SafeTrajectory, ValidationError,
    Zeroable, monotonic_ns, validate_feature_tensors, validate_perception_frame,
};
use safety::Supervisor;
use tensorizer::{TensorizeError, Tensorizer};

/// Wall time of each step of one frame, nanoseconds (`ort_us`: the ONNX Runtime call alone).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ChainTimes {
    pub tensorizer_ns: u64,
    pub inference_ns: u64,
    pub ort_us: u32,
    pub safety_ns: u64,
    pub total_ns: u64,
}

/// Why a frame did not get through the chain (the pipeline answers such a frame with the
/// safety stage's fallback; the chain is for valid input and says what was wrong).
#[derive(Debug, thiserror::Error)]
pub enum ChainError {
    #[error("{what} of frame {frame_id}")]
    Invalid {
        what: &'static str,
        frame_id: u64,
        #[source]
        source: ValidationError,
    },
    #[error("tensorize frame {frame_id}")]
    Tensorize {
        frame_id: u64,
        #[source]
        source: TensorizeError,
    },
    #[error("inference on frame {frame_id}")]
    Inference {
        frame_id: u64,
        #[source]
        source: InferError,
    },
}

/// Whether the chain validates what passes between its stages, as the stage processes do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Validation {
    /// Each PerceptionFrame against the previous one (ids and time move forward) and each
    /// FeatureTensors likewise: the stage processes' checks.
    Stages,
    /// None: the caller's frames are validated where they are built (the frame builder does)
    /// and may start over (a new scenario's time starts again at its first step).
    Off,
}

/// The three library stages in sequence, with their buffers.
pub struct Chain {
    tensorizer: Tensorizer,
    model: Model,
    supervisor: Supervisor,
    validation: Validation,
    features: Box<FeatureTensors>,
    candidates: Box<PlanCandidates>,
    previous_frame: Option<Header>,
    previous_features: Option<Header>,
}

impl Chain {
    /// The chain of these stages.
    pub fn new(
        tensorizer: Tensorizer,
        model: Model,
        supervisor: Supervisor,
        validation: Validation,
    ) -> Self {
        Self {
            tensorizer,
            model,
            supervisor,
            validation,
            features: FeatureTensors::boxed_zeroed(),
            candidates: PlanCandidates::boxed_zeroed(),
            previous_frame: None,
            previous_features: None,
        }
    }

    /// One frame through the chain into `out`. `now_ns` is the supervisor's clock for the
    /// frame's deadline (0: no deadline, as in simulated time).
    pub fn run(
        &mut self,
        frame: &PerceptionFrame,
        now_ns: u64,
        out: &mut SafeTrajectory,
    ) -> Result<ChainTimes, ChainError> {
        let t0 = monotonic_ns();
        let frame_id = frame.header.frame_id;
        if self.validation == Validation::Stages {
            validate_perception_frame(frame, self.previous_frame.as_ref()).map_err(|source| {
                ChainError::Invalid {
                    what: "PerceptionFrame",
                    frame_id,
                    source,
                }
            })?;
            self.previous_frame = Some(frame.header);
        }
        self.tensorizer
            .tensorize(frame, &mut self.features)
            .map_err(|source| ChainError::Tensorize { frame_id, source })?;
        let t1 = monotonic_ns();
        if self.validation == Validation::Stages {
            validate_feature_tensors(&self.features, self.previous_features.as_ref()).map_err(
                |source| ChainError::Invalid {
                    what: "FeatureTensors",
                    frame_id,
                    source,
                },
            )?;
            self.previous_features = Some(self.features.header);
        }
        let stats = self
            .model
            .infer(&self.features, &mut self.candidates)
            .map_err(|source| ChainError::Inference { frame_id, source })?;
        let t2 = monotonic_ns();
        self.supervisor
            .on_candidates(&self.candidates, Some(frame), now_ns, out);
        let t3 = monotonic_ns();
        Ok(ChainTimes {
            tensorizer_ns: t1 - t0,
            inference_ns: t2 - t1,
            ort_us: stats.ort_us,
            safety_ns: t3 - t2,
            total_ns: t3 - t0,
        })
    }

    /// The last frame's model input.
    pub fn features(&self) -> &FeatureTensors {
        &self.features
    }

    /// The last frame's model output.
    pub fn candidates(&self) -> &PlanCandidates {
        &self.candidates
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    pub fn supervisor(&self) -> &Supervisor {
        &self.supervisor
    }

    /// Replaces the supervisor (a new scenario: the last safe plan of the previous one must
    /// not be shifted into it).
    pub fn set_supervisor(&mut self, supervisor: Supervisor) {
        self.supervisor = supervisor;
    }

    pub fn tensorizer(&self) -> &Tensorizer {
        &self.tensorizer
    }
}
