//! `config/planner.toml`: what every stage and the launcher read. Unknown keys are errors and
//! every error names its key, so a typo does not silently run with a default.
//!
//! Relative paths in the file are relative to the file's own directory, so a stage finds the
//! same model whatever directory it was started from.

use std::path::{Path, PathBuf};

use iceoryx2::prelude::*;
use serde::Deserialize;

use crate::error::LinkError;

/// The iceoryx2 side: which instance (prefix) and how big the link buffers are.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcSettings {
    /// Prefix of every file iceoryx2 creates (`/dev/shm/<prefix>...`); pipelines and tests with
    /// different prefixes never see each other's services.
    pub prefix: String,
    /// iceoryx2's own config file (`config/iceoryx2.toml`); `None` = iceoryx2's defaults.
    pub iceoryx2_config: Option<PathBuf>,
    /// Samples a subscriber can queue before its publisher waits (no overflow, no loss).
    pub subscriber_buffer: usize,
    /// Samples a subscriber may hold at once (the safety stage keeps each PerceptionFrame
    /// until its candidates or its deadline arrive).
    pub subscriber_max_borrowed: usize,
    /// Subscribers per link: the next stage, the safety stage on PerceptionFrame, the feed on
    /// SafeTrajectory, plus observers (tests, recorders).
    pub max_subscribers: usize,
    /// Publishers per link (a replacement stage may start before the old one leaves).
    pub max_publishers: usize,
    /// Processes per service.
    pub max_nodes: usize,
    /// PerceptionFrames the feed's publisher keeps for a subscriber that connects late (at most
    /// `subscriber_buffer`): a restarted safety stage or tensorizer receives the frames that
    /// were in flight when the old one died (a timed feed keeps `subscriber_buffer - 1` in
    /// flight). Default 3. Only the PerceptionFrame link keeps a history: the other links' late
    /// samples would be for frames already answered.
    pub frame_history: usize,
}

impl Default for IpcSettings {
    fn default() -> Self {
        Self {
            prefix: "emoe_".into(),
            iceoryx2_config: None,
            subscriber_buffer: 4,
            subscriber_max_borrowed: 4,
            max_subscribers: 4,
            max_publishers: 2,
            max_nodes: 8,
            frame_history: 3,
        }
    }
}

impl IpcSettings {
    /// The settings with another prefix (tests give each run its own).
    pub fn with_prefix(&self, prefix: &str) -> Self {
        Self {
            prefix: prefix.to_string(),
            ..self.clone()
        }
    }

    pub(crate) fn validate(&self) -> Result<(), LinkError> {
        let bad = |key: &str, why: &str| LinkError::Config {
            path: format!("ipc.{key}"),
            reason: why.to_string(),
        };
        if self.prefix.is_empty()
            || !self
                .prefix
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            return Err(bad(
                "prefix",
                "must be non-empty ASCII letters, digits, '_' or '-' (it becomes a file name)",
            ));
        }
        for (key, v) in [
            ("subscriber_buffer", self.subscriber_buffer),
            ("subscriber_max_borrowed", self.subscriber_max_borrowed),
            ("max_subscribers", self.max_subscribers),
            ("max_publishers", self.max_publishers),
            ("max_nodes", self.max_nodes),
        ] {
            if v == 0 {
                return Err(bad(key, "must be at least 1"));
            }
        }
        Ok(())
    }

    /// iceoryx2's config: the file if one is named, else its defaults, with our prefix.
    pub(crate) fn iceoryx2_config(&self) -> Result<Config, LinkError> {
        let mut config = match &self.iceoryx2_config {
            None => Config::default(),
            Some(path) => {
                let err = |reason: String| LinkError::Config {
                    path: path.display().to_string(),
                    reason,
                };
                let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
                toml::from_str::<Config>(&text).map_err(|e| err(e.to_string()))?
            }
        };
        config.global.prefix =
            FileName::new(self.prefix.as_bytes()).map_err(|e| LinkError::InvalidName {
                what: "iceoryx2 prefix",
                value: self.prefix.clone(),
                source: Box::new(e),
            })?;
        Ok(config)
    }
}

