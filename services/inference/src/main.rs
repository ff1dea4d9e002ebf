//! The inference stage: FeatureTensors in, PlanCandidates out, the network run by ONNX Runtime
//! reading the input tensors in place in shared memory and writing its results into the loaned
//! sample. Every frame that arrives is answered: an invalid input or a failed run publishes
//! PlanCandidates with `candidate_count = 0` and the reason logged, so the safety stage falls
//! back at once instead of waiting for the deadline. A frame already past its deadline when it
//! arrives is not run (the safety stage has answered it), and when several frames wait only
//! the newest is run: a model slower than the feed then skips frames instead of building a
//! queue. Every frame answered without running the model carries the header flag
//! `INFERENCE_SKIPPED`.
//!
//! Between frames the stage serves its control service (`[services].inference_control`): load a
//! model at a path (validated on the side thread, swapped in between two frames), or report the
//! status. Requests are polled before every batch of frames, never waited for.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use inference::{
    CONTROL_VERDICT_POLL_NS, ControlService, FrameMark, HotSwapConfig, InferenceConfig, ModelSlot,
    mark_skipped, open_control_server,
};
use ipc_link::{Ipc, LoopControl, PlannerConfig, StageCounters, run_event_loop};
use ipc_types::{
    FeatureTensors, Header, PlanCandidates, Stage, monotonic_ns, validate_feature_tensors,
};

#[derive(Parser)]
#[command(about = "Inference stage: FeatureTensors -> PlanCandidates with ONNX Runtime")]
struct Args {
    /// The pipeline config.
    #[arg(long, default_value = "config/planner.toml")]
    config: PathBuf,
    /// iceoryx2 prefix, overriding [ipc].prefix.
    #[arg(long)]
    prefix: Option<String>,
    /// Model file, overriding [inference].model.
    #[arg(long)]
    model: Option<PathBuf>,
}

const STAGE: &str = "inference";

fn main() -> anyhow::Result<()> {
    // first: a SIGTERM during start-up must end in a clean stop, not the default action
    if ipc_link::catch_termination_signals() {
        return Ok(());
    }
    ipc_link::init_stage_tracing();
    let args = Args::parse();
    let config = PlannerConfig::load(&args.config)?;
    let ipc_settings = config.ipc_for(args.prefix.as_deref());
    let mut model_config = InferenceConfig::from_planner_section(&config.inference);
    if let Some(m) = &args.model {
        model_config.model_path = m.clone();
    }

    // The node first: it registers the signal handlers, so Ctrl-C during the model load
    // still ends in a clean stop.
    let ipc = Ipc::open(&ipc_settings, STAGE)?;
    let hot = HotSwapConfig {
        poll_interval_ms: (config.inference.model_poll_ms > 0)
            .then_some(config.inference.model_poll_ms),
    };
    let mut slot = ModelSlot::start(model_config.clone(), hot).with_context(|| {
        format!(
            "loading the model {} (config key inference.model; run `source scripts/env.sh` \
             for ORT_DYLIB_PATH and export the model if it is missing)",
            model_config.model_path.display()
        )
    })?;
    tracing::info!(
        stage = STAGE,
        version = slot.model().version(),
        provider = %slot.model().provider(),
        poll_ms = ?hot.poll_interval_ms,
        "model loaded; watching its file for replacements"
    );
    let tensors = ipc.subscriber::<FeatureTensors>(&config.services.feature_tensors)?;
    let candidates = ipc.publisher::<PlanCandidates>(&config.services.plan_candidates)?;
    let control_server = open_control_server(&ipc, &config.services.inference_control)?;
    let mut control = ControlService::new();
    tensors.connect()?;
    tracing::info!(stage = STAGE, prefix = %ipc_settings.prefix, "ready");

    let mut counters = StageCounters::default();
    let mut previous: Option<Header> = None;
    let mut skipped_past_deadline: u64 = 0;
    let mut superseded: u64 = 0;
    let mut mark = FrameMark::default();
    let wake_for_verdict = std::cell::Cell::new(false);
    let max_held = ipc_settings.subscriber_max_borrowed;
    // reused every wake: no allocation per frame
    let mut waiting = Vec::with_capacity(max_held);
    let exit = run_event_loop(
        &[&tensors, &control_server],
        // while a requested load is validated, wake for its verdict even without frames
        || {
            wake_for_verdict
                .get()
                .then(|| monotonic_ns() + CONTROL_VERDICT_POLL_NS)
        },
        |_wake| {
            tensors.consume_events()?;
            loop {
                // Between batches of frames: control requests, and the verdict of a requested
                // load. Here and not once per wake: while the model is slower than the feed
                // this loop never runs dry, so a wake lasts as long as the frames keep coming
                // (a whole replay) and a request would wait for the end of the stream.
                control.poll(&control_server, &mut slot, mark);
                // Everything waiting now (up to the hold limit): only the newest is run, the
                // older ones are answered empty. When the model is slower than the feed this
                // sheds load instead of queueing frames that would miss their deadlines.
                while waiting.len() < max_held {
                    let Some(sample) = tensors.take()? else { break };
                    waiting.push(sample);
                }
                if waiting.is_empty() {
                    break;
                }
                let newest = waiting.len() - 1;
                for (i, features) in waiting.iter().enumerate() {
                    let received_ns = monotonic_ns();
                    counters.received += 1;
                    let frame_id = features.header.frame_id;
                    let deadline_ns = features.header.deadline_ns;
                    let past_deadline = deadline_ns != 0 && received_ns > deadline_ns;
                    let mut out;
                    if i < newest || past_deadline {
                        // The safety stage answers this frame by its deadline (or has); an
                        // empty answer keeps the flow one message per frame.
                        if i < newest {
                            superseded += 1;
                        } else {
                            skipped_past_deadline += 1;
                        }
                        tracing::debug!(stage = STAGE, frame_id, past_deadline, "not run");
                        out = candidates.loan_zeroed()?;
                        mark_skipped(&mut out, &features.header);
                    } else {
                        match validate_feature_tensors(features, previous.as_ref()) {
                            Ok(()) => {
                                previous = Some(features.header);
                                // a validated replacement model takes over here, between frames
                                control.begin_frame(&control_server, &mut slot, mark);
                                // infer writes the whole sample (candidate_count 0 on failure)
                                out = candidates.loan_for_overwrite()?;
                                if let Err(e) = slot.infer(features, &mut out) {
                                    counters.reject(STAGE, frame_id, &e);
                                }
                            }
                            Err(e) => {
                                counters.reject(STAGE, frame_id, &e);
                                out = candidates.loan_zeroed()?;
                                mark_skipped(&mut out, &features.header);
                            }
                        }
                    }
                    let stamp = out.header.stamp_mut(Stage::Inference);
                    stamp.received_ns = received_ns;
                    stamp.published_ns = monotonic_ns();
                    out.send()?;
                    counters.published += 1;
                    mark = FrameMark {
                        last_frame_id: frame_id,
                        frames: counters.published,
                    };
                }
                // hands the samples back to the tensorizer's segment
                waiting.clear();
            }
            wake_for_verdict.set(control.control().load_in_flight());
            Ok(LoopControl::Continue)
        },
    )?;
    control.begin_frame(&control_server, &mut slot, mark);
    tracing::info!(
        stage = STAGE,
        ?exit,
        swaps = slot.swap_count(),
        refusals = slot.refusal_count(),
        bad_control_requests = control.control().bad_requests(),
        skipped_past_deadline,
        superseded,
        "{}",
        counters.summary()
    );
    Ok(())
}
