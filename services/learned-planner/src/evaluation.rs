//! Closed-loop evaluation of rule-based and learned planners over a scenario set, on sim's
//! library: `sim::run_one` simulates and scores each (scenario, planner), `sim::summarize` and
//! `sim::to_markdown` make the tables, `sim::render_run` the pictures. What is added here is the
//! driver that keeps one loaded model per worker thread (loading an ONNX model costs more than
//! simulating a short scenario) instead of building planners by name per scenario.

use crate::planner::{EmoeCounters, EmoePlanner, EmoePlannerConfig, EmoePlannerError};
use scenario::Scenario;
use sim::{
    MetricConfig, Planner, RenderConfig, RunRecord, SimConfig, World, default_snapshot, planners,
    render_run, render_title, run_one,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Makes one planner of a [`PlannerSpec::Custom`] (one per worker thread), or says why not.
pub type PlannerFactory = dyn Fn() -> Result<Box<dyn Planner>, String> + Send + Sync;

/// A planner built outside this crate (the EMoE pipeline through its processes, in `sil`):
/// one instance per worker thread from `make`, reused across scenarios like [`PlannerSpec::Emoe`].
#[derive(Clone)]
pub struct CustomPlanner {
    pub name: String,
    pub make: Arc<PlannerFactory>,
}

impl core::fmt::Debug for CustomPlanner {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("CustomPlanner")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl PartialEq for CustomPlanner {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name && Arc::ptr_eq(&self.make, &other.make)
    }
}

/// A planner to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub enum PlannerSpec {
    /// One of `sim::planners::BASELINES`, built fresh per scenario as `sim eval` does.
    Baseline(String),
    /// The EMoE network; one instance per worker thread, reused across scenarios (boxed: the
    /// config carries the whole safety tuning).
    Emoe(Box<EmoePlannerConfig>),
    /// Any other planner; one instance per worker thread, reused across scenarios.
    Custom(CustomPlanner),
}

impl PlannerSpec {
    pub fn name(&self) -> &str {
        match self {
            PlannerSpec::Baseline(n) => n,
            PlannerSpec::Emoe(c) => &c.name,
            PlannerSpec::Custom(c) => &c.name,
        }
    }
}

/// How to run the set.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EvalOptions {
    /// Worker threads (scenarios run in parallel, planners of one scenario in sequence).
    pub threads: usize,
    pub reactive_agents: bool,
    /// Render the first this many scenarios reached of each scene type.
    pub render_per_type: usize,
    /// Planners drawn in renders (all when empty).
    pub render_planners: Vec<String>,
    /// Where the PNGs go (`{scenario}__{planner}.png`); no renders when `None`.
    pub render_dir: Option<PathBuf>,
    pub render: RenderConfig,
    /// Where each run's drive is written (`{scenario}__{planner}.json`: the simulated ego and
    /// the logged one, step by step, see [`DriveTrace`]); none when `None`.
    pub trace_dir: Option<PathBuf>,
}

/// One run's drive, step by step from the first simulated step: what `--trace-dir` writes, to
/// see where a planner falls behind the log (progress) or brakes (comfort).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DriveTrace {
    pub scenario_id: String,
    pub scene_type: String,
    pub planner: String,
    pub dt_s: f64,
    /// Scenario step of the first entry.
    pub start_step: usize,
    /// The simulated ego (rear axle): x, y, heading, speed, longitudinal acceleration.
    pub ego: Vec<[f64; 5]>,
    /// The logged ego (box centre) at the same steps: x, y, heading, speed; `None` where the
    /// log has no state.
    pub logged: Vec<Option<[f64; 4]>>,
}

