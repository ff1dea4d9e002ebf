//! The perception adapter as a feed. Replay (`--scenario`): replays a scenario file, one
//! PerceptionFrame per step,
//! built in place in the loaned shared-memory sample by `perception_adapter::FrameBuilder`,
//! at real time, N times real time, or as fast as the chain answers (back-pressure: frame
//! n+1 leaves when the SafeTrajectory of frame n has arrived). It listens to SafeTrajectory
//! to check that every frame is answered exactly once and in order, and exits when the last
//! one is (non-zero when one is missing, duplicated or out of order).
//!
//! Live (`--live --map FILE [--route FILE]`): subscribes to the vehicle's EgoStatus and
//! ObjectList and publishes a PerceptionFrame per cycle (`perception_adapter::LiveFeed`; the
//! cycle is `[adapter].live_trigger`), reloading the map when its file changes, until SIGTERM.

use std::cell::Cell;
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Parser;
use ipc_link::{Ipc, LoopControl, LoopExit, PlannerConfig, run_event_loop};
use ipc_link::{IpcSettings, LinkPublisher};
use ipc_types::{
    EgoStatus, FeatureTensors, ObjectList, PerceptionFrame, PlanCandidates, SafeTrajectory, Stage,
    monotonic_ns,
};
use perception_adapter::{
    CycleOutcome, FrameBuilder, FrameBuilderConfig, LiveConfig, LiveFeed, LiveMap, LiveTrigger,
    MapWatcher, ReplayDecision, ReplayMode, ReplaySchedule, StepMerge, copy_object_list,
};

#[derive(Parser)]
#[command(
    about = "Perception adapter: replays a scenario file as PerceptionFrames, or (--live) builds \
             them from a vehicle's EgoStatus and ObjectList"
)]
struct Args {
    /// The pipeline config.
    #[arg(long, default_value = "config/planner.toml")]
    config: PathBuf,
    /// iceoryx2 prefix, overriding [ipc].prefix.
    #[arg(long)]
    prefix: Option<String>,
    /// Scenario JSON v1 (or its bincode twin) to replay.
    #[arg(long, required_unless_present = "live", conflicts_with = "live")]
    scenario: Option<PathBuf>,
    /// Live mode: frames from the EgoStatus and ObjectList services, until SIGTERM.
    #[arg(long, requires = "map")]
    live: bool,
    /// Live mode: the map, a scenario-format file (its lanes, crosswalks, road edges, route).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Live mode: the route, replacing the map file's: a JSON array of lane ids, or a
    /// scenario-format file whose `route` is taken.
    #[arg(long, requires = "map")]
    route: Option<PathBuf>,
    /// Live mode: what makes a cycle, overriding [adapter].live_trigger: timer | ego_status.
    #[arg(long)]
    trigger: Option<String>,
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
    /// Replay the scenario this many times back to back (a soak): frame ids go on counting,
    /// and each pass's scenario time goes on from the last pass's end, so time never runs
    /// backwards for the stages; the scene itself starts over.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    repeat: u64,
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
    if args.live {
        return live(&args, &config, &ipc_settings);
    }
    let Some(scenario_path) = args.scenario.clone() else {
        bail!("give --scenario FILE, or --live --map FILE");
    };
    let mode_text = args.mode.clone().unwrap_or(config.adapter.mode.clone());
    let mode: ReplayMode = mode_text
        .parse()
        .with_context(|| "config key adapter.mode (or --mode)")?;

