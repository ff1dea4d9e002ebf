//! `recorder --config F --prefix P --out FILE.mcap [--live] [--run-file R]`: records the
//! pipeline's messages to MCAP until SIGINT/SIGTERM (`launcher run --record` starts it).

use std::path::PathBuf;

use clap::Parser;
use ipc_link::PlannerConfig;

#[derive(Parser)]
#[command(about = "Records every message of the pipeline's links to MCAP, with Foxglove scenes")]
struct Args {
    /// The pipeline config (services, [ipc]).
    #[arg(long, default_value = "config/planner.toml")]
    config: PathBuf,
    /// iceoryx2 prefix, overriding [ipc].prefix.
    #[arg(long)]
    prefix: Option<String>,
    /// The MCAP file to write (created; an existing file is replaced).
    #[arg(long)]
    out: PathBuf,
    /// Also record the live feed's EgoStatus and ObjectList inputs.
    #[arg(long)]
    live: bool,
    /// The run file, attached to the recording when it closes.
    #[arg(long)]
    run_file: Option<PathBuf>,
    /// The stages' log (written by the launcher), attached to the recording when it closes.
    #[arg(long)]
    stage_log: Option<PathBuf>,
}

fn main() -> anyhow::Result<()> {
    if ipc_link::catch_termination_signals() {
        return Ok(());
    }
    ipc_link::init_stage_tracing();
    let args = Args::parse();
    let config = PlannerConfig::load(&args.config)?;
    let settings = config.ipc_for(args.prefix.as_deref());
    let counts = recorder::run(
        &config,
        &settings,
        &recorder::RecordOptions {
            out: args.out,
            live: args.live,
            run_file: args.run_file,
            stage_log: args.stage_log,
        },
    )?;
    let total: u64 = counts.messages.values().sum();
    println!("recorded {total} messages: {:?}", counts.messages);
    Ok(())
}
