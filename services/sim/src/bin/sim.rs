//! `sim`: closed-loop evaluation of the baseline planners over scenario files, and the speed
//! benchmark. A thin shell over the `sim` library.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use scenario::Scenario;
use sim::planners::{BASELINES, baseline};
use sim::{
    MetricConfig, RenderConfig, RunRecord, SimConfig, World, default_snapshot, render_run,
    render_title, run_one, summarize, to_markdown,
};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "sim",
    about = "Closed-loop simulation and nuPlan CLS-NR evaluation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate planners over scenarios and write results tables (markdown + JSON).
    Eval {
        /// Comma-separated planner names (log_replay, idm, pdm_closed).
        #[arg(long, default_value = "log_replay,idm,pdm_closed")]
        planners: String,
        /// Scenario files or directories of them (.json, .bin).
        #[arg(long, num_args = 1.., required = true)]
        scenarios: Vec<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Render PNGs of the first N scenarios (per planner); 0 for none.
        #[arg(long, default_value_t = 0)]
        render: usize,
        /// Drive logged vehicles with IDM along their paths instead of replaying them.
        #[arg(long)]
        reactive: bool,
        /// Worker threads (the machine is shared: keep it small).
        #[arg(long, default_value_t = 2)]
        threads: usize,
        /// Title of the markdown table.
        #[arg(long, default_value = "Closed-loop results")]
        title: String,
    },
    /// Measure simulated scenario-seconds per wall-second on one core.
    Bench {
        #[arg(long, default_value = "log_replay,idm,pdm_closed")]
        planners: String,
        #[arg(long, num_args = 1.., required = true)]
        scenarios: Vec<PathBuf>,
        /// Markdown file to write; a JSON twin is written next to it.
        #[arg(long)]
        out: PathBuf,
        /// Passes over the scenario set per planner.
        #[arg(long, default_value_t = 1)]
        repeat: usize,
    },
}

fn scenario_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let files = scenario::scenario_files(inputs)?;
    if files.is_empty() {
        bail!("no scenario files found in {:?}", inputs);
    }
    Ok(files)
}

fn planner_names(list: &str) -> Result<Vec<String>> {
    let names: Vec<String> = list
        .split(',')
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .collect();
    for n in &names {
        if baseline(n).is_none() {
            bail!("unknown planner {n:?}; known: {}", BASELINES.join(", "));
        }
    }
    Ok(names)
}

fn load_world(path: &Path) -> Result<World> {
    let scenario = Scenario::load(path).with_context(|| format!("loading {}", path.display()))?;
    World::new(scenario).with_context(|| format!("preparing {}", path.display()))
}

fn safe_name(s: &str) -> String {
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

#[allow(clippy::too_many_arguments)]
fn eval(
    planners: &[String],
    files: &[PathBuf],
    out: &Path,
    render: usize,
    reactive: bool,
    threads: usize,
    title: &str,
) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    if render > 0 {
        std::fs::create_dir_all(out.join("renders"))?;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()?;
    let bar = ProgressBar::new(files.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} scenarios ({eta} left) {msg}",
        )?
        .progress_chars("=> "),
    );
    let metrics = MetricConfig::default();
    let started = Instant::now();
    let outcomes: Vec<std::result::Result<Vec<RunRecord>, String>> = pool.install(|| {
        files
            .par_iter()
            .enumerate()
            .map(|(index, path)| {
                let outcome = (|| -> Result<Vec<RunRecord>> {
                    let world = load_world(path)?;
                    let mut records = Vec::new();
                    for name in planners {
                        let Some(mut planner) = baseline(name) else {
                            continue;
                        };
                        let sim_cfg = SimConfig {
                            reactive_agents: reactive,
                            record_plans: index < render,
                            ..SimConfig::default()
                        };
                        let (record, result) =
                            run_one(&world, planner.as_mut(), &sim_cfg, &metrics).with_context(
                                || format!("simulating {} with {name}", path.display()),
                            )?;
                        if index < render {
                            let snap = default_snapshot(&result, &record.report);
                            let title = render_title(&world, name, record.report.score);
                            let png = render_run(
                                &world,
                                &result,
                                snap,
                                &sim_cfg.params,
                                &RenderConfig::default(),
                                &title,
                            )?;
                            let file = out.join("renders").join(format!(
                                "{}__{}.png",
                                safe_name(&world.scenario.id),
                                name
                            ));
                            std::fs::write(&file, png)
                                .with_context(|| format!("writing {}", file.display()))?;
                        }
                        records.push(record);
                    }
                    Ok(records)
                })()
                .map_err(|e| format!("{}: {e:#}", path.display()));
                bar.inc(1);
                outcome
            })
            .collect()
    });
    bar.finish();
    let mut records = Vec::new();
    let mut skipped = Vec::new();
    for o in outcomes {
        match o {
            Ok(r) => records.extend(r),
            Err(e) => {
                tracing::warn!("skipped {e}");
                skipped.push(e);
            }
        }
    }
    let summary = summarize(&records, planners);
    let mut md = to_markdown(title, &summary, &records, planners);
    md.push_str(&format!(
        "\n{} scenarios, {} skipped; agents {}; {} threads, {:.1} s wall.\n",
        files.len(),
        skipped.len(),
        if reactive {
            "reactive (IDM along logged paths)"
        } else {
            "replayed from the log (non-reactive)"
        },
        threads,
        started.elapsed().as_secs_f64()
    ));
    for s in &skipped {
        md.push_str(&format!("- skipped: {s}\n"));
    }
    md.push_str(&format!(
        "\nCommand: `{}`\n",
        std::env::args().collect::<Vec<_>>().join(" ")
    ));
    std::fs::write(out.join("results.md"), &md)?;
    let json = serde_json::json!({
        "title": title,
        "reactive_agents": reactive,
        "metric_config": metrics,
        "summary": summary,
        "records": records,
        "skipped": skipped,
    });
    std::fs::write(
        out.join("results.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    println!("{md}");
    if !skipped.is_empty() {
        bail!(
            "{} of {} scenario files could not be scored (each named with its reason in {}): {}",
            skipped.len(),
            files.len(),
            out.join("results.md").display(),
            skipped.join("; ")
        );
    }
    Ok(())
}

/// CPU time of this process (user + system) in seconds, from /proc; `None` elsewhere.
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which is in parentheses and may contain spaces).
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    // Linux reports clock ticks of 1/100 s (USER_HZ) here.
    Some((utime + stime) / 100.0)
}

