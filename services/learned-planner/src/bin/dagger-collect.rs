//! One DAgger round's data: drives a model in closed loop over scenario files (the most
//! probable candidate unchecked, `emoe_top1`, unless told otherwise), records the states it
//! reaches every N steps and labels them with the privileged `expert` planner. Writes JSON
//! lines of `dataset::VisitedState` for `build-dataset` (`"visited": [FILE]`).
//!
//! `dagger-collect --scenarios DIR --model models/build/emoe.onnx --out visited.jsonl [--every 5]`

use anyhow::{Context, Result};
use clap::Parser;
use learned_planner::{EmoePlanner, EmoePlannerConfig, dagger::Recorder, scenario_files};
use std::io::Write;
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    about = "Record the states a model reaches in closed loop, labelled by the expert (DAgger)"
)]
struct Cli {
    /// Scenario files or directories of them (.json, .bin).
    #[arg(long, num_args = 1.., required = true)]
    scenarios: Vec<PathBuf>,
    /// The ONNX model driven.
    #[arg(long, default_value = learned_planner::DEFAULT_MODEL_PATH)]
    model: PathBuf,
    /// Post-processor between the model and the tracker: top1 (the network alone), basic,
    /// scoring.
    #[arg(long, default_value = "top1")]
    post_processor: String,
    /// Record every N-th step (0.1 s each).
    #[arg(long, default_value_t = 5)]
    every: usize,
    /// Use only the first N scenario files (0: all).
    #[arg(long, default_value_t = 0)]
    limit: usize,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 1)]
    ort_threads: usize,
    /// Output: JSON lines of visited states.
    #[arg(long)]
    out: PathBuf,
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let mut files = scenario_files(&cli.scenarios)?;
    if cli.limit > 0 {
        files.truncate(cli.limit);
    }
    anyhow::ensure!(
        !files.is_empty(),
        "no scenario files in {:?}",
        cli.scenarios
    );
    let mut c = EmoePlannerConfig::new(&cli.model);
    c.name = format!("emoe_{}", cli.post_processor);
    c.post_processor = cli.post_processor.clone();
    c.intra_threads = cli.ort_threads;
    let mut planner =
        EmoePlanner::new(c).with_context(|| format!("loading {}", cli.model.display()))?;
    let mut out = std::io::BufWriter::new(
        std::fs::File::create(&cli.out)
            .with_context(|| format!("creating {}", cli.out.display()))?,
    );
    let bar = indicatif::ProgressBar::new(files.len() as u64);
    let (mut records, mut failed, mut expert_failures) = (0usize, Vec::new(), 0usize);
    for path in &files {
        let world = match scenario::Scenario::load(path)
            .map_err(anyhow::Error::from)
            .and_then(|s| sim::World::new(s).map_err(anyhow::Error::from))
        {
            Ok(w) => w,
            Err(e) => {
                failed.push(format!("{}: {e}", path.display()));
                bar.inc(1);
                continue;
            }
        };
        let mut rec = Recorder::new(&mut planner, cli.every, path.display().to_string());
        if let Err(e) = sim::simulate(&world, &mut rec, &sim::SimConfig::default()) {
            failed.push(format!("{}: {e}", path.display()));
        }
        expert_failures += rec.expert_failures;
        for r in &rec.records {
            serde_json::to_writer(&mut out, r)?;
            out.write_all(b"\n")?;
        }
        records += rec.records.len();
        bar.inc(1);
    }
    bar.finish();
    out.flush()?;
    println!(
        "{records} visited states from {} scenarios written to {} ({} expert failures)",
        files.len() - failed.len(),
        cli.out.display(),
        expert_failures
    );
    anyhow::ensure!(
        failed.is_empty(),
        "{} scenario files could not be driven: {}",
        failed.len(),
        failed.join("; ")
    );
    Ok(())
}
