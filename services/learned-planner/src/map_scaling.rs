//! The `map-scaling` benchmark: what a map's size costs the adapter's start-up (map load and
//! frame-builder preparation), a frame build, a tensorize and one closed-loop step of the EMoE
//! planner. A benchmark, not a test: it reports times and asserts nothing about them.

use crate::planner::{EmoePlanner, EmoePlannerError};
use ipc_types::{FeatureTensors, PerceptionFrame, T_H, Zeroable};
use perception_adapter::{FrameBuilder, FrameBuilderConfig};
use scenario::Scenario;
use serde::{Deserialize, Serialize};
use sim::{Plan, PlanError, Planner, PlannerInput, SimConfig, World};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;
use tensorizer::{Tensorizer, TensorizerConfig};

/// How much of each measurement to repeat.
#[derive(Debug, Clone, PartialEq)]
pub struct MapScalingOptions {
    /// Start-ups (load + builder) timed; the median is reported.
    pub startup_reps: usize,
    /// Frames built and tensorized (consecutive steps from the first with a full history).
    pub frames: usize,
    /// Closed-loop steps simulated at the end of the log.
    pub steps: usize,
    /// Maps with more lanes than this skip the closed loop (the original code needed minutes a
    /// step there); `None`: no limit.
    pub closed_loop_max_lanes: Option<usize>,
}

impl Default for MapScalingOptions {
    fn default() -> Self {
        MapScalingOptions {
            startup_reps: 3,
            frames: 50,
            steps: 40,
            closed_loop_max_lanes: None,
        }
    }
}

/// One map's figures, milliseconds (medians unless said otherwise).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MapScalingRow {
    pub map: String,
    pub lanes: usize,
    /// `Scenario::load` of the JSON file.
    pub load_ms: f64,
    /// `FrameBuilder::new` (validation, route, lane graph and indexes, resampling).
    pub builder_ms: f64,
    /// Load + builder: the adapter's start-up.
    pub startup_ms: f64,
    /// `FrameBuilder::build_logged`, median and largest over the frames.
    pub frame_ms: f64,
    pub frame_max_ms: f64,
    /// `Tensorizer::tensorize` of the same frames.
    pub tensorize_ms: f64,
    pub frames: usize,
    /// `sim::World::new` (the simulator's own per-map preparation).
    pub world_ms: Option<f64>,
    /// One closed-loop step: the simulator's wall time over the steps, less the planner's
    /// per-scenario `reset`, per step.
    pub step_ms: Option<f64>,
    /// Of which outside ONNX Runtime (the planner's ONNX Runtime time taken off).
    pub step_outside_ort_ms: Option<f64>,
    /// The planner's `reset` (its per-scenario preparation), once per scenario.
    pub reset_ms: Option<f64>,
    pub steps: usize,
}

/// Why the benchmark could not run.
#[derive(Debug, thiserror::Error)]
pub enum MapScalingError {
    #[error("{0}")]
    Io(String),
    #[error("{0}")]
    Scenario(String),
    #[error("frame builder: {0}")]
    Frames(String),
    #[error(transparent)]
    Planner(#[from] EmoePlannerError),
    #[error("closed loop: {0}")]
    Sim(String),
}

fn ms(from: Instant) -> f64 {
    from.elapsed().as_secs_f64() * 1e3
}

/// The nearest-rank median (`ipc_types::latency`), NaN for no samples.
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    ipc_types::latency::nearest_rank(v, 0.5).unwrap_or(f64::NAN)
}

/// Times every `plan` and the `reset` of the planner it wraps.
struct Timed<'p> {
    inner: &'p mut EmoePlanner,
    reset_ms: f64,
    plans: usize,
}

impl Planner for Timed<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn reset(&mut self, world: &World) {
        let t = Instant::now();
        self.inner.reset(world);
        self.reset_ms += ms(t);
    }
    fn plan(&mut self, input: &PlannerInput<'_>) -> Result<Plan, PlanError> {
        self.plans += 1;
        self.inner.plan(input)
    }
}

