//! The perception adapter as a feed: replays a scenario file, one PerceptionFrame per step,
//! built in place in the loaned shared-memory sample by `perception_adapter::FrameBuilder`,
//! at real time, N times real time, or as fast as the chain answers (back-pressure: frame
//! n+1 leaves when the SafeTrajectory of frame n has arrived). It listens to SafeTrajectory
//! to check that every frame is answered exactly once and in order, and exits when the last
//! one is (non-zero when one is missing, duplicated or out of order).

use std::cell::Cell;
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Parser;
use ipc_link::{Ipc, LoopControl, LoopExit, PlannerConfig, run_event_loop};
use ipc_types::{
    FeatureTensors, PerceptionFrame, PlanCandidates, SafeTrajectory, Stage, monotonic_ns,
};
use perception_adapter::{
    FrameBuilder, FrameBuilderConfig, ReplayDecision, ReplayMode, ReplaySchedule,
};

#[derive(Parser)]
#[command(about = "Perception adapter: replays a scenario file as PerceptionFrames")]
struct Args {
    /// The pipeline config.
    #[arg(long, default_value = "config/planner.toml")]
    config: PathBuf,
    /// iceoryx2 prefix, overriding [ipc].prefix.
    #[arg(long)]
    prefix: Option<String>,
    /// Scenario JSON v1 (or its bincode twin) to replay.
    #[arg(long)]
    scenario: PathBuf,
    /// Replay mode, overriding [adapter].mode: realtime | <N>x | afap.
    #[arg(long)]
    mode: Option<String>,
    /// Extra subscribers (observers such as a test) to wait for on PerceptionFrame and
    /// SafeTrajectory before the first frame goes out.
    #[arg(long, default_value_t = 0)]
    extra_subscribers: usize,
    /// Replay at most this many frames.
    #[arg(long)]
    max_frames: Option<usize>,
    /// Per-frame deadline, overriding [pipeline].deadline_ms (the adapter stamps it into
    /// each frame's header; the safety stage answers by it).
    #[arg(long)]
    deadline_ms: Option<f64>,
}

const STAGE: &str = "perception-adapter";

