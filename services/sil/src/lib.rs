//! Software in the loop: the closed-loop simulator drives the four real processes.
//!
//! [`PipelinePlanner`] is a `sim::Planner` whose plans come from the shipped pipeline: for each
//! scenario it starts `launcher run --live --map <the scenario> --live-trigger ego_status` as a
//! child process (its own iceoryx2 prefix), and at each 0.1 s step it publishes the simulated
//! ego as an `EgoStatus` and the agents as an `ObjectList` (the live-feed messages a vehicle
//! sends), then takes the `SafeTrajectory` of that frame back. The ego is handed over at the
//! logged reference point with the dynamics the in-process planner derives
//! ([`perception_adapter::derive_ego_dynamics`]), the agents are the logged ones (what the
//! in-process `emoe` planner sees, also with reactive agents), the adapter's warm-up is 0 and
//! the deadline generous (simulated time has none): so its plans are the in-process planner's,
//! bit for bit (`tests/tests/sil.rs`), and what differs is the cost of the processes and the
//! hops. `eval-planners --planners emoe,emoe_ipc` reports both.

mod session;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use ipc_types::{EgoStatus, MapState, T_H, contract_hash};
use learned_planner::{logged_point_state, safe_to_trajectory};
use perception_adapter::{
    FrameBuilderConfig, derive_ego_dynamics, logged_object_list, step_time_us,
};
use session::{Session, SessionSpec, StepInputs};
use sim::{Plan, PlanError, Planner, PlannerInput, Trajectory, World};

/// How to build a [`PipelinePlanner`].
#[derive(Debug, Clone, PartialEq)]
pub struct PipelinePlannerConfig {
    /// The name the planner reports (tables, file names).
    pub name: String,
    /// The pipeline config the sessions start from (`config/planner.toml`).
    pub config_path: PathBuf,
    /// The ONNX model the inference stage loads.
    pub model: PathBuf,
    /// `[safety].post_processor` of the pipeline ("basic", "scoring", or a command's).
    pub post_processor: String,
    /// `[inference].intra_threads` (the in-process planner's `--ort-threads`).
    pub intra_threads: usize,
    /// Where `launcher` and the four stage binaries are; `None`: `EMOE_BIN_DIR`, else the
    /// directory of this executable.
    pub bin_dir: Option<PathBuf>,
    /// The per-frame deadline of the pipeline, ms (generous: simulated time has no deadline,
    /// and a frame answered by the fallback at a missed deadline would not be the model's).
    pub deadline_ms: f64,
    /// How long to wait for each plan.
    pub step_timeout: Duration,
    /// How long the launcher may take to stop after SIGTERM.
    pub stop_timeout: Duration,
    /// Keep each session's directory (config, map, run file, launcher log) in the temp dir.
    pub keep_session_dirs: bool,
}

impl PipelinePlannerConfig {
    /// "emoe_ipc": the basic post-processor, one ONNX Runtime thread, `config/planner.toml`.
    pub fn new(model: impl Into<PathBuf>) -> Self {
        Self {
            name: "emoe_ipc".into(),
            config_path: PathBuf::from("config/planner.toml"),
            model: model.into(),
            post_processor: "basic".into(),
            intra_threads: 1,
            bin_dir: None,
            deadline_ms: 10_000.0,
            step_timeout: Duration::from_secs(30),
            stop_timeout: Duration::from_secs(20),
            keep_session_dirs: false,
        }
    }
}

/// What the pipeline planners of one evaluation did, summed over them (shared by the
/// planners a factory makes).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct SilStats {
    /// Pipelines started (one per scenario).
    pub sessions: u64,
    /// Pipelines that failed to start or died.
    pub failed_sessions: u64,
    /// Start-up of each pipeline: launcher, four stages, model load and warm-up, ms.
    pub startup_ms: Vec<f64>,
    /// Stop of each pipeline before the next scenario's: SIGTERM to the launcher until it has
    /// exited and tidied its domain, ms.
    pub stop_ms: Vec<f64>,
    /// Steps answered by the pipeline.
    pub steps: u64,
    /// Steps that failed (no session, a timeout, a dead pipeline).
    pub failed_steps: u64,
    /// Steps answered with a fallback (no model candidate).
    pub fallback_steps: u64,
    /// Round trip of each answered step, inputs out to plan back, ms (percentiles:
    /// `launcher::LatencyStats::of`).
    pub step_ms: Vec<f64>,
}