/// The four links' service names and the inference stage's control service
/// (`ipc_types::SERVICES` lists them with their message types).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServiceNames {
    pub perception_frame: String,
    pub feature_tensors: String,
    pub plan_candidates: String,
    pub safe_trajectory: String,
    /// Request-response: load a model, ask for the status. Optional in the file.
    #[serde(default = "default_inference_control")]
    pub inference_control: String,
    /// The live feed's ego state (the vehicle publishes, the adapter in live mode subscribes).
    /// Optional in the file.
    #[serde(default = "default_ego_status")]
    pub ego_status: String,
    /// The live feed's tracked objects. Optional in the file.
    #[serde(default = "default_object_list")]
    pub object_list: String,
}

fn default_inference_control() -> String {
    ipc_types::INFERENCE_CONTROL_SERVICE.to_string()
}

fn default_ego_status() -> String {
    ipc_types::EGO_STATUS_SERVICE.to_string()
}

fn default_object_list() -> String {
    ipc_types::OBJECT_LIST_SERVICE.to_string()
}

/// Settings of the whole chain.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// Budget from PerceptionFrame published to SafeTrajectory published, per frame.
    pub deadline_ms: f64,
    /// Where the launcher writes run files (frame stamps and plans, JSON lines).
    pub run_dir: PathBuf,
}

/// The perception adapter (scenario replay).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdapterConfig {
    /// `realtime`, `<N>x` (N times real time) or `afap` (back-pressure: frame n+1 leaves when
    /// the SafeTrajectory of frame n has arrived). Parsed by `perception_adapter::ReplayMode`.
    pub mode: String,
    /// First scenario step replayed; earlier steps only fill the history. Default T_H - 1, so
    /// the first frame has a full 2 s of history.
    #[serde(default = "default_start_step")]
    pub start_step: usize,
    /// How long to wait for the SafeTrajectory of a frame (back-pressure, and the last frame)
    /// before giving up on it.
    pub answer_timeout_ms: u64,
    /// How long to wait at start for every stage to connect.
    pub startup_timeout_ms: u64,
    /// Live mode (`--live`): what makes a cycle. `timer` (a frame every `live_period_ms` from
    /// the latest inputs; the vehicle's) or `ego_status` (a frame per EgoStatus, after every
    /// ObjectList sent before it: step-synchronous, the replay publisher's and the simulator's).
    /// Parsed by `perception_adapter::LiveTrigger`.
    #[serde(default = "default_live_trigger")]
    pub live_trigger: String,
    /// Live mode: the timer's period, and what a held frame's time advances by, ms.
    #[serde(default = "default_live_period_ms")]
    pub live_period_ms: u64,
    /// Live mode: a frame is flagged STALE_INPUT after more than this many cycles in a row
    /// without a fresh EgoStatus (or ObjectList).
    #[serde(default = "default_stale_after_cycles")]
    pub stale_after_cycles: u32,
    /// Live mode: how often the map (and route) file is looked at for a new version, ms
    /// (0 = never).
    #[serde(default = "default_map_poll_ms")]
    pub map_poll_ms: u64,
}

fn default_live_trigger() -> String {
    "timer".into()
}

fn default_live_period_ms() -> u64 {
    (ipc_types::DT_S * 1000.0).round() as u64
}

fn default_stale_after_cycles() -> u32 {
    2
}

fn default_map_poll_ms() -> u64 {
    1000
}

fn default_start_step() -> usize {
    ipc_types::T_H - 1
}

/// The inference stage.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InferenceConfig {
    /// The ONNX model (`docs/interfaces.md`).
    pub model: PathBuf,
    /// `libonnxruntime.so`; absent = the `ORT_DYLIB_PATH` environment variable.
    #[serde(default)]
    pub ort_dylib: Option<PathBuf>,
    /// ONNX Runtime intra-op threads; 0 = its default (one per physical core).
    pub intra_threads: usize,
    /// Whether idle intra-op threads spin.
    #[serde(default)]
    pub intra_op_spinning: bool,
    /// "cpu" or "cuda".
    pub provider: String,
    /// Warm-up runs on the golden input before serving.
    pub warmup_runs: u32,
    /// Hot-swap: how often the stage looks at the model file for a new one (atomic rename),
    /// milliseconds; 0 = never (swaps only on request). Absent: 500.
    #[serde(default = "default_model_poll_ms")]
    pub model_poll_ms: u64,
}

fn default_model_poll_ms() -> u64 {
    500
}

