//! `EmoePlanner`: the pipeline's library stages behind `sim::Planner`.

use crate::convert::{candidate_to_trajectory, logged_point_state, safe_to_trajectory};
use chain::{Chain, ChainError, Validation};
use inference::{InferenceConfig, LoadError, Model, ProviderChoice};
use ipc_types::{K_A, MapState, PerceptionFrame, SafeTrajectory, T_H, Zeroable, plan_status};
use perception_adapter::{EgoInput, FrameBuilder, FrameBuilderConfig, PreparedMap};
use safety::{SafetyConfig, SafetyError, Supervisor};
use sim::{Plan, PlanError, Planner, PlannerInput, Trajectory, World};
use std::path::PathBuf;
use std::sync::Arc;
use tensorizer::{Tensorizer, TensorizerConfig};

/// The trained default model, installed there from `models/release/` by `scripts/setup.sh`
/// (see `docs/interfaces.md`).
pub const DEFAULT_MODEL_PATH: &str = "models/build/emoe.onnx";

/// How to build an [`EmoePlanner`].
#[derive(Debug, Clone, PartialEq)]
pub struct EmoePlannerConfig {
    /// The name the planner reports (tables, file names).
    pub name: String,
    /// The ONNX model (see `docs/interfaces.md`).
    pub model_path: PathBuf,
    /// `libonnxruntime.so`; `None` = `ORT_DYLIB_PATH` (`source scripts/env.sh` sets it).
    pub ort_dylib_path: Option<PathBuf>,
    /// ONNX Runtime intra-op threads (0 = its default, one per core).
    pub intra_threads: usize,
    /// The safety stage's post-processor: "basic" (the most probable valid candidate, the
    /// paper's "without post-processing"), "scoring" (forward simulation and rule scores,
    /// "with post-processing") or "top1" (the most probable candidate unchecked, a diagnostic:
    /// see [`crate::TopProbability`]).
    pub post_processor: String,
    /// The rest of the safety stage's tuning (limits, stop profile, scoring); its
    /// `post_processor` is replaced by the field above. Default: `SafetyConfig::default()`, what
    /// an empty `[safety]` gives.
    pub safety: SafetyConfig,
    /// Other candidates drawn in renders (most probable first, after the chosen one).
    pub candidates_kept: usize,
    pub frame: FrameBuilderConfig,
    pub tensorizer: TensorizerConfig,
}

impl EmoePlannerConfig {
    /// "emoe" with the basic post-processor on one ONNX Runtime thread.
    pub fn new(model_path: impl Into<PathBuf>) -> Self {
        EmoePlannerConfig {
            name: "emoe".into(),
            model_path: model_path.into(),
            ort_dylib_path: None,
            intra_threads: 1,
            post_processor: "basic".into(),
            safety: SafetyConfig::default(),
            candidates_kept: 5,
            frame: FrameBuilderConfig::default(),
            tensorizer: TensorizerConfig {
                // FrameBuilder validates every frame it returns
                validate_input: false,
                ..TensorizerConfig::default()
            },
        }
    }
}

/// Why an [`EmoePlanner`] could not be built.
#[derive(Debug, thiserror::Error)]
pub enum EmoePlannerError {
    #[error(
        "model {path} does not exist: `bash scripts/setup.sh` installs the trained default \
         {DEFAULT_MODEL_PATH} from models/release/, or pass the path of another model"
    )]
    ModelMissing { path: String },
    #[error(
        "loading the model: {0} (`source scripts/env.sh` sets ORT_DYLIB_PATH to the onnxruntime \
         wheel's library)"
    )]
    Load(LoadError),
    #[error("safety post-processor: {0}")]
    Safety(#[from] SafetyError),
    #[error("tensorizer config: {0}")]
    Tensorizer(String),
}

/// What the planner did over its lifetime (all scenarios), for reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmoeCounters {
    /// Steps planned (every call of `plan`).
    pub steps: u64,
    /// Steps answered with a model candidate.
    pub candidates: u64,
    /// Steps answered with the supervisor's fallback (last safe plan, stop, emergency stop).
    pub fallbacks: u64,
    /// Steps per published `plan_status` (candidate, last valid, stop, emergency stop).
    pub status_steps: [u64; 4],
    /// Steps whose published plan carried each `ipc_types::reason` bit (index = bit).
    pub reason_steps: [u64; 32],
    /// Steps where a library stage returned an error (the simulator then drives the last plan).
    pub errors: u64,
    /// Wall time of the ONNX Runtime calls, microseconds.
    pub ort_us: u64,
}

/// The frame builder's preparation of `world`'s map, over the simulator's lane index (the
/// junction flags derived once per world).
fn prepare(world: &World, config: FrameBuilderConfig) -> Result<PreparedMap, PlanError> {
    PreparedMap::with_lane_index(&world.scenario, config, Arc::clone(&world.lane_index))
        .map_err(|e| PlanError::Failed(format!("frame builder: {e}")))
}