fn main() -> anyhow::Result<()> {
    // first: a SIGTERM during start-up must end in a clean stop, not the default action
    if ipc_link::catch_termination_signals() {
        return Ok(());
    }
    ipc_link::init_stage_tracing();
    let args = Args::parse();
    let config = PlannerConfig::load(&args.config)?;
    let ipc_settings = config.ipc_for(args.prefix.as_deref());
    let mode_text = args.mode.clone().unwrap_or(config.adapter.mode.clone());
    let mode: ReplayMode = mode_text
        .parse()
        .with_context(|| "config key adapter.mode (or --mode)")?;

    let scenario = scenario::Scenario::load(&args.scenario)
        .with_context(|| format!("scenario {}", args.scenario.display()))?;
    let mut builder = FrameBuilder::new(&scenario, FrameBuilderConfig::default())
        .with_context(|| format!("scenario {}", args.scenario.display()))?;
    let ego = scenario.ego();
    // Steps where the ego is observed: each is one frame; the frame ids count them from 1.
    let mut steps: Vec<usize> = (config.adapter.start_step..scenario.num_steps)
        .filter(|&t| ego.is_valid(t))
        .collect();
    if let Some(m) = args.max_frames {
        steps.truncate(m);
    }
    if steps.is_empty() {
        bail!(
            "scenario {}: no step from adapter.start_step = {} on where the ego is observed",
            args.scenario.display(),
            config.adapter.start_step
        );
    }
    let total = steps.len() as u64;
    tracing::info!(
        stage = STAGE,
        scenario = %scenario.id,
        frames = total,
        mode = %mode_text,
        route_derived = builder.route_derived(),
        "replaying"
    );

    let ipc = Ipc::open(&ipc_settings, STAGE)?;
    let frames = ipc.publisher::<PerceptionFrame>(&config.services.perception_frame)?;
    let answers = ipc.subscriber::<SafeTrajectory>(&config.services.safe_trajectory)?;
    answers.connect()?;
    let names = &config.services;
    let extra = args.extra_subscribers;

    // Start-up: wait until every stage has attached to its input, so the first frame is not
    // published into a chain that is still loading its model. Checked on a 20 ms WaitSet
    // tick (start-up only; the replay itself sleeps on events and deadlines).
    let startup_deadline_ns =
        monotonic_ns() + config.adapter.startup_timeout_ms.saturating_mul(1_000_000);
    let ready = || {
        // tensorizer + safety on frames; inference; safety; this feed (+ observers) on plans
        ipc.subscriber_count::<PerceptionFrame>(&names.perception_frame) >= 2 + extra
            && ipc.subscriber_count::<FeatureTensors>(&names.feature_tensors) >= 1
            && ipc.subscriber_count::<PlanCandidates>(&names.plan_candidates) >= 1
            && answers.subscriber_count() > extra
    };
    let mut is_ready = ready();
    if !is_ready {
        let exit = run_event_loop(
            &[&answers],
            || Some((monotonic_ns() + 20_000_000).min(startup_deadline_ns)),
            |_| {
                answers.drain(|_| Ok(()))?;
                is_ready = ready();
                Ok(if is_ready || monotonic_ns() >= startup_deadline_ns {
                    LoopControl::Stop
                } else {
                    LoopControl::Continue
                })
            },
        )?;
        if exit != LoopExit::Stopped {
            tracing::info!(stage = STAGE, ?exit, "stopped during start-up");
            return Ok(());
        }
        if !is_ready {
            bail!(
                "the chain did not come up within adapter.startup_timeout_ms = {} \
                 (a stage is missing or still loading)",
                config.adapter.startup_timeout_ms
            );
        }
    }
    tracing::info!(stage = STAGE, "chain ready");

    let deadline_ns = match args.deadline_ms {
        Some(ms) if ms.is_finite() && ms > 0.0 => (ms * 1e6) as u64,
        Some(ms) => bail!("--deadline-ms {ms}: must be a positive number"),
        None => config.deadline_ns(),
    };
    let answer_timeout_ns = config.adapter.answer_timeout_ms.saturating_mul(1_000_000);
    // Frames in flight (published, not yet answered) stay below the subscribers' buffer size:
    // the feed and the safety stage send to each other, and with both links blocking when
    // full (no frame is dropped) a full buffer each way would wait on itself. A timed replay
    // whose chain falls this far behind waits for it (frames go out late, never skipped).
    let max_in_flight = match mode {
        ReplayMode::AsFastAsPossible => 1,
        _ => (ipc_settings.subscriber_buffer as u64)
            .saturating_sub(1)
            .max(1),
    };
    let mut schedule = ReplaySchedule::new(mode, scenario.dt_s, total, Some(max_in_flight));
    let mut published: u64 = 0;
    let mut completed: u64 = 0;
    let mut last_progress_ns = monotonic_ns();
    let mut problems: Vec<String> = Vec::new();
    // When the loop should wake next without an event: the next frame's due time, or the
    // answer timeout while waiting for the chain. Read by the loop before every sleep.
    let next_wake_ns = Cell::new(Some(monotonic_ns()));

    let exit = run_event_loop(
        &[&answers],
        || next_wake_ns.get(),
        |_wake| {
            let handled = answers.drain(|plan| {
                let expected = completed + 1;
                let id = plan.header.frame_id;
                if id != expected {
                    problems.push(format!(
                        "SafeTrajectory for frame {id} arrived when frame {expected} was next"
                    ));
                }
                completed = completed.max(id.min(published));
                last_progress_ns = monotonic_ns();
                Ok(())
            })?;
            if handled == 0 && completed < published {
                // Woken without an answer while frames are in flight: a safety stage that came
                // back says hello. Hand it the frames in flight (the link's history) now; the
                // next send would, but the feed sends no more until they are answered.
                frames.refresh_connections()?;
            }
            if !problems.is_empty() {
                return Ok(LoopControl::Stop);
            }
            loop {
                let now = monotonic_ns();
                match schedule.decide(now, published, completed) {
                    ReplayDecision::Publish => {
                        let step = steps[published as usize];
                        let frame_id = published + 1;
                        let started_ns = monotonic_ns();
                        // the builder clears every byte of the frame before filling it
                        let mut frame = frames.loan_for_overwrite()?;
                        if let Err(e) = builder.build_logged(step, frame_id, &mut frame) {
                            problems.push(format!("step {step}: {e}"));
                            return Ok(LoopControl::Stop);
                        }
                        let stamp = frame.header.stamp_mut(Stage::Adapter);
                        stamp.received_ns = started_ns;
                        let published_ns = monotonic_ns();
                        stamp.published_ns = published_ns;
                        frame.header.deadline_ns = published_ns + deadline_ns;
                        frame.send()?;
                        schedule.mark_published(published_ns);
                        published += 1;
                        last_progress_ns = published_ns;
                    }
                    ReplayDecision::WaitUntil { deadline_ns } => {
                        next_wake_ns.set(Some(deadline_ns));
                        return Ok(LoopControl::Continue);
                    }
                    ReplayDecision::WaitForChain | ReplayDecision::Done => {
                        if completed >= total {
                            return Ok(LoopControl::Stop);
                        }
                        let give_up_ns = last_progress_ns + answer_timeout_ns;
                        if now >= give_up_ns {
                            problems.push(format!(
                                "no SafeTrajectory for frame {} within \
                                 adapter.answer_timeout_ms = {}",
                                completed + 1,
                                config.adapter.answer_timeout_ms
                            ));
                            return Ok(LoopControl::Stop);
                        }
                        next_wake_ns.set(Some(give_up_ns));
                        return Ok(LoopControl::Continue);
                    }
                }
            }
        },
    )?;
    tracing::info!(
        stage = STAGE,
        ?exit,
        "published {published} of {total} frames, {completed} answered"
    );
    if let Some(first) = problems.first() {
        bail!("{first} ({} problem(s) in all)", problems.len());
    }
    Ok(())
}