/// The EMoE pipeline's four processes behind `sim::Planner` (see the crate docs).
pub struct PipelinePlanner {
    config: PipelinePlannerConfig,
    spec: SessionSpec,
    session: Option<Session>,
    /// Why the current scenario has no session.
    session_error: Option<String>,
    inputs: Option<StepInputs>,
    frame_config: FrameBuilderConfig,
    history: Vec<MapState>,
    sequence: u64,
    trajectory: Trajectory,
    stats: Arc<Mutex<SilStats>>,
}

impl core::fmt::Debug for PipelinePlanner {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PipelinePlanner")
            .field("name", &self.config.name)
            .field("model", &self.config.model)
            .finish_non_exhaustive()
    }
}

/// `path` made absolute against `base` (a config file's directory).
fn absolute(base: &Path, path: &str) -> String {
    let p = Path::new(path);
    if p.is_absolute() {
        path.to_string()
    } else {
        base.join(p).display().to_string()
    }
}

/// The session config: `config_path` with its relative paths made absolute (the copy lives in
/// a temp dir) and the SIL settings: no adapter warm-up (the frames start at the first step,
/// as the in-process planner's), the post-processor and the ONNX Runtime threads.
fn session_config(config: &PipelinePlannerConfig) -> anyhow::Result<String> {
    let path = &config.config_path;
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut table: toml::Table =
        toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let base = path
        .canonicalize()
        .with_context(|| format!("resolving {}", path.display()))?
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let section = |table: &mut toml::Table, name: &str| -> anyhow::Result<toml::Table> {
        match table.remove(name) {
            None => Ok(toml::Table::new()),
            Some(toml::Value::Table(t)) => Ok(t),
            Some(_) => bail!("{}: [{name}] is not a table", path.display()),
        }
    };
    for (name, key) in [
        ("ipc", "iceoryx2_config"),
        ("pipeline", "run_dir"),
        ("inference", "model"),
    ] {
        let mut t = section(&mut table, name)?;
        if let Some(toml::Value::String(s)) = t.get(key) {
            let abs = absolute(&base, s);
            t.insert(key.into(), toml::Value::String(abs));
        }
        table.insert(name.into(), toml::Value::Table(t));
    }
    let mut adapter = section(&mut table, "adapter")?;
    adapter.insert("start_step".into(), toml::Value::Integer(0));
    table.insert("adapter".into(), toml::Value::Table(adapter));
    let mut inference = section(&mut table, "inference")?;
    let threads = i64::try_from(config.intra_threads).context("intra_threads")?;
    inference.insert("intra_threads".into(), toml::Value::Integer(threads));
    table.insert("inference".into(), toml::Value::Table(inference));
    let mut safety = section(&mut table, "safety")?;
    safety.insert(
        "post_processor".into(),
        toml::Value::String(config.post_processor.clone()),
    );
    table.insert("safety".into(), toml::Value::Table(safety));
    Ok(toml::to_string(&table)?)
}

impl PipelinePlanner {
    /// Checks the binaries, the model and the config; starts nothing (each scenario's
    /// pipeline starts at `reset`).
    pub fn new(config: PipelinePlannerConfig, stats: Arc<Mutex<SilStats>>) -> anyhow::Result<Self> {
        let bin_dir = match &config.bin_dir {
            Some(d) => d.clone(),
            None => match std::env::var_os("EMOE_BIN_DIR") {
                Some(d) => PathBuf::from(d),
                None => std::env::current_exe()?
                    .parent()
                    .map(Path::to_path_buf)
                    .context("the directory of this executable")?,
            },
        };
        let bins = launcher::StageBinaries::find(Some(&bin_dir))?;
        let launcher_path = bins.path("launcher");
        if !launcher_path.is_file() {
            bail!(
                "{} not found: `cargo build --release -p launcher` (or point EMOE_BIN_DIR at it)",
                launcher_path.display()
            );
        }
        if !config.model.is_file() {
            bail!(
                "model {} does not exist: `bash scripts/setup.sh` installs the trained default",
                config.model.display()
            );
        }
        let model = config.model.canonicalize()?;
        let config_text = session_config(&config)?;
        Ok(Self {
            spec: SessionSpec {
                launcher: launcher_path,
                bin_dir: bins.dir.canonicalize()?,
                config_text,
                model,
                deadline_ms: config.deadline_ms,
                stop_timeout: config.stop_timeout,
                keep_dir: config.keep_session_dirs,
            },
            config,
            session: None,
            session_error: None,
            inputs: Some(StepInputs::new()),
            frame_config: FrameBuilderConfig::default(),
            history: Vec::with_capacity(T_H),
            sequence: 0,
            trajectory: Trajectory::default(),
            stats,
        })
    }