/// The safety config's post-processor, with "top1" from this crate.
fn new_supervisor(config: &SafetyConfig) -> Result<Supervisor, SafetyError> {
    if config.post_processor == "top1" {
        Supervisor::with_post_processor(config.clone(), Box::new(crate::TopProbability))
    } else {
        Supervisor::new(config.clone())
    }
}

impl EmoeCounters {
    /// Adds `other` (another worker's counts) to these.
    pub fn add(&mut self, other: &EmoeCounters) {
        self.steps += other.steps;
        self.candidates += other.candidates;
        self.fallbacks += other.fallbacks;
        self.errors += other.errors;
        self.ort_us += other.ort_us;
        for (a, b) in self.status_steps.iter_mut().zip(&other.status_steps) {
            *a += b;
        }
        for (a, b) in self.reason_steps.iter_mut().zip(&other.reason_steps) {
            *a += b;
        }
    }

    /// "name: steps" for every reason bit that occurred.
    pub fn reasons_text(&self) -> String {
        let parts: Vec<String> = self
            .reason_steps
            .iter()
            .enumerate()
            .filter(|(_, n)| **n > 0)
            .map(|(bit, n)| format!("{}: {n}", reason_name(1 << bit)))
            .collect();
        if parts.is_empty() {
            "-".into()
        } else {
            parts.join(", ")
        }
    }
}

/// The name of one `ipc_types::reason` bit.
pub fn reason_name(bit: u32) -> &'static str {
    ipc_types::reason::name(bit)
}

/// The EMoE network in closed loop: at each step `FrameBuilder::build` (the simulated ego's
/// history, the other agents replayed from the log) -> `Tensorizer::tensorize` ->
/// `Model::infer` -> `Supervisor::on_candidates` -> the plan in the map frame at the rear axle.
/// Every message is built once on the heap and reused.
pub struct EmoePlanner {
    config: EmoePlannerConfig,
    safety: SafetyConfig,
    /// The tensorizer, the model and the supervisor, run in sequence (the launcher's
    /// in-process reference runs the same `chain::Chain`).
    chain: Chain,
    frame: Box<PerceptionFrame>,
    safe: Box<SafeTrajectory>,
    ego_history: Vec<MapState>,
    /// The frame builder's per-scenario preparation, made at `reset` (or at the first step of
    /// a scenario it was not made for) and kept for every step of the scenario.
    map: Option<Arc<PreparedMap>>,
    /// Monotonic over the planner's life (the supervisor and the validators want ids that grow).
    frame_id: u64,
    counters: EmoeCounters,
}

impl core::fmt::Debug for EmoePlanner {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("EmoePlanner")
            .field("name", &self.config.name)
            .field("model", self.chain.model())
            .field("post_processor", &self.config.post_processor)
            .finish_non_exhaustive()
    }
}

impl EmoePlanner {
    /// Loads and validates the model (contract hash, inputs, outputs, finite warm-up) and builds
    /// the stages.
    pub fn new(config: EmoePlannerConfig) -> Result<Self, EmoePlannerError> {
        if !config.model_path.is_file() {
            return Err(EmoePlannerError::ModelMissing {
                path: config.model_path.display().to_string(),
            });
        }
        config
            .tensorizer
            .validate()
            .map_err(|e| EmoePlannerError::Tensorizer(e.to_string()))?;
        let safety = SafetyConfig {
            post_processor: config.post_processor.clone(),
            ..config.safety.clone()
        };
        let supervisor = new_supervisor(&safety)?;
        let mut ic = InferenceConfig::new(&config.model_path);
        ic.ort_dylib_path = config.ort_dylib_path.clone();
        ic.intra_threads = config.intra_threads;
        ic.provider = ProviderChoice::Cpu;
        let model = Model::load(&ic).map_err(EmoePlannerError::Load)?;
        tracing::info!(
            planner = %config.name,
            version = model.version(),
            post_processor = supervisor.post_processor_name(),
            "EMoE planner ready"
        );
        Ok(EmoePlanner {
            // the frame builder validates every frame it returns, and a new scenario's time
            // starts over: no checks between the stages
            chain: Chain::new(
                Tensorizer::new(config.tensorizer),
                model,
                supervisor,
                Validation::Off,
            ),
            config,
            safety,
            frame: PerceptionFrame::boxed_zeroed(),
            safe: SafeTrajectory::boxed_zeroed(),
            ego_history: Vec::with_capacity(T_H),
            map: None,
            frame_id: 0,
            counters: EmoeCounters::default(),
        })
    }

    /// The loaded model's `emoe.model_version`.
    pub fn model_version(&self) -> &str {
        self.chain.model().version()
    }

    pub fn counters(&self) -> EmoeCounters {
        self.counters
    }