impl DriveTrace {
    /// The trace of `result`'s drive of `world`.
    pub fn of(world: &World, planner: &str, result: &sim::SimResult) -> Self {
        let h = &result.history;
        DriveTrace {
            scenario_id: world.scenario.id.clone(),
            scene_type: world.scene_type.clone(),
            planner: planner.to_string(),
            dt_s: h.dt_s,
            start_step: h.start_step,
            ego: h
                .ego
                .iter()
                .map(|e| {
                    [
                        e.pose.x_m,
                        e.pose.y_m,
                        e.pose.heading_rad,
                        e.speed_mps,
                        e.accel_mps2,
                    ]
                })
                .collect(),
            logged: (0..h.ego.len())
                .map(|i| {
                    world
                        .ego_log
                        .state(h.start_step + i)
                        .map(|s| [s.x_m, s.y_m, s.heading_rad, s.speed_mps()])
                })
                .collect(),
        }
    }
}

/// Time spent in one planner's simulations (planner, tracker, bicycle, scoring).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct SpeedRow {
    pub planner: String,
    pub runs: usize,
    pub simulated_s: f64,
    /// Sum over the worker threads of the wall time of this planner's runs.
    pub wall_s: f64,
    /// `simulated_s / wall_s`: scenario-seconds per wall-second of one worker thread.
    pub scenario_s_per_wall_s: f64,
    /// CPU time of the worker threads during those runs (ONNX Runtime with one intra-op thread
    /// runs on the caller's thread); NaN where /proc does not say.
    pub cpu_s: f64,
    /// `simulated_s / cpu_s`: what one dedicated core gives.
    pub scenario_s_per_cpu_s: f64,
}

/// CPU time (user + system) of the calling thread, seconds, from /proc; `None` elsewhere.
fn thread_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // the fields after the command name, which is in parentheses and may hold spaces
    let rest = stat.rsplit_once(')')?.1;
    let mut fields = rest.split_whitespace().skip(11);
    let utime: f64 = fields.next()?.parse().ok()?;
    let stime: f64 = fields.next()?.parse().ok()?;
    // Linux reports clock ticks of 1/100 s (USER_HZ) here
    Some((utime + stime) / 100.0)
}

/// A learned planner's model and what it did, summed over the workers.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct LearnedReport {
    pub planner: String,
    pub model_path: String,
    pub model_version: String,
    pub post_processor: String,
    pub steps: u64,
    pub candidate_steps: u64,
    pub fallback_steps: u64,
    pub error_steps: u64,
    /// Steps per published status: candidate, last valid, stop, emergency stop.
    pub status_steps: [u64; 4],
    /// Why plans were what they were: "reason: steps" for each reason bit seen.
    pub reasons: String,
    /// Mean ONNX Runtime call, milliseconds.
    pub mean_ort_ms: f64,
}

/// A rendered picture.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RenderedRun {
    pub scenario_id: String,
    pub scene_type: String,
    pub planner: String,
    pub file: PathBuf,
    pub bytes: usize,
}

/// Everything one evaluation produced.
#[derive(Debug, Clone, Default)]
pub struct EvalOutcome {
    /// In file order, then planner order.
    pub records: Vec<RunRecord>,
    /// "path: why" for scenarios that could not be loaded or simulated.
    pub skipped: Vec<String>,
    pub speed: Vec<SpeedRow>,
    pub learned: Vec<LearnedReport>,
    pub renders: Vec<RenderedRun>,
    pub wall_s: f64,
}

/// Why an evaluation could not run at all.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("unknown planner {0:?}; known: {known}", known = planners::BASELINES.join(", "))]
    UnknownPlanner(String),
    // the cause is in the message, not in `source()`, so a chain prints it once
    #[error("planner {name}: {error}")]
    Learned {
        name: String,
        error: EmoePlannerError,
    },
    #[error("planner {name}: {reason}")]
    Custom { name: String, reason: String },
    #[error("reading {path}: {reason}")]
    Io { path: String, reason: String },
    #[error("no scenario files in {0}")]
    NoScenarios(String),
}

/// Scenario files (.json, .bin, .bincode) among `inputs`, directories listed in name order.
pub fn scenario_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, EvalError> {
    let files = scenario::scenario_files(inputs).map_err(|e| EvalError::Io {
        path: format!("{inputs:?}"),
        reason: e.to_string(),
    })?;
    if files.is_empty() {
        return Err(EvalError::NoScenarios(format!("{inputs:?}")));
    }
    Ok(files)
}