    fn stats(&self) -> std::sync::MutexGuard<'_, SilStats> {
        self.stats.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Stops the current scenario's pipeline (if any) and starts one for `world`.
    fn restart(&mut self, world: &World) {
        if let Some(old) = self.session.take() {
            let t0 = Instant::now();
            drop(old);
            self.stats().stop_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        self.session_error = None;
        self.sequence = 0;
        let started = Session::start(&self.spec, &world.scenario)
            .map_err(|e| format!("{e:#}"))
            .and_then(|s| s.wait_ready().map(|startup| (s, startup)));
        match started {
            Ok((s, startup)) => {
                let mut st = self.stats();
                st.sessions += 1;
                st.startup_ms.push(startup.as_secs_f64() * 1e3);
                drop(st);
                self.session = Some(s);
            }
            Err(e) => {
                let mut st = self.stats();
                st.sessions += 1;
                st.failed_sessions += 1;
                drop(st);
                tracing::error!(scenario = %world.scenario.id, "pipeline did not start: {e}");
                self.session_error = Some(e);
            }
        }
    }

    fn step(&mut self, input: &PlannerInput<'_>) -> Result<(), String> {
        let world = input.world;
        if self
            .session
            .as_ref()
            .is_none_or(|s| s.scenario_id != world.scenario.id)
            && self.session_error.is_none()
        {
            self.restart(world);
        }
        if let Some(e) = &self.session_error {
            return Err(format!("no pipeline for {}: {e}", world.scenario.id));
        }
        let Some(session) = &self.session else {
            return Err("no pipeline".into());
        };
        let mut inputs = self
            .inputs
            .take()
            .ok_or("the inputs' box was lost in a failed step")?;
        self.history.clear();
        let from = input.ego_history.len().saturating_sub(T_H);
        self.history.extend(
            input.ego_history[from..]
                .iter()
                .map(|e| logged_point_state(e, input.params)),
        );
        let d = derive_ego_dynamics(&self.history, world.dt_s, &self.frame_config)
            .map_err(|e| format!("ego at step {}: {e}", input.step))?;
        let now = self.history[self.history.len() - 1];
        let time_us = step_time_us(input.step, world.dt_s);
        self.sequence += 1;
        let ego = world.scenario.ego();
        inputs.ego = EgoStatus {
            contract_hash: contract_hash(),
            sequence: self.sequence,
            timestamp_us: time_us,
            x_m: now.x,
            y_m: now.y,
            heading_rad: now.heading,
            vx_mps: now.vx,
            vy_mps: now.vy,
            ax_mps2: d.ax_mps2,
            ay_mps2: d.ay_mps2,
            yaw_rate_radps: d.yaw_rate_radps,
            steering_rad: d.steering_rad,
            length_m: ego.length_m,
            width_m: ego.width_m,
        };
        logged_object_list(
            &world.scenario,
            input.step,
            time_us,
            self.sequence,
            &mut inputs.objects,
        );
        let t0 = Instant::now();
        match session.step(inputs, self.config.step_timeout) {
            Ok((plan, inputs)) => {
                let ms = t0.elapsed().as_secs_f64() * 1e3;
                self.inputs = Some(inputs);
                safe_to_trajectory(&plan, input.params, world.dt_s, &mut self.trajectory);
                let mut st = self.stats();
                st.steps += 1;
                st.fallback_steps += u64::from(plan.candidate_index < 0);
                st.step_ms.push(ms);
                Ok(())
            }
            Err(e) => {
                // a pipeline that failed once serves this scenario no more
                self.session = None;
                self.session_error = Some(e.clone());
                self.inputs = Some(StepInputs::new());
                Err(e)
            }
        }
    }
}

impl Planner for PipelinePlanner {
    fn name(&self) -> &str {
        &self.config.name
    }

    fn reset(&mut self, world: &World) {
        self.restart(world);
    }

    fn plan(&mut self, input: &PlannerInput<'_>) -> Result<Plan, PlanError> {
        match self.step(input) {
            Ok(()) => Ok(Plan {
                trajectory: self.trajectory.clone(),
                candidates: Vec::new(),
                reference: Vec::new(),
            }),
            Err(e) => {
                self.stats().failed_steps += 1;
                Err(PlanError::Failed(e))
            }
        }
    }
}