    /// The last published plan (map frame, the logged reference point), for inspection.
    pub fn last_safe_trajectory(&self) -> &SafeTrajectory {
        &self.safe
    }

    fn run_chain(&mut self, input: &PlannerInput<'_>) -> Result<(), PlanError> {
        let world = input.world;
        let params = input.params;
        self.ego_history.clear();
        let from = input.ego_history.len().saturating_sub(T_H);
        self.ego_history.extend(
            input.ego_history[from..]
                .iter()
                .map(|e| logged_point_state(e, params)),
        );
        self.frame_id += 1;
        // The builder borrows the scenario for one step; its per-scenario preparation is owned
        // and kept, so a step costs what is near the ego, not what is on the map.
        let map = match &self.map {
            Some(m) if m.is_of(&world.scenario) => Arc::clone(m),
            _ => {
                let m = Arc::new(prepare(world, self.config.frame)?);
                self.map = Some(Arc::clone(&m));
                m
            }
        };
        let mut builder = FrameBuilder::from_prepared(&world.scenario, map)
            .map_err(|e| PlanError::Failed(format!("frame builder: {e}")))?;
        builder
            .build(
                input.step,
                self.frame_id,
                &EgoInput {
                    history: &self.ego_history,
                    dynamics: None,
                },
                &mut self.frame,
            )
            .map_err(|e| PlanError::Failed(format!("frame at step {}: {e}", input.step)))?;
        // now_ns = 0: simulated time has no deadline
        let times = self
            .chain
            .run(&self.frame, 0, &mut self.safe)
            .map_err(|e| match &e {
                ChainError::Tensorize { source, .. } => {
                    PlanError::Failed(format!("tensorize step {}: {source}", input.step))
                }
                ChainError::Inference { source, .. } => {
                    PlanError::Failed(format!("inference at step {}: {source}", input.step))
                }
                ChainError::Invalid { .. } => {
                    PlanError::Failed(format!("step {}: {e}", input.step))
                }
            })?;
        self.counters.ort_us += u64::from(times.ort_us);
        Ok(())
    }

    /// The chosen plan and, for renders, the most probable other candidates.
    fn plan_from_outputs(&self, input: &PlannerInput<'_>) -> Plan {
        let dt_s = input.world.dt_s;
        let mut trajectory = Trajectory::default();
        safe_to_trajectory(&self.safe, input.params, dt_s, &mut trajectory);
        let candidates = self.chain.candidates();
        let mut order: Vec<usize> = (0..(candidates.candidate_count as usize).min(K_A))
            .filter(|&k| k as i32 != self.safe.candidate_index)
            .collect();
        order.sort_by(|&a, &b| candidates.probabilities[b].total_cmp(&candidates.probabilities[a]));
        let candidates = order
            .into_iter()
            .take(self.config.candidates_kept)
            .map(|k| {
                candidate_to_trajectory(
                    candidates.map_from_ego,
                    &candidates.trajectories[k],
                    input.params,
                    dt_s,
                )
            })
            .collect();
        let features = self.chain.features();
        let [x0, y0, h0] = features.map_from_ego;
        let (s0, c0) = h0.sin_cos();
        let reference = features
            .reference_line
            .iter()
            .map(|p| {
                let (x, y) = (f64::from(p[0]), f64::from(p[1]));
                [x0 + c0 * x - s0 * y, y0 + s0 * x + c0 * y]
            })
            .collect();
        Plan {
            trajectory,
            candidates,
            reference,
        }
    }
}

impl Planner for EmoePlanner {
    fn name(&self) -> &str {
        &self.config.name
    }

    fn reset(&mut self, world: &World) {
        // the map's preparation for this scenario's steps; a failure is reported by the first
        // step, which tries again
        self.map = prepare(world, self.config.frame).ok().map(Arc::new);
        // A new scenario: the last safe plan of the previous one must not be shifted into it.
        match new_supervisor(&self.safety) {
            Ok(s) => self.chain.set_supervisor(s),
            // the same config built one in `new`
            Err(e) => tracing::error!("cannot rebuild the supervisor: {e}"),
        }
    }

    fn plan(&mut self, input: &PlannerInput<'_>) -> Result<Plan, PlanError> {
        self.counters.steps += 1;
        if let Err(e) = self.run_chain(input) {
            self.counters.errors += 1;
            return Err(e);
        }
        if self.safe.status == plan_status::CANDIDATE {
            self.counters.candidates += 1;
        } else {
            self.counters.fallbacks += 1;
        }
        if let Some(n) = self
            .counters
            .status_steps
            .get_mut(usize::from(self.safe.status))
        {
            *n += 1;
        }
        for (bit, n) in self.counters.reason_steps.iter_mut().enumerate() {
            if self.safe.reasons & (1 << bit) != 0 {
                *n += 1;
            }
        }
        Ok(self.plan_from_outputs(input))
    }
}
