//! `eval-planners`: closed-loop CLS-NR of the baselines and the EMoE planner over a scenario set,
//! written as `PREFIX.md` and `PREFIX.json` (sim's tables), with optional PNG renders.
//! A thin shell over `learned_planner::evaluate_set`; `emoe_ipc` is the EMoE pipeline through
//! its four processes (`sil::PipelinePlanner`).

use anyhow::{Context, Result};
use clap::Parser;
use learned_planner::{
    CustomPlanner, DEFAULT_MODEL_PATH, EmoePlannerConfig, EvalOptions, EvalOutcome, PlannerSpec,
    evaluate_set, scenario_files,
};
use sil::{PipelinePlanner, PipelinePlannerConfig, SilStats};
use sim::{MetricConfig, RenderConfig, summarize, to_markdown};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

#[derive(Parser)]
#[command(
    name = "eval-planners",
    about = "Closed-loop nuPlan CLS-NR of rule-based planners and the EMoE network"
)]
struct Cli {
    /// Comma-separated planners: log_replay, idm, pdm_closed, emoe (basic post-processor),
    /// emoe_pp (scoring post-processor), emoe_top1 (the most probable candidate unchecked, a
    /// diagnostic), emoe_ipc (the basic post-processor through the four processes: one
    /// pipeline per scenario, the simulated ego and the logged agents sent as the live feed).
    #[arg(long, default_value = "log_replay,idm,pdm_closed,emoe,emoe_pp")]
    planners: String,
    /// Scenario files or directories of them (.json, .bin).
    #[arg(long, num_args = 1.., required = true)]
    scenarios: Vec<PathBuf>,
    /// Use only the first N scenario files (0: all).
    #[arg(long, default_value_t = 0)]
    limit: usize,
    /// Output prefix: writes PREFIX.md and PREFIX.json (appended, a dot in PREFIX kept).
    #[arg(long)]
    out: PathBuf,
    /// The pipeline config emoe_ipc starts from (its sessions set no adapter warm-up, the
    /// post-processor and --ort-threads).
    #[arg(long, default_value = "config/planner.toml")]
    config: PathBuf,
    /// emoe_ipc's per-frame deadline, ms (simulated time has none: a missed deadline would
    /// publish the fallback instead of the model's plan).
    #[arg(long, default_value_t = 10_000.0)]
    ipc_deadline_ms: f64,
    /// The in-process emoe planners take the safety tuning of --config's [safety] (limits,
    /// stop, scoring; each planner keeps its own post-processor), as the pipeline would. Off:
    /// the library defaults, which the shipped config.toml's [safety] leaves as they are.
    #[arg(long)]
    safety_from_config: bool,
    /// The in-process emoe planners take --config's [tensorizer] (radii, the counts kept), as
    /// the pipeline would. Off: the library defaults.
    #[arg(long)]
    tensorizer_from_config: bool,
    /// The ONNX model of the emoe planners.
    #[arg(long, default_value = DEFAULT_MODEL_PATH)]
    model: PathBuf,
    /// What the table header says about the model (e.g. that it is the untrained export).
    #[arg(long, default_value = "")]
    model_note: String,
    /// libonnxruntime.so (default: ORT_DYLIB_PATH, set by `source scripts/env.sh`).
    #[arg(long)]
    ort_dylib: Option<PathBuf>,
    /// ONNX Runtime intra-op threads per model.
    #[arg(long, default_value_t = 1)]
    ort_threads: usize,
    /// Worker threads (scenarios in parallel; each worker loads its own models).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Drive logged vehicles with IDM along their paths instead of replaying them (the EMoE
    /// planner still sees the logged agents).
    #[arg(long)]
    reactive: bool,
    /// Directory for PNG renders (`{scenario}__{planner}.png`).
    #[arg(long)]
    render_dir: Option<PathBuf>,
    /// Directory for each run's drive, step by step (`{scenario}__{planner}.json`: the
    /// simulated ego and the logged one).
    #[arg(long)]
    trace_dir: Option<PathBuf>,
    /// Render the first N scenarios reached of each scene type.
    #[arg(long, default_value_t = 0)]
    render_per_type: usize,
    /// Comma-separated planners to render (default: all).
    #[arg(long, default_value = "")]
    render_planners: String,
    /// Pixels per metre of the renders (sim's default is 6).
    #[arg(long, default_value_t = 4.0)]
    render_px_per_m: f64,
    /// Largest side of a render, pixels.
    #[arg(long, default_value_t = 900)]
    render_max_px: u32,
    #[arg(long, default_value = "Closed-loop results")]
    title: String,
}

