//! The tensorizer stage: PerceptionFrame in, FeatureTensors out, written in place into the
//! loaned shared-memory sample by `tensorizer::Tensorizer` (the same call the training data
//! and the in-process reference use). A frame that fails validation is counted, logged with
//! its reason and not forwarded; the safety stage, which sees the same PerceptionFrame,
//! answers it with a fallback.

use std::path::PathBuf;

use clap::Parser;
use ipc_link::{Ipc, LoopControl, PlannerConfig, StageCounters, run_event_loop};
use ipc_types::{
    FeatureTensors, Header, PerceptionFrame, Stage, monotonic_ns, validate_perception_frame,
};
use tensorizer::{Tensorizer, TensorizerConfig};

#[derive(Parser)]
#[command(about = "Tensorizer stage: PerceptionFrame -> FeatureTensors over iceoryx2")]
struct Args {
    /// The pipeline config.
    #[arg(long, default_value = "config/planner.toml")]
    config: PathBuf,
    /// iceoryx2 prefix, overriding [ipc].prefix.
    #[arg(long)]
    prefix: Option<String>,
}

const STAGE: &str = "tensorizer";

fn main() -> anyhow::Result<()> {
    // first: a SIGTERM during start-up must end in a clean stop, not the default action
    if ipc_link::catch_termination_signals() {
        return Ok(());
    }
    ipc_link::init_stage_tracing();
    let args = Args::parse();
    let config = PlannerConfig::load(&args.config)?;
    let ipc_settings = config.ipc_for(args.prefix.as_deref());
    let tensorizer_config = TensorizerConfig::from_section(&config.tensorizer)?;
    let mut tensorizer = Tensorizer::new(tensorizer_config);

    let ipc = Ipc::open(&ipc_settings, STAGE)?;
    let frames = ipc.subscriber::<PerceptionFrame>(&config.services.perception_frame)?;
    let tensors = ipc.publisher::<FeatureTensors>(&config.services.feature_tensors)?;
    frames.connect()?;
    tracing::info!(stage = STAGE, prefix = %ipc_settings.prefix, "ready");

    let mut counters = StageCounters::default();
    let mut previous: Option<Header> = None;
    let exit = run_event_loop(
        &[&frames],
        || None,
        |_wake| {
            frames.drain(|frame| {
                let received_ns = monotonic_ns();
                counters.received += 1;
                let frame_id = frame.header.frame_id;
                if let Err(e) = validate_perception_frame(frame, previous.as_ref()) {
                    counters.reject(STAGE, frame_id, &e);
                    return Ok(());
                }
                previous = Some(frame.header);
                // tensorize writes every byte of the sample, so it need not be cleared first
                let mut out = tensors.loan_for_overwrite()?;
                if let Err(e) = tensorizer.tensorize(frame, &mut out) {
                    counters.reject(STAGE, frame_id, &e);
                    return Ok(());
                }
                let stamp = out.header.stamp_mut(Stage::Tensorizer);
                stamp.received_ns = received_ns;
                stamp.published_ns = monotonic_ns();
                out.send()?;
                counters.published += 1;
                Ok(())
            })?;
            Ok(LoopControl::Continue)
        },
    )?;
    tracing::info!(stage = STAGE, ?exit, "{}", counters.summary());
    Ok(())
}