/// Measures one map stored at `path` (JSON or its bincode twin).
pub fn measure_map(
    name: &str,
    path: &Path,
    options: &MapScalingOptions,
    planner: Option<&mut EmoePlanner>,
) -> Result<MapScalingRow, MapScalingError> {
    let mut row = MapScalingRow {
        map: name.to_string(),
        ..MapScalingRow::default()
    };
    let (mut loads, mut builds) = (Vec::new(), Vec::new());
    let mut scenario = None;
    for _ in 0..options.startup_reps.max(1) {
        let t = Instant::now();
        let s = Scenario::load(path).map_err(|e| MapScalingError::Scenario(e.to_string()))?;
        loads.push(ms(t));
        let t = Instant::now();
        let builder = FrameBuilder::new(&s, FrameBuilderConfig::default())
            .map_err(|e| MapScalingError::Frames(e.to_string()))?;
        builds.push(ms(t));
        drop(builder);
        scenario = Some(s);
    }
    let Some(scenario) = scenario else {
        unreachable!("at least one start-up runs")
    };
    row.lanes = scenario.lanes.len();
    let starts: Vec<f64> = loads.iter().zip(&builds).map(|(a, b)| a + b).collect();
    row.load_ms = median(&mut loads);
    row.builder_ms = median(&mut builds);
    row.startup_ms = median(&mut starts.clone());

    let mut builder = FrameBuilder::new(&scenario, FrameBuilderConfig::default())
        .map_err(|e| MapScalingError::Frames(e.to_string()))?;
    let mut tensorizer = Tensorizer::new(TensorizerConfig::default());
    let mut frame = PerceptionFrame::boxed_zeroed();
    let mut features = FeatureTensors::boxed_zeroed();
    let ego = scenario.ego();
    let (mut frames, mut tensorize) = (Vec::new(), Vec::new());
    for t in (T_H - 1..scenario.num_steps)
        .filter(|&t| ego.is_valid(t))
        .take(options.frames)
    {
        let s = Instant::now();
        builder
            .build_logged(t, t as u64 + 1, &mut frame)
            .map_err(|e| MapScalingError::Frames(format!("step {t}: {e}")))?;
        frames.push(ms(s));
        let s = Instant::now();
        tensorizer
            .tensorize(&frame, &mut features)
            .map_err(|e| MapScalingError::Frames(format!("tensorize step {t}: {e}")))?;
        tensorize.push(ms(s));
    }
    drop(builder);
    row.frames = frames.len();
    row.frame_max_ms = frames.iter().copied().fold(0.0, f64::max);
    row.frame_ms = median(&mut frames);
    row.tensorize_ms = median(&mut tensorize);

    let skip = options
        .closed_loop_max_lanes
        .is_some_and(|max| row.lanes > max);
    if let (Some(planner), false) = (planner, skip) {
        let t = Instant::now();
        let world = World::new(scenario).map_err(|e| MapScalingError::Sim(e.to_string()))?;
        row.world_ms = Some(ms(t));
        let cfg = SimConfig {
            start_step: world
                .num_steps
                .saturating_sub(options.steps.max(1) + 1)
                .max(world.first_ego_step),
            ..SimConfig::default()
        };
        let ort_before = planner.counters().ort_us;
        let mut timed = Timed {
            inner: planner,
            reset_ms: 0.0,
            plans: 0,
        };
        let t = Instant::now();
        sim::simulate(&world, &mut timed, &cfg).map_err(|e| MapScalingError::Sim(e.to_string()))?;
        let wall_ms = ms(t);
        let (reset_ms, plans) = (timed.reset_ms, timed.plans.max(1));
        let ort_ms = (planner.counters().ort_us - ort_before) as f64 / 1e3;
        let step = (wall_ms - reset_ms) / plans as f64;
        row.step_ms = Some(step);
        row.step_outside_ort_ms = Some(step - ort_ms / plans as f64);
        row.reset_ms = Some(reset_ms);
        row.steps = plans;
    }
    Ok(row)
}

