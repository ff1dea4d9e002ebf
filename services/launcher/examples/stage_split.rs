//! The part of a frame outside ONNX Runtime, call by call (not a test): the same library calls
//! the stage processes make, each timed alone on the frames and candidates of one replayed
//! scenario, so that a shared machine's noise (which swings `emoe-bench`'s figures by tens of
//! per cent) is taken out by keeping, per frame, the least of several passes.
//!
//! The frames are built by the adapter's library and run once through the in-process chain
//! (the configured model makes the candidates); then `passes` times over all of them:
//! `validate_perception_frame`, `Tensorizer::tensorize`, `validate_feature_tensors` and
//! `Supervisor::on_candidates` (the configured post-processor, on the configured number of
//! scoring threads and on one, each with its own supervisor fed the frames in order, so both
//! see what the stage would). Writes `stage-split.{md,json}` to `--out`.
//!
//! `cargo run --release -p launcher --example stage_split -- --scenario FILE [--passes 10]`
//! (after `source scripts/env.sh`).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Parser;
use ipc_link::PlannerConfig;
use ipc_types::{
    FeatureTensors, PerceptionFrame, PlanCandidates, SafeTrajectory, Zeroable,
    validate_feature_tensors, validate_perception_frame,
};
use launcher::LatencyStats;
use perception_adapter::{FrameBuilder, FrameBuilderConfig};
use serde::Serialize;

#[derive(Parser)]
#[command(about = "The part of a frame outside ONNX Runtime, each call timed alone")]
struct Args {
    #[arg(long, default_value = "config/planner.toml")]
    config: PathBuf,
    /// Scenario whose frames are replayed.
    #[arg(long)]
    scenario: PathBuf,
    /// Passes over the frames; each frame keeps its least time.
    #[arg(long, default_value_t = 10)]
    passes: usize,
    /// Where stage-split.json and stage-split.md go.
    #[arg(long, default_value = "docs/results")]
    out: PathBuf,
}

#[derive(Serialize)]
struct Row {
    call: String,
    stats: LatencyStats,
}

#[derive(Serialize)]
struct Results {
    command: String,
    scenario: String,
    frames: usize,
    passes: usize,
    model_version: String,
    post_processor: String,
    scoring_threads: usize,
    /// FNV-1a over every frame's SafeTrajectory, per supervisor (equal: the same plans).
    digests: Vec<(String, String)>,
    rows: Vec<Row>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.passes == 0 {
        bail!("--passes must be at least 1");
    }
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let config = PlannerConfig::load(&args.config)
        .with_context(|| format!("config {}", args.config.display()))?;
    let scenario = scenario::Scenario::load(&args.scenario)
        .with_context(|| format!("scenario {}", args.scenario.display()))?;
    let mut builder = FrameBuilder::new(&scenario, FrameBuilderConfig::default())?;
    let ego = scenario.ego();
    let steps: Vec<usize> = (config.adapter.start_step..scenario.num_steps)
        .filter(|&t| ego.is_valid(t))
        .collect();
    if steps.is_empty() {
        bail!("no frames to replay");
    }

    // the frames and the model's candidates, once
    let mut chain = launcher::InProcessChain::new(&config)?;
    let model_version = chain.model_version().to_string();
    let mut frames: Vec<(Box<PerceptionFrame>, Box<PlanCandidates>)> = Vec::new();
    let mut out = SafeTrajectory::boxed_zeroed();
    for (i, &t) in steps.iter().enumerate() {
        let mut frame = PerceptionFrame::boxed_zeroed();
        builder.build_logged(t, i as u64 + 1, &mut frame)?;
        chain.run(&frame, &mut out)?;
        let mut candidates = PlanCandidates::boxed_zeroed();
        *candidates = *chain.candidates();
        frames.push((frame, candidates));
    }
    drop(chain);