fn bench(planners: &[String], files: &[PathBuf], out: &Path, repeat: usize) -> Result<()> {
    let worlds: Vec<World> = files.iter().map(|p| load_world(p)).collect::<Result<_>>()?;
    let metrics = MetricConfig::default();
    let mut rows = Vec::new();
    for name in planners {
        let mut simulated_s = 0.0;
        let started = Instant::now();
        let cpu_start = process_cpu_s();
        for _ in 0..repeat.max(1) {
            for world in &worlds {
                let Some(mut planner) = baseline(name) else {
                    continue;
                };
                let (record, _) =
                    run_one(world, planner.as_mut(), &SimConfig::default(), &metrics)?;
                simulated_s += record.simulated_s;
            }
        }
        let wall_s = started.elapsed().as_secs_f64();
        let cpu_s = match (cpu_start, process_cpu_s()) {
            (Some(a), Some(b)) => b - a,
            _ => f64::NAN,
        };
        let rate = simulated_s / wall_s.max(1e-9);
        let cpu_rate = simulated_s / cpu_s.max(1e-9);
        println!(
            "{name}: {simulated_s:.1} scenario-s in {wall_s:.3} s wall ({cpu_s:.2} s CPU) = {rate:.1} scenario-s per wall-s, \
             {cpu_rate:.1} per CPU-s (1 thread)"
        );
        rows.push(serde_json::json!({
            "planner": name, "simulated_s": simulated_s, "wall_s": wall_s, "cpu_s": cpu_s,
            "scenario_s_per_wall_s": rate, "scenario_s_per_cpu_s": cpu_rate,
        }));
    }
    let mut md = String::from("# Closed-loop speed, one thread\n\n");
    md.push_str("Simulation (planner + LQR tracker + bicycle at 10 Hz, non-reactive agents) and CLS-NR scoring, \
                 timed on one thread (`sim bench`, release build); scenario loading excluded.\n\n");
    md.push_str(
        "The machine is shared, so the wall-clock rate is a lower bound; the CPU-time rate is what one \
         dedicated core gives.\n\n",
    );
    md.push_str(
        "| planner | simulated s | wall s | CPU s | scenario-s per wall-s (1 thread) | scenario-s per CPU-s |\n\
         | --- | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for r in &rows {
        md.push_str(&format!(
            "| {} | {:.1} | {:.3} | {:.2} | {:.1} | {:.1} |\n",
            r["planner"].as_str().unwrap_or(""),
            r["simulated_s"].as_f64().unwrap_or(0.0),
            r["wall_s"].as_f64().unwrap_or(0.0),
            r["cpu_s"].as_f64().unwrap_or(f64::NAN),
            r["scenario_s_per_wall_s"].as_f64().unwrap_or(0.0),
            r["scenario_s_per_cpu_s"].as_f64().unwrap_or(f64::NAN)
        ));
    }
    md.push_str(&format!(
        "\n{} scenarios x {} passes. Command: `{}`\n",
        worlds.len(),
        repeat.max(1),
        std::env::args().collect::<Vec<_>>().join(" ")
    ));
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(out, &md)?;
    std::fs::write(
        out.with_extension("json"),
        serde_json::to_string_pretty(&rows)?,
    )?;
    Ok(())
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Eval {
            planners,
            scenarios,
            out,
            render,
            reactive,
            threads,
            title,
        } => {
            let names = planner_names(&planners)?;
            let files = scenario_files(&scenarios)?;
            eval(&names, &files, &out, render, reactive, threads, &title)
        }
        Command::Bench {
            planners,
            scenarios,
            out,
            repeat,
        } => {
            let names = planner_names(&planners)?;
            let files = scenario_files(&scenarios)?;
            bench(&names, &files, &out, repeat)
        }
    }
}