/// The learned planners' names: post-processor basic, scoring, top1.
const LEARNED: [&str; 4] = ["emoe", "emoe_pp", "emoe_top1", "emoe_ipc"];

fn names(list: &str) -> Vec<String> {
    list.split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect()
}

fn spec(
    name: &str,
    cli: &Cli,
    safety: Option<&safety::SafetyConfig>,
    tensorizer: Option<&tensorizer::TensorizerConfig>,
    sil: &Arc<Mutex<SilStats>>,
) -> PlannerSpec {
    let learned = |post: &str| {
        let mut c = EmoePlannerConfig::new(&cli.model);
        if let Some(s) = safety {
            c.safety = s.clone();
        }
        if let Some(t) = tensorizer {
            // FrameBuilder validates every frame it returns (EmoePlannerConfig::new's choice)
            c.tensorizer = tensorizer::TensorizerConfig {
                validate_input: false,
                ..*t
            };
        }
        c.name = name.to_string();
        c.post_processor = post.to_string();
        c.ort_dylib_path = cli.ort_dylib.clone();
        c.intra_threads = cli.ort_threads;
        PlannerSpec::Emoe(Box::new(c))
    };
    match name {
        "emoe" => learned("basic"),
        "emoe_pp" => learned("scoring"),
        "emoe_top1" => learned("top1"),
        "emoe_ipc" => {
            let mut c = PipelinePlannerConfig::new(&cli.model);
            c.name = name.to_string();
            c.config_path = cli.config.clone();
            c.intra_threads = cli.ort_threads;
            c.deadline_ms = cli.ipc_deadline_ms;
            let stats = Arc::clone(sil);
            PlannerSpec::Custom(CustomPlanner {
                name: name.to_string(),
                make: Arc::new(move || {
                    PipelinePlanner::new(c.clone(), Arc::clone(&stats))
                        .map(|p| Box::new(p) as Box<dyn sim::Planner>)
                        .map_err(|e| format!("{e:#}"))
                }),
            })
        }
        other => PlannerSpec::Baseline(other.to_string()),
    }
}

fn relative_to(file: &Path, dir: &Path) -> String {
    // links in the markdown are relative to the markdown's folder when they can be
    let f = file.canonicalize().unwrap_or_else(|_| file.to_path_buf());
    let d = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    f.strip_prefix(&d)
        .map(|p| p.display().to_string())
        .unwrap_or_else(|_| file.display().to_string())
}

/// emoe_ipc's section: the pipelines and the per-step round trip against the in-process
/// planner's step.
fn sil_markdown(md: &mut String, sil: &SilStats, o: &EvalOutcome) {
    let step = launcher::LatencyStats::of(&sil.step_ms);
    let startup = launcher::LatencyStats::of(&sil.startup_ms);
    let stop = launcher::LatencyStats::of(&sil.stop_ms);
    let _ = writeln!(
        md,
        "\n## Through the processes (emoe_ipc)\n\nOne pipeline per scenario (`launcher run --live \
         --live-trigger ego_status`, four stage processes over iceoryx2); each step publishes the \
         simulated ego as an EgoStatus and the logged agents as an ObjectList and waits for the \
         SafeTrajectory. {} pipelines ({} failed), {} steps answered ({} with a fallback), {} \
         failed steps.\n\n| quantity | n | p50 ms | p95 ms | p99 ms | max ms |\n| --- | ---: | ---: \
         | ---: | ---: | ---: |",
        sil.sessions, sil.failed_sessions, sil.steps, sil.fallback_steps, sil.failed_steps
    );
    for (name, s) in [
        ("step round trip (inputs out, plan back)", step),
        ("pipeline start-up", startup),
        ("pipeline stop", stop),
    ] {
        if let Some(s) = s {
            let _ = writeln!(
                md,
                "| {name} | {} | {:.2} | {:.2} | {:.2} | {:.2} |",
                s.n, s.p50_ms, s.p95_ms, s.p99_ms, s.max_ms
            );
        }
    }
    let wall_ms = |name: &str| {
        o.speed
            .iter()
            .find(|r| r.planner == name)
            .map(|r| r.wall_s * 1e3)
    };
    let steps: u64 = o
        .learned
        .iter()
        .filter(|l| l.planner == "emoe")
        .map(|l| l.steps)
        .sum();
    if let (Some(inproc_ms), Some(ipc_ms), true) = (
        wall_ms("emoe"),
        wall_ms("emoe_ipc"),
        steps > 0 && sil.steps > 0,
    ) {
        let startups: f64 = sil.startup_ms.iter().sum();
        let stops: f64 = sil.stop_ms.iter().sum();
        let inproc = inproc_ms / steps as f64;
        let ipc = (ipc_ms - startups - stops) / sil.steps as f64;
        let _ = writeln!(
            md,
            "\nPer step (each planner's simulation wall time per step, tracker, bicycle and \
             scoring included; for `emoe_ipc` without its pipelines' start-ups, {startups:.0} ms, \
             and stops, {stops:.0} ms): {ipc:.2} ms through the processes against {inproc:.2} ms \
             in process. The processes and the hops cost {:.2} ms a step ({:+.1} %).",
            ipc - inproc,
            (ipc / inproc - 1.0) * 100.0
        );
    }
}