    let scenario = scenario::Scenario::load(&scenario_path)
        .with_context(|| format!("scenario {}", scenario_path.display()))?;
    let mut builder = FrameBuilder::new(&scenario, FrameBuilderConfig::default())
        .with_context(|| format!("scenario {}", scenario_path.display()))?;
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
            scenario_path.display(),
            config.adapter.start_step
        );
    }
    let pass_len = steps.len() as u64;
    let total = pass_len.saturating_mul(args.repeat);
    // one pass's span of scenario time: the next pass starts one step after this one's end
    let pass_span_us = (scenario.num_steps as f64 * scenario.dt_s * 1e6).round() as i64;
    tracing::info!(
        stage = STAGE,
        scenario = %scenario.id,
        frames = total,
        passes = args.repeat,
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
        // and each stage's output publisher, made after its input subscriber: an outside
        // observer of the frames counts as a subscriber too, and must not stand in for a stage
        ipc.subscriber_count::<PerceptionFrame>(&names.perception_frame) >= 2 + extra
            && ipc.subscriber_count::<FeatureTensors>(&names.feature_tensors) >= 1
            && ipc.subscriber_count::<PlanCandidates>(&names.plan_candidates) >= 1
            && ipc.publisher_count::<FeatureTensors>(&names.feature_tensors) >= 1
            && ipc.publisher_count::<PlanCandidates>(&names.plan_candidates) >= 1
            && answers.publisher_count() >= 1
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

    let deadline_ns = deadline_ns(&args, &config)?;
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
                        let pass = published / pass_len;
                        let step = steps[(published % pass_len) as usize];
                        let frame_id = published + 1;
                        let started_ns = monotonic_ns();
                        // the builder clears every byte of the frame before filling it
                        let mut frame = frames.loan_for_overwrite()?;
                        if let Err(e) = builder.build_logged(step, frame_id, &mut frame) {
                            problems.push(format!("step {step}: {e}"));
                            return Ok(LoopControl::Stop);
                        }
                        frame.header.scenario_time_us += pass as i64 * pass_span_us;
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

fn deadline_ns(args: &Args, config: &PlannerConfig) -> anyhow::Result<u64> {
    Ok(match args.deadline_ms {
        Some(ms) if ms.is_finite() && ms > 0.0 => (ms * 1e6) as u64,
        Some(ms) => bail!("--deadline-ms {ms}: must be a positive number"),
        None => config.deadline_ns(),
    })
}

/// Live mode: inputs in, a frame per cycle out, until SIGTERM.
fn live(args: &Args, config: &PlannerConfig, ipc_settings: &IpcSettings) -> anyhow::Result<()> {
    let Some(map_path) = args.map.as_deref() else {
        bail!("--live needs --map FILE");
    };
    let a = &config.adapter;
    let trigger_text = args.trigger.clone().unwrap_or(a.live_trigger.clone());
    let trigger: LiveTrigger = trigger_text
        .parse()
        .with_context(|| "config key adapter.live_trigger (or --trigger)")?;
    let builder = FrameBuilderConfig::default();
    let live_config = LiveConfig {
        trigger,
        period_ms: a.live_period_ms,
        stale_after_cycles: a.stale_after_cycles,
        warmup_cycles: a.start_step as u64,
        builder,
    };
    let map = LiveMap::load(map_path, args.route.as_deref(), builder)?;
    tracing::info!(
        stage = STAGE,
        map = %map_path.display(),
        route = ?args.route,
        route_derived = map.route_derived(),
        trigger = %trigger_text,
        "live feed"
    );
    let deadline_ns = deadline_ns(args, config)?;
    let names = &config.services;
    let ipc = Ipc::open(ipc_settings, STAGE)?;
    let frames = ipc.publisher::<PerceptionFrame>(&names.perception_frame)?;
    let egos = ipc.subscriber::<EgoStatus>(&names.ego_status)?;
    let objects = ipc.subscriber::<ObjectList>(&names.object_list)?;
    egos.connect()?;
    objects.connect()?;
    let mut feed = LiveFeed::new(map, live_config);
    let mut watcher =
        (a.map_poll_ms > 0).then(|| MapWatcher::new(map_path, args.route.as_deref(), builder));
    let mut merge = StepMerge::new();
    let period_ns = a.live_period_ms.saturating_mul(1_000_000);
    let poll_ns = a.map_poll_ms.saturating_mul(1_000_000);
    let start_ns = monotonic_ns();
    let next_tick_ns = Cell::new(start_ns + period_ns);
    let next_poll_ns = Cell::new(start_ns + poll_ns);
    let mut build_errors: u64 = 0;
    let watching = watcher.is_some();
    tracing::info!(stage = STAGE, "waiting for EgoStatus and ObjectList");

    let exit = run_event_loop(
        &[&egos, &objects],
        || {
            let poll = watching.then(|| next_poll_ns.get());
            let tick = (trigger == LiveTrigger::Timer).then(|| next_tick_ns.get());
            match (poll, tick) {
                (Some(p), Some(t)) => Some(p.min(t)),
                (p, t) => p.or(t),
            }
        },
        |_wake| {
            let now = monotonic_ns();
            // a map swap lands between two cycles
            if let Some(w) = watcher.as_mut() {
                match w.take_loaded() {
                    Some(Ok(m)) => {
                        tracing::info!(stage = STAGE, map = %m.path().display(), "map reloaded");
                        feed.replace_map(m);
                    }
                    Some(Err(e)) => {
                        tracing::warn!(stage = STAGE, "map refused, the old one serves: {e}");
                    }
                    None => {}
                }
                if now >= next_poll_ns.get() {
                    w.poll();
                    next_poll_ns.set(now + poll_ns);
                }
            }
            let mut publish = |feed: &mut LiveFeed| -> Result<(), ipc_link::LinkError> {
                publish_cycle(feed, &frames, deadline_ns, &mut build_errors)
            };
            match trigger {
                LiveTrigger::EgoStatus => {
                    egos.consume_events()?;
                    objects.consume_events()?;
                    merge.pump(
                        &mut feed,
                        || Ok(egos.take()?.map(|e| *e)),
                        |out| {
                            Ok(match objects.take()? {
                                Some(l) => {
                                    copy_object_list(&l, out);
                                    true
                                }
                                None => false,
                            })
                        },
                        &mut publish,
                    )?;
                }
                LiveTrigger::Timer => {
                    objects.drain(|l| {
                        let _ = feed.on_object_list(l);
                        Ok(())
                    })?;
                    egos.drain(|e| {
                        let _ = feed.on_ego_status(e);
                        Ok(())
                    })?;
                    if now >= next_tick_ns.get() {
                        publish(&mut feed)?;
                        // a late wake-up skips the ticks it missed rather than bursting
                        let next = next_tick_ns.get() + period_ns;
                        next_tick_ns.set(if next <= now { now + period_ns } else { next });
                    }
                }
            }
            Ok(LoopControl::Continue)
        },
    )?;
    let c = feed.counters();
    tracing::info!(
        stage = STAGE,
        ?exit,
        frames = c.frames,
        stale_frames = c.stale_frames,
        truncated_frames = c.truncated_frames,
        ego_accepted = c.ego_accepted,
        ego_refused = c.ego_refused,
        ego_lost = c.ego_lost,
        objects_accepted = c.objects_accepted,
        objects_refused = c.objects_refused,
        objects_lost = c.objects_lost,
        tracks_dropped = c.tracks_dropped,
        map_reloads = c.map_reloads,
        build_errors,
        "live feed stopped"
    );
    Ok(())
}

/// One cycle of the feed into a loaned frame, published when the cycle made one. A frame that
/// cannot be built is logged and counted, never a crash.
fn publish_cycle(
    feed: &mut LiveFeed,
    frames: &LinkPublisher<PerceptionFrame>,
    deadline_ns: u64,
    build_errors: &mut u64,
) -> Result<(), ipc_link::LinkError> {
    let started_ns = monotonic_ns();
    // the feed clears every byte of the frame before filling it
    let mut frame = frames.loan_for_overwrite()?;
    match feed.cycle(&mut frame) {
        Ok(CycleOutcome::Frame { .. }) => {
            let stamp = frame.header.stamp_mut(Stage::Adapter);
            stamp.received_ns = started_ns;
            let published_ns = monotonic_ns();
            stamp.published_ns = published_ns;
            frame.header.deadline_ns = published_ns + deadline_ns;
            frame.send()?;
        }
        Ok(CycleOutcome::NoEgoYet | CycleOutcome::WarmingUp { .. }) => {}
        Err(e) => {
            *build_errors += 1;
            tracing::error!(
                stage = STAGE,
                build_errors = *build_errors,
                "frame not built: {e}"
            );
        }
    }
    Ok(())
}