/// How the launcher keeps the pipeline served when a stage dies (`[supervision]`, optional:
/// every key has a default).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisionConfig {
    /// Restarts of one stage allowed within `restart_window_s`; one more death in the window
    /// stops the pipeline (the stage keeps dying). 0: never restart (a death stops the
    /// pipeline). Default 5.
    pub max_restarts: u32,
    /// The window the restarts are counted in, seconds (default 60).
    pub restart_window_s: f64,
    /// Back-off before the first restart in the window, milliseconds; it doubles with every
    /// further restart in the window (default 100).
    pub backoff_initial_ms: u64,
    /// The back-off never grows beyond this, milliseconds (default 2000).
    pub backoff_max_ms: u64,
}

impl Default for SupervisionConfig {
    fn default() -> Self {
        SupervisionConfig {
            max_restarts: 5,
            restart_window_s: 60.0,
            backoff_initial_ms: 100,
            backoff_max_ms: 2000,
        }
    }
}

/// The tensorizer's section, handed to `tensorizer::TensorizerConfig` by the stage binary.
pub type TensorizerSection = toml::Table;
/// The safety stage's section, handed to the safety library by the stage binary.
pub type SafetyConfig = toml::Table;

/// `config/planner.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    #[serde(default)]
    pub ipc: IpcSettings,
    pub services: ServiceNames,
    pub pipeline: PipelineConfig,
    pub adapter: AdapterConfig,
    #[serde(default)]
    pub tensorizer: TensorizerSection,
    pub inference: InferenceConfig,
    #[serde(default)]
    pub safety: SafetyConfig,
    #[serde(default)]
    pub supervision: SupervisionConfig,
}

/// A config file that could not be used; the message names the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: key `{key}`: {reason}")]
    Value {
        path: String,
        key: &'static str,
        reason: String,
    },
}