fn markdown(cli: &Cli, planners: &[String], files: usize, o: &EvalOutcome) -> String {
    let summary = summarize(&o.records, planners);
    let mut md = String::new();
    let mut table = to_markdown(&cli.title, &summary, &o.records, planners);
    // the model note goes right under the title
    let mut head = String::new();
    for l in &o.learned {
        let _ = writeln!(
            head,
            "**{}**: model `{}` ({}), post-processor `{}`.",
            l.planner, l.model_version, l.model_path, l.post_processor
        );
    }
    if !cli.model_note.is_empty() {
        let _ = writeln!(head, "\n**Model note: {}**", cli.model_note);
    }
    if !head.is_empty() {
        let at = table.find("\n\n").map(|i| i + 2).unwrap_or(0);
        table.insert_str(at, &format!("{head}\n"));
    }
    md.push_str(&table);
    let _ = writeln!(
        md,
        "\n## Closed-loop speed\n\nWall time of each planner's simulations (planner + LQR tracker + \
         bicycle + CLS-NR scoring, scenario loading excluded), summed over {} worker thread(s) on a \
         shared machine, so the wall-clock rate is a lower bound; the CPU-time rate (the worker \
         threads' own CPU time; ONNX Runtime runs on the caller's thread with one intra-op thread) \
         is what one dedicated core gives.\n\n| planner | runs | simulated s | wall s | CPU s | \
         scenario-s per wall-s (1 thread) | scenario-s per CPU-s |\n\
         | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
        cli.threads.max(1)
    );
    for s in &o.speed {
        let _ = writeln!(
            md,
            "| {} | {} | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} |",
            s.planner,
            s.runs,
            s.simulated_s,
            s.wall_s,
            s.cpu_s,
            s.scenario_s_per_wall_s,
            s.scenario_s_per_cpu_s
        );
    }
    if !o.learned.is_empty() {
        let _ = writeln!(
            md,
            "\n## Learned planners\n\nWhat the safety supervisor published at each step: a model \
             candidate, or its fallback (the last safe plan shifted in time, a comfortable stop, an \
             emergency stop), and the reason bits it recorded (a candidate refused by the \
             kinematic checks sets `kinematic_limit`).\n\n| planner | steps | model candidate | last valid | stop | \
             emergency stop | stage error | reasons (steps) | mean ORT ms |\n\
             | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |"
        );
        for l in &o.learned {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {:.1} |",
                l.planner,
                l.steps,
                l.status_steps[0],
                l.status_steps[1],
                l.status_steps[2],
                l.status_steps[3],
                l.error_steps,
                l.reasons,
                l.mean_ort_ms
            );
        }
    }
    if !o.renders.is_empty() {
        let md_dir = cli
            .out
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let drawn = names(&cli.render_planners);
        let drawn: Vec<String> = if drawn.is_empty() {
            planners.to_vec()
        } else {
            drawn
        };
        let _ = write!(md, "\n## Renders\n\n| scene type | scenario |");
        for p in &drawn {
            let _ = write!(md, " {p} |");
        }
        let _ = write!(md, "\n| --- | --- |");
        for _ in &drawn {
            let _ = write!(md, " --- |");
        }
        let _ = writeln!(md);
        let mut scenes: Vec<(&str, &str)> = o
            .renders
            .iter()
            .map(|r| (r.scene_type.as_str(), r.scenario_id.as_str()))
            .collect();
        scenes.dedup();
        for (scene, id) in scenes {
            let _ = write!(md, "| {scene} | {id} |");
            for p in &drawn {
                match o
                    .renders
                    .iter()
                    .find(|r| r.scenario_id == id && &r.planner == p)
                {
                    Some(r) => {
                        let _ = write!(md, " ![{p}]({}) |", relative_to(&r.file, md_dir));
                    }
                    None => {
                        let _ = write!(md, " - |");
                    }
                }
            }
            let _ = writeln!(md);
        }
    }
    let _ = writeln!(
        md,
        "\n{files} scenarios, {} skipped; agents {}; {} worker thread(s), {} ORT thread(s) per model, {:.1} s wall.",
        o.skipped.len(),
        if cli.reactive {
            "reactive (IDM along logged paths; the EMoE planner sees the logged agents)"
        } else {
            "replayed from the log (non-reactive)"
        },
        cli.threads.max(1),
        cli.ort_threads,
        o.wall_s
    );
    for s in &o.skipped {
        let _ = writeln!(md, "- skipped: {s}");
    }
    let _ = writeln!(
        md,
        "\nCommand: `{}`",
        std::env::args().collect::<Vec<_>>().join(" ")
    );
    md
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,ort=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let planners = names(&cli.planners);
    for n in &planners {
        if !LEARNED.contains(&n.as_str()) && !sim::planners::BASELINES.contains(&n.as_str()) {
            anyhow::bail!(
                "unknown planner {n:?}; known: {}, {}",
                sim::planners::BASELINES.join(", "),
                LEARNED.join(", ")
            );
        }
    }
    let sil = Arc::new(Mutex::new(SilStats::default()));
    // the pipeline config, read once for the tuning the in-process planners take from it
    let config = if cli.safety_from_config || cli.tensorizer_from_config {
        Some(ipc_link::PlannerConfig::load(&cli.config)?)
    } else {
        None
    };
    let safety = match &config {
        Some(config) if cli.safety_from_config => {
            let mut s = safety::safety_config_from_section(&config.safety)
                .with_context(|| format!("{}: [safety]", cli.config.display()))?;
            // the evaluation spreads scenarios over --threads; the stage's own helper threads
            // would only compete with them (its answers are the same on any number)
            s.scoring.threads = 1;
            tracing::info!(config = %cli.config.display(), "emoe planners take this [safety] tuning (scoring on one thread)");
            Some(s)
        }
        _ => None,
    };
    let tensorizer = match &config {
        Some(config) if cli.tensorizer_from_config => {
            let t = tensorizer::TensorizerConfig::from_section(&config.tensorizer)
                .with_context(|| format!("{}: [tensorizer]", cli.config.display()))?;
            tracing::info!(config = %cli.config.display(), "emoe planners take this [tensorizer] tuning");
            Some(t)
        }
        _ => None,
    };
    let specs: Vec<PlannerSpec> = planners
        .iter()
        .map(|n| spec(n, &cli, safety.as_ref(), tensorizer.as_ref(), &sil))
        .collect();
    let mut files = scenario_files(&cli.scenarios)?;
    if cli.limit > 0 {
        files.truncate(cli.limit);
    }
    let options = EvalOptions {
        threads: cli.threads,
        reactive_agents: cli.reactive,
        render_per_type: cli.render_per_type,
        render_planners: names(&cli.render_planners),
        render_dir: cli.render_dir.clone(),
        trace_dir: cli.trace_dir.clone(),
        render: RenderConfig {
            pixels_per_m: cli.render_px_per_m,
            max_side_px: cli.render_max_px,
            ..RenderConfig::default()
        },
    };
    let outcome = evaluate_set(&specs, &files, &options).context("evaluation")?;
    let mut md = markdown(&cli, &planners, files.len(), &outcome);
    let sil = sil.lock().unwrap_or_else(|e| e.into_inner()).clone();
    if planners.iter().any(|p| p == "emoe_ipc") {
        sil_markdown(&mut md, &sil, &outcome);
    }
    let json = serde_json::json!({
        "title": cli.title,
        "model_note": cli.model_note,
        "reactive_agents": cli.reactive,
        "metric_config": MetricConfig::default(),
        "summary": summarize(&outcome.records, &planners),
        "records": outcome.records,
        "skipped": outcome.skipped,
        "speed": outcome.speed,
        "learned": outcome.learned,
        "renders": outcome.renders,
        "wall_s": outcome.wall_s,
        "through_the_processes": sil,
        "command": std::env::args().collect::<Vec<_>>(),
    });
    if let Some(dir) = cli.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let md_path = learned_planner::report_path(&cli.out, "md");
    let json_path = learned_planner::report_path(&cli.out, "json");
    std::fs::write(&md_path, &md).with_context(|| format!("writing {}", md_path.display()))?;
    std::fs::write(&json_path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("writing {}", json_path.display()))?;
    println!("{md}");
    if !outcome.skipped.is_empty() {
        anyhow::bail!(
            "{} of {} scenario files could not be scored (each named with its reason in {}): {}",
            outcome.skipped.len(),
            files.len(),
            md_path.display(),
            outcome.skipped.join("; ")
        );
    }
    Ok(())
}
