//! Thin client of the inference stage's control service: `swap --model PATH` asks the running
//! stage to load, validate and swap in a model; `status` prints what serves. Exit status 0 when
//! the reply is ok, 1 when the model or the request was refused, 2 when no reply came.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use inference::{call_control, describe_reply};
use ipc_link::{Ipc, PlannerConfig};
use ipc_types::{ControlRequest, ControlStatus};

#[derive(Parser)]
#[command(about = "Ask the running inference stage to swap its model, or for its status")]
struct Args {
    /// The pipeline config (prefix, service names).
    #[arg(long, default_value = "config/planner.toml")]
    config: PathBuf,
    /// iceoryx2 prefix, overriding [ipc].prefix (the running pipeline's).
    #[arg(long)]
    prefix: Option<String>,
    /// How long to wait for the reply (a load validates the model first).
    #[arg(long, default_value_t = 120)]
    timeout_s: u64,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Load, validate and swap in the model at PATH (made absolute here).
    Swap {
        #[arg(long)]
        model: PathBuf,
    },
    /// The serving model, its provider and the counters.
    Status,
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("inference-control: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    let config = PlannerConfig::load(&args.config)?;
    let settings = config.ipc_for(args.prefix.as_deref());
    let request = match &args.command {
        Command::Status => ControlRequest::status(),
        Command::Swap { model } => {
            let path = std::path::absolute(model)?;
            let Some(text) = path.to_str() else {
                anyhow::bail!("{} is not UTF-8", path.display());
            };
            ControlRequest::load_model(text)?
        }
    };
    let ipc = Ipc::open(
        &settings,
        &format!("inference-control-{}", std::process::id()),
    )?;
    let reply = call_control(
        &ipc,
        &config.services.inference_control,
        &request,
        Duration::from_secs(args.timeout_s),
    )?;
    println!("{}", describe_reply(&reply));
    Ok(match reply.status_kind() {
        Some(ControlStatus::Ok) => ExitCode::SUCCESS,
        _ => ExitCode::from(1),
    })
}
