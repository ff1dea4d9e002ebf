//! `launcher run` starts the pipeline from config/planner.toml, supervises it and prints the
//! latency report and what was planned; `launcher report RUNFILE` prints the report of a run.

use std::path::PathBuf;
use std::time::Duration;

use clap::{Parser, Subcommand};
use launcher::{
    Feed, LaunchOptions, StageBinaries, format_plan_summary, format_report, launch, read_run,
};

#[derive(Parser)]
#[command(about = "Starts, supervises and stops the EMoE planning pipeline")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
// parsed once per process; boxing the arguments would only obscure the clap derive
#[allow(clippy::large_enum_variant)]
enum Command {
    /// Start the four stages, replay a scenario (or run the live feed, or wait for an external
    /// feed), stop, report.
    Run {
        #[arg(long, default_value = "config/planner.toml")]
        config: PathBuf,
        /// Scenario to replay through the perception adapter.
        #[arg(long, conflicts_with_all = ["external_feed", "live"])]
        scenario: Option<PathBuf>,
        /// No adapter: another process publishes PerceptionFrames; stop with Ctrl-C.
        #[arg(long, conflicts_with = "live")]
        external_feed: bool,
        /// Live feed: the adapter builds frames from the EgoStatus and ObjectList services
        /// (docs/vehicle.md) over the map of --map; stop with Ctrl-C.
        #[arg(long, requires = "map")]
        live: bool,
        /// Live feed: the map, a scenario-format file; reloaded when the file changes.
        #[arg(long, requires = "live")]
        map: Option<PathBuf>,
        /// Live feed: the route (a JSON array of lane ids, or a scenario-format file), in place
        /// of the map file's.
        #[arg(long, requires = "live")]
        route: Option<PathBuf>,
        /// Live feed: what makes a cycle, overriding [adapter].live_trigger: timer (every
        /// [adapter].live_period_ms, default 100 ms) | ego_status (one per EgoStatus).
        #[arg(long, requires = "live")]
        live_trigger: Option<String>,
        /// Replay mode: realtime | <N>x | afap (back-pressure).
        #[arg(long)]
        mode: Option<String>,
        /// iceoryx2 prefix, overriding [ipc].prefix.
        #[arg(long)]
        prefix: Option<String>,
        /// Run file to write (default under [pipeline].run_dir).
        #[arg(long)]
        run_file: Option<PathBuf>,
        /// Model file, overriding [inference].model.
        #[arg(long)]
        model: Option<PathBuf>,
        /// Observers the adapter waits for before the first frame.
        #[arg(long, default_value_t = 0)]
        extra_subscribers: usize,
        #[arg(long)]
        max_frames: Option<usize>,
        /// Replay the scenario this many times back to back (a soak; frame ids and scenario
        /// time go on counting).
        #[arg(long, default_value_t = 1, requires = "scenario", value_parser = clap::value_parser!(u64).range(1..))]
        repeat: u64,
        /// Per-frame deadline, overriding [pipeline].deadline_ms.
        #[arg(long)]
        deadline_ms: Option<f64>,
        /// Directory of the stage binaries (default: the launcher's own).
        #[arg(long)]
        bin_dir: Option<PathBuf>,
        /// Replace the safety stage by this command (an external post-processor: program and
        /// arguments, split at whitespace). It gets `--config`, `--prefix` and `--run-file`.
        #[arg(long)]
        safety_cmd: Option<String>,
        /// Seconds a stage gets to stop after SIGTERM before SIGKILL.
        #[arg(long, default_value_t = 5.0)]
        stop_timeout_s: f64,
        /// Record every message of the run to this MCAP file, with Foxglove scenes
        /// (docs/recording.md; needs the `recorder` binary beside the stages).
        #[arg(long)]
        record: Option<PathBuf>,
    },
    /// Print the latency report and plan summary of a run file.
    Report { run_file: PathBuf },
}

/// Errors end the launcher with one line (the error and its causes), exit status 1: no stack
/// backtrace for a user's mistake, even where RUST_BACKTRACE is set.
fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,ort=warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Command::Report { run_file } => {
            let run = read_run(&run_file)?;
            print!("{}\n{}", format_report(&run), format_plan_summary(&run));
        }
        Command::Run {
            config,
            scenario,
            external_feed,
            live,
            map,
            route,
            live_trigger,
            mode,
            prefix,
            run_file,
            model,
            extra_subscribers,
            max_frames,
            repeat,
            deadline_ms,
            bin_dir,
            safety_cmd,
            stop_timeout_s,
            record,
        } => {
            let feed = match (scenario, external_feed, live, map) {
                (Some(s), _, _, _) => Feed::Replay(s),
                (None, true, _, _) => Feed::External,
                (None, false, true, Some(map)) => Feed::Live {
                    map,
                    route,
                    trigger: live_trigger,
                },
                _ => anyhow::bail!(
                    "give --scenario FILE, --live --map FILE [--route FILE], or --external-feed"
                ),
            };
            let bins = StageBinaries::find(bin_dir.as_deref())?;
            let mut options = LaunchOptions::new(config);
            options.feed = feed;
            options.mode = mode;
            options.prefix = prefix;
            options.run_file = run_file;
            options.model = model;
            options.extra_subscribers = extra_subscribers;
            options.max_frames = max_frames;
            options.repeat = repeat;
            options.deadline_ms = deadline_ms;
            if let Some(cmd) = safety_cmd {
                let words: Vec<String> = cmd.split_whitespace().map(str::to_string).collect();
                if words.is_empty() {
                    anyhow::bail!("--safety-cmd is empty");
                }
                options.safety_command = Some(words);
            }
            options.stop_timeout = Duration::from_secs_f64(stop_timeout_s.max(0.1));
            options.record = record.clone();
            let outcome = launch(&bins, &options)?;
            println!("run file: {}", outcome.run_file.display());
            if let Some(r) = &record {
                println!("recording: {}", r.display());
            }
            if !outcome.restarts.is_empty() {
                println!("restarts: {}", outcome.restarts.len());
                for r in &outcome.restarts {
                    println!(
                        "  {} #{} after {} (back-off {} ms)",
                        r.stage,
                        r.attempt,
                        r.exit,
                        r.backoff.as_millis()
                    );
                }
            }
            match read_run(&outcome.run_file) {
                Ok(run) => print!("{}\n{}", format_report(&run), format_plan_summary(&run)),
                Err(e) => eprintln!("no report: {e}"),
            }
        }
    }
    Ok(())
}