fn load_world(path: &Path) -> Result<World, String> {
    let scenario = Scenario::load(path).map_err(|e| format!("loading: {e}"))?;
    World::new(scenario).map_err(|e| format!("preparing: {e}"))
}

/// A file-name-safe version of `s`.
pub fn safe_name(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The report file `PREFIX.ext` of an output prefix (`--out`): the extension is appended, so a
/// prefix with a dot in its name (`runs/pw0.5-dev`) keeps it; a prefix already ending in `.md`
/// or `.json` has that ending replaced.
pub fn report_path(prefix: &Path, ext: &str) -> PathBuf {
    let stem = match prefix.extension().and_then(|e| e.to_str()) {
        Some("md" | "json") => prefix.with_extension(""),
        _ => prefix.to_path_buf(),
    };
    let mut s = stem.into_os_string();
    s.push(".");
    s.push(ext);
    PathBuf::from(s)
}

/// The planners one worker owns: learned ones loaded once, baselines made per scenario.
enum Slot {
    Baseline(String),
    Learned(Box<EmoePlanner>),
    Custom(Box<dyn Planner>),
}

struct WorkerResult {
    runs: Vec<(usize, Vec<RunRecord>)>,
    skipped: Vec<(usize, String)>,
    wall_by_planner: Vec<f64>,
    cpu_by_planner: Vec<f64>,
    renders: Vec<RenderedRun>,
    learned: Vec<(usize, EmoeCounters, String)>,
}

/// Checks every name and loads each learned planner once, so a missing model fails before any
/// scenario runs.
pub fn check_specs(specs: &[PlannerSpec]) -> Result<(), EvalError> {
    for s in specs {
        match s {
            PlannerSpec::Baseline(n) if planners::baseline(n).is_none() => {
                return Err(EvalError::UnknownPlanner(n.clone()));
            }
            PlannerSpec::Baseline(_) => {}
            PlannerSpec::Emoe(c) => {
                EmoePlanner::new((**c).clone()).map_err(|error| EvalError::Learned {
                    name: c.name.clone(),
                    error,
                })?;
            }
            PlannerSpec::Custom(c) => {
                (c.make)().map_err(|reason| EvalError::Custom {
                    name: c.name.clone(),
                    reason,
                })?;
            }
        }
    }
    Ok(())
}

fn build_slots(specs: &[PlannerSpec]) -> Result<Vec<Slot>, EvalError> {
    specs
        .iter()
        .map(|s| match s {
            PlannerSpec::Baseline(n) => Ok(Slot::Baseline(n.clone())),
            PlannerSpec::Emoe(c) => EmoePlanner::new((**c).clone())
                .map(|p| Slot::Learned(Box::new(p)))
                .map_err(|error| EvalError::Learned {
                    name: c.name.clone(),
                    error,
                }),
            PlannerSpec::Custom(c) => {
                (c.make)()
                    .map(Slot::Custom)
                    .map_err(|reason| EvalError::Custom {
                        name: c.name.clone(),
                        reason,
                    })
            }
        })
        .collect()
}

/// Runs every planner on every scenario of `files` in closed loop and scores it.
pub fn evaluate_set(
    specs: &[PlannerSpec],
    files: &[PathBuf],
    options: &EvalOptions,
) -> Result<EvalOutcome, EvalError> {
    check_specs(specs)?;
    for dir in [&options.render_dir, &options.trace_dir]
        .into_iter()
        .flatten()
    {
        std::fs::create_dir_all(dir).map_err(|e| EvalError::Io {
            path: dir.display().to_string(),
            reason: e.to_string(),
        })?;
    }
    let metrics = MetricConfig::default();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    // scene type -> renders claimed so far
    let claimed: Mutex<BTreeMap<String, usize>> = Mutex::new(BTreeMap::new());
    let started = Instant::now();
    let threads = options.threads.max(1).min(files.len().max(1));
    // indicatif draws only on a terminal: logs of batch runs keep the periodic line below
    let bar = indicatif::ProgressBar::new(files.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} scenarios {elapsed} (eta {eta}) {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let results: Vec<Result<WorkerResult, EvalError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut slots = build_slots(specs)?;
                    let mut out = WorkerResult {
                        runs: Vec::new(),
                        skipped: Vec::new(),
                        wall_by_planner: vec![0.0; specs.len()],
                        cpu_by_planner: vec![0.0; specs.len()],
                        renders: Vec::new(),
                        learned: Vec::new(),
                    };
                    loop {
                        let index = next.fetch_add(1, Ordering::Relaxed);
                        let Some(path) = files.get(index) else { break };
                        match run_scenario(path, &mut slots, options, &metrics, &claimed, &mut out)
                        {
                            Ok(records) => out.runs.push((index, records)),
                            Err(e) => {
                                tracing::warn!("skipped {}: {e}", path.display());
                                out.skipped
                                    .push((index, format!("{}: {e}", path.display())));
                            }
                        }
                        bar.inc(1);
                        bar.set_message(
                            path.file_stem()
                                .map(|n| n.to_string_lossy().into_owned())
                                .unwrap_or_default(),
                        );
                        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                        if n.is_multiple_of(10) || n == files.len() {
                            tracing::info!(
                                "{n}/{} scenarios, {:.0} s",
                                files.len(),
                                started.elapsed().as_secs_f64()
                            );
                        }
                    }
                    for (k, slot) in slots.iter().enumerate() {
                        if let Slot::Learned(p) = slot {
                            out.learned
                                .push((k, p.counters(), p.model_version().to_string()));
                        }
                    }
                    Ok(out)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| match h.join() {
                Ok(r) => r,
                Err(_) => Err(EvalError::Io {
                    path: "worker thread".into(),
                    reason: "panicked".into(),
                }),
            })
            .collect()
    });
    bar.finish_and_clear();
    let mut runs = Vec::new();
    let mut skipped = Vec::new();
    let mut wall = vec![0.0; specs.len()];
    let mut cpu = vec![0.0; specs.len()];
    let mut renders = Vec::new();
    let mut counters: Vec<(EmoeCounters, String)> =
        vec![(EmoeCounters::default(), String::new()); specs.len()];
    for r in results {
        let r = r?;
        runs.extend(r.runs);
        skipped.extend(r.skipped);
        renders.extend(r.renders);
        for (k, w) in r.wall_by_planner.iter().enumerate() {
            wall[k] += w;
        }
        for (k, c) in r.cpu_by_planner.iter().enumerate() {
            cpu[k] += c;
        }
        for (k, c, version) in r.learned {
            let acc = &mut counters[k];
            acc.0.add(&c);
            acc.1 = version;
        }
    }
    runs.sort_by_key(|(i, _)| *i);
    skipped.sort_by_key(|(i, _)| *i);
    renders.sort_by(|a, b| {
        (&a.scene_type, &a.scenario_id, &a.planner).cmp(&(
            &b.scene_type,
            &b.scenario_id,
            &b.planner,
        ))
    });
    let records: Vec<RunRecord> = runs.into_iter().flat_map(|(_, r)| r).collect();
    let speed = specs
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let mine = records.iter().filter(|r| r.planner == s.name());
            let (runs, simulated_s) = mine.fold((0, 0.0), |(n, t), r| (n + 1, t + r.simulated_s));
            SpeedRow {
                planner: s.name().to_string(),
                runs,
                simulated_s,
                wall_s: wall[k],
                scenario_s_per_wall_s: simulated_s / wall[k].max(1e-9),
                cpu_s: cpu[k],
                scenario_s_per_cpu_s: simulated_s / cpu[k].max(1e-9),
            }
        })
        .collect();
    let learned = specs
        .iter()
        .enumerate()
        .filter_map(|(k, s)| match s {
            PlannerSpec::Emoe(c) => {
                let (n, version) = &counters[k];
                Some(LearnedReport {
                    planner: c.name.clone(),
                    model_path: c.model_path.display().to_string(),
                    model_version: version.clone(),
                    post_processor: c.post_processor.clone(),
                    steps: n.steps,
                    candidate_steps: n.candidates,
                    fallback_steps: n.fallbacks,
                    error_steps: n.errors,
                    status_steps: n.status_steps,
                    reasons: n.reasons_text(),
                    mean_ort_ms: n.ort_us as f64 / 1000.0 / (n.steps.max(1) as f64),
                })
            }
            PlannerSpec::Baseline(_) | PlannerSpec::Custom(_) => None,
        })
        .collect();
    Ok(EvalOutcome {
        records,
        skipped: skipped.into_iter().map(|(_, s)| s).collect(),
        speed,
        learned,
        renders,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// Every planner on one scenario, rendering it when its scene type still wants a picture.
fn run_scenario(
    path: &Path,
    slots: &mut [Slot],
    options: &EvalOptions,
    metrics: &MetricConfig,
    claimed: &Mutex<BTreeMap<String, usize>>,
    out: &mut WorkerResult,
) -> Result<Vec<RunRecord>, String> {
    let world = load_world(path)?;
    let render = options.render_dir.is_some() && options.render_per_type > 0 && {
        let mut c = claimed.lock().unwrap_or_else(|e| e.into_inner());
        let n = c.entry(world.scene_type.clone()).or_insert(0);
        *n += 1;
        *n <= options.render_per_type
    };
    let mut records = Vec::with_capacity(slots.len());
    for (k, slot) in slots.iter_mut().enumerate() {
        let mut fresh;
        let planner: &mut dyn Planner = match slot {
            Slot::Baseline(name) => {
                fresh =
                    planners::baseline(name).ok_or_else(|| format!("unknown planner {name}"))?;
                fresh.as_mut()
            }
            Slot::Learned(p) => p.as_mut(),
            Slot::Custom(p) => p.as_mut(),
        };
        let name = planner.name().to_string();
        let draw = render
            && (options.render_planners.is_empty() || options.render_planners.contains(&name));
        let sim_cfg = SimConfig {
            reactive_agents: options.reactive_agents,
            record_plans: draw,
            ..SimConfig::default()
        };
        let t0 = Instant::now();
        let cpu0 = thread_cpu_s();
        let (record, result) = run_one(&world, planner, &sim_cfg, metrics)
            .map_err(|e| format!("simulating with {name}: {e}"))?;
        out.wall_by_planner[k] += t0.elapsed().as_secs_f64();
        out.cpu_by_planner[k] += match (cpu0, thread_cpu_s()) {
            (Some(a), Some(b)) => b - a,
            _ => f64::NAN,
        };
        if let Some(dir) = &options.trace_dir {
            let trace = DriveTrace::of(&world, &name, &result);
            let file = dir.join(format!("{}__{}.json", safe_name(&world.scenario.id), name));
            let text = serde_json::to_string(&trace).map_err(|e| format!("tracing {name}: {e}"))?;
            std::fs::write(&file, text).map_err(|e| format!("writing {}: {e}", file.display()))?;
        }
        if draw && let Some(dir) = &options.render_dir {
            let snap = default_snapshot(&result, &record.report);
            let title = render_title(&world, &name, record.report.score);
            let png = render_run(
                &world,
                &result,
                snap,
                &sim_cfg.params,
                &options.render,
                &title,
            )
            .map_err(|e| format!("rendering {name}: {e}"))?;
            let file = dir.join(format!("{}__{}.png", safe_name(&world.scenario.id), name));
            std::fs::write(&file, &png).map_err(|e| format!("writing {}: {e}", file.display()))?;
            out.renders.push(RenderedRun {
                scenario_id: world.scenario.id.clone(),
                scene_type: world.scene_type.clone(),
                planner: name,
                file,
                bytes: png.len(),
            });
        }
        records.push(record);
    }
    Ok(records)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_report_path_appends_its_extension_to_the_whole_prefix() {
        let at = |p: &str| report_path(Path::new(p), "md");
        assert_eq!(at("out/pw0.5-dev140"), PathBuf::from("out/pw0.5-dev140.md"));
        assert_eq!(at("out/report"), PathBuf::from("out/report.md"));
        assert_eq!(at("out/report.json"), PathBuf::from("out/report.md"));
    }
}