    let safety_config = safety::safety_config_from_section(&config.safety)?;
    let threads = safety_config.scoring.threads;
    let mut one_thread = safety_config.clone();
    one_thread.scoring.threads = 1;
    let supervisors = [
        (
            format!("safety ({} scoring thread(s))", threads),
            safety_config.clone(),
        ),
        ("safety (1 scoring thread)".to_string(), one_thread),
    ];
    let tz_config = tensorizer::TensorizerConfig::from_section(&config.tensorizer)?;
    let mut tz = tensorizer::Tensorizer::new(tz_config);
    let mut features = FeatureTensors::boxed_zeroed();
    let n = frames.len();
    let calls = [
        "validate PerceptionFrame",
        "tensorize",
        "validate FeatureTensors",
    ];
    let mut least = vec![vec![f64::INFINITY; n]; calls.len() + supervisors.len()];
    let mut digests = vec![safety::ANSWERS_DIGEST_START; supervisors.len()];
    for pass in 0..args.passes {
        for (i, (frame, _)) in frames.iter().enumerate() {
            let t0 = Instant::now();
            validate_perception_frame(frame, None)?;
            let t1 = Instant::now();
            tz.tensorize(frame, &mut features)?;
            let t2 = Instant::now();
            validate_feature_tensors(&features, None)?;
            let t3 = Instant::now();
            for (k, d) in [t1 - t0, t2 - t1, t3 - t2].iter().enumerate() {
                least[k][i] = least[k][i].min(d.as_secs_f64() * 1e3);
            }
        }
        for (s, (_, c)) in supervisors.iter().enumerate() {
            let mut supervisor = safety::Supervisor::new(c.clone())?;
            for (i, (frame, candidates)) in frames.iter().enumerate() {
                let t0 = Instant::now();
                supervisor.on_candidates(candidates, Some(frame), 0, &mut out);
                let d = t0.elapsed().as_secs_f64() * 1e3;
                let slot = &mut least[calls.len() + s][i];
                *slot = slot.min(d);
                if pass == 0 {
                    safety::fold_answer(&mut digests[s], &out, true);
                }
            }
        }
    }
    let names = calls
        .iter()
        .map(|c| c.to_string())
        .chain(supervisors.iter().map(|(name, _)| name.clone()));
    let rows: Vec<Row> = names
        .zip(&least)
        .filter_map(|(call, v)| LatencyStats::of(v).map(|stats| Row { call, stats }))
        .collect();
    let results = Results {
        command,
        scenario: args.scenario.display().to_string(),
        frames: n,
        passes: args.passes,
        model_version,
        post_processor: safety_config.post_processor.clone(),
        scoring_threads: threads,
        digests: supervisors
            .iter()
            .zip(&digests)
            .map(|((name, _), d)| (name.clone(), format!("{d:016x}")))
            .collect(),
        rows,
    };
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(
        args.out.join("stage-split.json"),
        serde_json::to_string_pretty(&results)?,
    )?;
    let md = markdown(&results);
    std::fs::write(args.out.join("stage-split.md"), &md)?;
    print!("{md}");
    Ok(())
}

fn markdown(r: &Results) -> String {
    let mut s = String::new();
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let load = load.split_whitespace().next().unwrap_or("?").to_string();
    let _ = writeln!(
        s,
        "# The part of a frame outside ONNX Runtime, call by call\n"
    );
    let _ = writeln!(s, "Command: `{}`\n", r.command);
    let _ = writeln!(
        s,
        "Scenario `{}`, {} frames; model `{}`; post-processor `{}`. Each call timed alone, the \
         least of {} passes per frame, then percentiles over the frames (nearest rank), ms; \
         load average {load} when it ended. The hops between the processes and the inference \
         stage's own work around the ONNX Runtime call are not in it (`latency.md` has them).\n",
        r.scenario, r.frames, r.model_version, r.post_processor, r.passes
    );
    let _ = writeln!(s, "| call | p50 | p95 | p99 | max |");
    let _ = writeln!(s, "| --- | ---: | ---: | ---: | ---: |");
    for row in &r.rows {
        let x = &row.stats;
        let _ = writeln!(
            s,
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} |",
            row.call, x.p50_ms, x.p95_ms, x.p99_ms, x.max_ms
        );
    }
    let _ = writeln!(
        s,
        "\nDigests of the published plans (equal: the same plans):\n"
    );
    for (name, d) in &r.digests {
        let _ = writeln!(s, "- {name}: `{d}`");
    }
    s
}
