//! `replay-publisher --scenario FILE`: plays a scenario file into a running live pipeline
//! (`launcher run --live --map FILE`) as the vehicle's EgoStatus and ObjectList, one of each per
//! scenario step, and prints what came back. With `--live-trigger ego_status` on the launcher
//! the plans are those of replaying the scenario (`launcher run --scenario FILE`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use ipc_link::PlannerConfig;
use launcher::{ReplayFeedOptions, run_replay_feed};
use perception_adapter::ReplayMode;

#[derive(Parser)]
#[command(about = "Plays a scenario file into the live feed as EgoStatus and ObjectList")]
struct Args {
    /// The pipeline config (services, prefix, [adapter].start_step and timeouts).
    #[arg(long, default_value = "config/planner.toml")]
    config: PathBuf,
    /// iceoryx2 prefix, overriding [ipc].prefix.
    #[arg(long)]
    prefix: Option<String>,
    /// Scenario JSON v1 (or its bincode twin) to play.
    #[arg(long)]
    scenario: PathBuf,
    /// afap (the next step once the last frame's plan is back; default) | realtime (one step
    /// per 0.1 s of wall time) | <N>x.
    #[arg(long, default_value = "afap")]
    mode: String,
    /// Play at most this many steps (from step 0).
    #[arg(long)]
    max_steps: Option<usize>,
}

fn main() -> anyhow::Result<()> {
    if ipc_link::catch_termination_signals() {
        return Ok(());
    }
    ipc_link::init_stage_tracing();
    let args = Args::parse();
    let config = PlannerConfig::load(&args.config)?;
    let ipc = config.ipc_for(args.prefix.as_deref());
    let mode: ReplayMode = args.mode.parse().context("--mode")?;
    let scenario = scenario::Scenario::load(&args.scenario)
        .with_context(|| format!("scenario {}", args.scenario.display()))?;
    let mut fallbacks = 0u64;
    let options = ReplayFeedOptions {
        mode,
        max_steps: args.max_steps,
        ..ReplayFeedOptions::default()
    };
    let report = run_replay_feed(&config, &ipc, &scenario, options, |plan| {
        fallbacks += u64::from(plan.candidate_index < 0);
    })?;
    println!(
        "{}: {} steps sent, {} of {} plans back ({fallbacks} fallbacks)",
        args.scenario.display(),
        report.steps,
        report.plans,
        report.frames_expected
    );
    Ok(())
}