impl PlannerConfig {
    /// Reads and checks the file; relative paths become relative to its directory.
    /// The iceoryx2 settings of this config, with `prefix` (a `--prefix` argument) in place of
    /// `[ipc].prefix` where given: how every stage and the launcher pick their domain.
    pub fn ipc_for(&self, prefix: Option<&str>) -> IpcSettings {
        match prefix {
            Some(p) => self.ipc.with_prefix(p),
            None => self.ipc.clone(),
        }
    }

    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        let mut config = Self::parse(&text).map_err(|message| ConfigError::Parse {
            path: path.display().to_string(),
            message,
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        config.resolve_paths(base);
        config.check().map_err(|(key, reason)| ConfigError::Value {
            path: path.display().to_string(),
            key,
            reason,
        })?;
        Ok(config)
    }

    /// Parses the text (no path resolution, no value checks); toml's message names the key.
    pub fn parse(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    fn resolve_paths(&mut self, base: &Path) {
        let join = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        };
        if let Some(p) = self.ipc.iceoryx2_config.as_mut() {
            join(p);
        }
        join(&mut self.pipeline.run_dir);
        join(&mut self.inference.model);
        if let Some(p) = self.inference.ort_dylib.as_mut() {
            join(p);
        }
    }

    /// Value checks; the error names the key.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !(self.pipeline.deadline_ms.is_finite() && self.pipeline.deadline_ms > 0.0) {
            return Err((
                "pipeline.deadline_ms",
                format!("{} must be a positive number", self.pipeline.deadline_ms),
            ));
        }
        if self.adapter.answer_timeout_ms == 0 {
            return Err(("adapter.answer_timeout_ms", "must be at least 1".into()));
        }
        if self.adapter.live_period_ms == 0 {
            return Err(("adapter.live_period_ms", "must be at least 1".into()));
        }
        if !matches!(self.adapter.live_trigger.as_str(), "timer" | "ego_status") {
            return Err((
                "adapter.live_trigger",
                format!(
                    "{:?} is neither \"timer\" nor \"ego_status\"",
                    self.adapter.live_trigger
                ),
            ));
        }
        if !matches!(self.inference.provider.as_str(), "cpu" | "cuda") {
            return Err((
                "inference.provider",
                format!(
                    "{:?} is neither \"cpu\" nor \"cuda\"",
                    self.inference.provider
                ),
            ));
        }
        for (key, name) in [
            ("services.perception_frame", &self.services.perception_frame),
            ("services.feature_tensors", &self.services.feature_tensors),
            ("services.plan_candidates", &self.services.plan_candidates),
            ("services.safe_trajectory", &self.services.safe_trajectory),
            (
                "services.inference_control",
                &self.services.inference_control,
            ),
            ("services.ego_status", &self.services.ego_status),
            ("services.object_list", &self.services.object_list),
        ] {
            if name.is_empty() {
                return Err((key, "must not be empty".into()));
            }
        }
        if let Err(e) = self.ipc.validate() {
            return Err(("ipc", e.to_string()));
        }
        let s = &self.supervision;
        if !(s.restart_window_s.is_finite() && s.restart_window_s > 0.0) {
            return Err((
                "supervision.restart_window_s",
                format!("{} must be a positive number", s.restart_window_s),
            ));
        }
        if s.backoff_initial_ms > s.backoff_max_ms {
            return Err((
                "supervision.backoff_initial_ms",
                format!(
                    "{} is more than supervision.backoff_max_ms = {}",
                    s.backoff_initial_ms, s.backoff_max_ms
                ),
            ));
        }
        Ok(())
    }

    /// The deadline in nanoseconds.
    pub fn deadline_ns(&self) -> u64 {
        (self.pipeline.deadline_ms * 1e6) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[ipc]
prefix = "emoe_"
[services]
perception_frame = "a"
feature_tensors = "b"
plan_candidates = "c"
safe_trajectory = "d"
[pipeline]
deadline_ms = 36
run_dir = "../runs"
[adapter]
mode = "afap"
answer_timeout_ms = 5000
startup_timeout_ms = 30000
[inference]
model = "../models/build/emoe-untrained.onnx"
intra_threads = 2
provider = "cpu"
warmup_runs = 2
"#;

    #[test]
    fn good_config_parses_and_checks() {
        let c = PlannerConfig::parse(GOOD).expect("parses");
        assert_eq!(c.adapter.mode, "afap");
        assert_eq!(c.adapter.start_step, 19);
        assert_eq!(c.deadline_ns(), 36_000_000);
        assert!(c.check().is_ok());
        // the live feed's keys are optional, with the contract's defaults
        assert_eq!(c.services.ego_status, ipc_types::EGO_STATUS_SERVICE);
        assert_eq!(c.services.object_list, ipc_types::OBJECT_LIST_SERVICE);
        assert_eq!(c.adapter.live_trigger, "timer");
        assert_eq!(c.adapter.live_period_ms, 100);
        assert_eq!(c.adapter.stale_after_cycles, 2);
    }

    #[test]
    fn an_unknown_live_trigger_is_named() {
        let text = GOOD.replace(
            "mode = \"afap\"",
            "mode = \"afap\"\nlive_trigger = \"often\"",
        );
        let c = PlannerConfig::parse(&text).expect("parses");
        let (key, reason) = c.check().expect_err("unknown trigger refused");
        assert_eq!(key, "adapter.live_trigger");
        assert!(reason.contains("often"), "{reason}");
    }

    #[test]
    fn unknown_key_is_named() {
        let text = GOOD.replace("deadline_ms = 36", "deadline_ms = 36\ndeadlin_ms = 3");
        let err = PlannerConfig::parse(&text).expect_err("unknown key refused");
        assert!(err.contains("deadlin_ms"), "{err}");
    }

    #[test]
    fn missing_key_is_named() {
        let text = GOOD.replace("deadline_ms = 36\n", "");
        let err = PlannerConfig::parse(&text).expect_err("missing key refused");
        assert!(err.contains("deadline_ms"), "{err}");
    }

    #[test]
    fn bad_value_is_named() {
        let text = GOOD.replace("deadline_ms = 36", "deadline_ms = -1");
        let c = PlannerConfig::parse(&text).expect("parses");
        let (key, _) = c.check().expect_err("negative deadline refused");
        assert_eq!(key, "pipeline.deadline_ms");
    }

    #[test]
    fn shipped_configs_load() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let c = PlannerConfig::load(&root.join("planner.toml")).expect("planner.toml loads");
        assert_eq!(c.pipeline.deadline_ms, 36.0);
        assert_eq!(c.services.ego_status, "emoe/ego_status");
        assert_eq!(c.adapter.live_trigger, "timer");
        let ice = c.ipc.iceoryx2_config().expect("iceoryx2.toml loads");
        assert_eq!(ice.global.prefix.as_bytes(), b"emoe_");
        assert!(!ice.defaults.publish_subscribe.enable_safe_overflow);
    }

    #[test]
    fn relative_paths_follow_the_config_file() {
        let mut c = PlannerConfig::parse(GOOD).expect("parses");
        c.resolve_paths(Path::new("/repo/config"));
        assert_eq!(
            c.inference.model,
            Path::new("/repo/config/../models/build/emoe-untrained.onnx")
        );
    }
}