/// Writes `scenario` as JSON to `path` (the benchmark times loading it back).
pub fn write_scenario(scenario: &Scenario, path: &Path) -> Result<(), MapScalingError> {
    let text = serde_json::to_string(scenario).map_err(|e| MapScalingError::Io(e.to_string()))?;
    std::fs::write(path, text).map_err(|e| MapScalingError::Io(format!("{}: {e}", path.display())))
}

/// A run of the benchmark: what ran where, and one row per map.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MapScalingRun {
    pub label: String,
    pub command: String,
    pub machine: String,
    pub commit: String,
    pub rows: Vec<MapScalingRow>,
}

fn cell(v: Option<f64>) -> String {
    match v {
        Some(x) if x.is_finite() => {
            if x >= 100.0 {
                format!("{x:.0}")
            } else if x >= 1.0 {
                format!("{x:.2}")
            } else {
                format!("{x:.3}")
            }
        }
        _ => "-".into(),
    }
}

/// Ratio of the largest synthetic map's figure to the smallest's.
fn growth(rows: &[&MapScalingRow], f: impl Fn(&MapScalingRow) -> Option<f64>) -> String {
    let (Some(first), Some(last)) = (rows.first(), rows.last()) else {
        return "-".into();
    };
    match (f(first), f(last)) {
        (Some(a), Some(b)) if a > 0.0 && b.is_finite() => format!("{:.2}x", b / a),
        _ => "-".into(),
    }
}

/// One run as a markdown table, with the growth from the smallest to the largest generated map.
pub fn run_markdown(run: &MapScalingRun) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "### {}\n", run.label);
    let _ = writeln!(
        s,
        "`{}` at {} on {}\n",
        run.command, run.commit, run.machine
    );
    let _ = writeln!(
        s,
        "| map | lanes | load | builder | start-up | frame (max) | tensorize | sim World::new | planner reset | closed-loop step | of which outside ORT |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in &run.rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} ({}) | {} | {} | {} | {} | {} |",
            r.map,
            r.lanes,
            cell(Some(r.load_ms)),
            cell(Some(r.builder_ms)),
            cell(Some(r.startup_ms)),
            cell(Some(r.frame_ms)),
            cell(Some(r.frame_max_ms)),
            cell(Some(r.tensorize_ms)),
            cell(r.world_ms),
            cell(r.reset_ms),
            cell(r.step_ms),
            cell(r.step_outside_ort_ms),
        );
    }
    let synthetic: Vec<&MapScalingRow> = run
        .rows
        .iter()
        .filter(|r| r.map.starts_with("grid-"))
        .collect();
    if synthetic.len() >= 2 {
        let _ = writeln!(
            s,
            "\nGrowth from {} to {} lanes (generated maps): start-up {}, frame {}, tensorize {}, closed-loop step {}, outside ORT {}.",
            synthetic[0].lanes,
            synthetic[synthetic.len() - 1].lanes,
            growth(&synthetic, |r| Some(r.startup_ms)),
            growth(&synthetic, |r| Some(r.frame_ms)),
            growth(&synthetic, |r| Some(r.tensorize_ms)),
            growth(&synthetic, |r| r.step_ms),
            growth(&synthetic, |r| r.step_outside_ort_ms),
        );
        let (first, last) = (synthetic[0], synthetic[synthetic.len() - 1]);
        let per_frame = |r: &MapScalingRow| r.frame_ms + r.tensorize_ms;
        let frame_growth = per_frame(last) / per_frame(first);
        let verdict = |ok: bool| if ok { "met" } else { "not met" };
        let _ = writeln!(
            s,
            "Targets: per-frame cost (frame + tensorize) grows {frame_growth:.2}x from {} to {} \
             lanes (at most 2x: {}); start-up at {} lanes {:.0} ms (under 1 s: {}).",
            first.lanes,
            last.lanes,
            verdict(frame_growth <= 2.0),
            last.lanes,
            last.startup_ms,
            verdict(last.startup_ms < 1000.0),
        );
    }
    s
}
