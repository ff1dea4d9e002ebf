//! The replay publisher: plays a scenario file into the live feed the way a vehicle's
//! perception would, one EgoStatus and one ObjectList per scenario step (the ObjectList first,
//! so a step-synchronous adapter builds each frame from its own step's objects), and takes the
//! SafeTrajectories back. From step 0: the adapter's first `[adapter].start_step` cycles only
//! fill its histories, as replay's first steps do, so with `live_trigger = "ego_status"` the
//! frames (and plans) are the replayed ones bit for bit.

use std::cell::Cell;

use crate::LauncherError;
use crate::live_client::{SEND_TIMEOUT, live_pipeline_ready, wait_for_live_pipeline};
use ipc_link::{Ipc, IpcSettings, LoopControl, LoopExit, PlannerConfig, run_event_loop};
use ipc_types::{EgoStatus, ObjectList, SafeTrajectory, Zeroable, monotonic_ns};
use perception_adapter::{
    FrameBuilderConfig, ReplayDecision, ReplayInputs, ReplayMode, ReplaySchedule,
};
use scenario::Scenario;

/// How to play the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayFeedOptions {
    /// `AsFastAsPossible`: the next step goes out once the plan of the last frame is back;
    /// `RealTime` / `Speedup`: at the scenario's steps in wall time.
    pub mode: ReplayMode,
    /// Observers (a test) to wait for on PerceptionFrame and SafeTrajectory before the first
    /// message goes out.
    pub extra_subscribers: usize,
    /// Play at most this many steps (from step 0).
    pub max_steps: Option<usize>,
}

impl Default for ReplayFeedOptions {
    fn default() -> Self {
        Self {
            mode: ReplayMode::AsFastAsPossible,
            extra_subscribers: 0,
            max_steps: None,
        }
    }
}

/// What a replay feed sent and got back.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayFeedReport {
    /// Steps published (one EgoStatus and one ObjectList each).
    pub steps: u64,
    /// Frames the adapter was to build (steps past its warm-up).
    pub frames_expected: u64,
    pub plans: u64,
}

/// Plays `scenario` into the live feed of the pipeline on `ipc` and hands every SafeTrajectory
/// to `on_plan` in the order it arrives. Waits at start until the adapter (live mode) and the
/// chain have attached; fails when a plan is missing, duplicated or out of order, or does not
/// come within `[adapter].answer_timeout_ms`.
pub fn run_replay_feed(
    config: &PlannerConfig,
    ipc_settings: &IpcSettings,
    scenario: &Scenario,
    options: ReplayFeedOptions,
    mut on_plan: impl FnMut(&SafeTrajectory),
) -> Result<ReplayFeedReport, LauncherError> {
    let mut inputs =
        ReplayInputs::new(scenario, FrameBuilderConfig::default()).map_err(|source| {
            LauncherError::Scenario {
                id: scenario.id.clone(),
                source,
            }
        })?;
    let ego = scenario.ego();
    // a vehicle without localisation sends nothing: steps without the ego are skipped
    let mut steps: Vec<usize> = (0..scenario.num_steps)
        .filter(|&t| ego.is_valid(t))
        .collect();
    if let Some(m) = options.max_steps {
        steps.truncate(m);
    }
    let total = steps.len() as u64;
    let warmup = config.adapter.start_step as u64;
    let frames_expected = total.saturating_sub(warmup);

    let ipc = Ipc::open(ipc_settings, "replay-publisher")?;
    let names = &config.services;
    let egos = ipc.publisher::<EgoStatus>(&names.ego_status)?;
    let objects = ipc.publisher::<ObjectList>(&names.object_list)?;
    let answers = ipc.subscriber::<SafeTrajectory>(&names.safe_trajectory)?;
    answers.connect()?;
    let extra = options.extra_subscribers;

    wait_for_live_pipeline(config, ipc_settings, &egos, &objects, &answers, || {
        live_pipeline_ready(&ipc, names, &egos, &objects, &answers, extra)
    })?;
    tracing::info!(scenario = %scenario.id, steps = total, frames_expected, "replay feed ready");
    let max_in_flight = match options.mode {
        ReplayMode::AsFastAsPossible => 1,
        _ => (ipc_settings.subscriber_buffer as u64)
            .saturating_sub(1)
            .max(1),
    };
    let mut schedule = ReplaySchedule::new(options.mode, scenario.dt_s, total, Some(max_in_flight));
    let answer_timeout_ns = config.adapter.answer_timeout_ms.saturating_mul(1_000_000);
    let mut published: u64 = 0;
    let mut plans: u64 = 0;
    let mut last_progress_ns = monotonic_ns();
    let mut problem: Option<String> = None;
    let next_wake_ns = Cell::new(Some(monotonic_ns()));
    let mut ego_status = EgoStatus::default();
    let mut object_list = ObjectList::boxed_zeroed();

    let exit = run_event_loop(
        &[&answers],
        || next_wake_ns.get(),
        |_wake| {
            answers.drain(|plan| {
                let expected = plans + 1;
                if plan.header.frame_id != expected && problem.is_none() {
                    problem = Some(format!(
                        "SafeTrajectory for frame {} arrived when frame {expected} was next",
                        plan.header.frame_id
                    ));
                }
                plans += 1;
                last_progress_ns = monotonic_ns();
                on_plan(plan);
                Ok(())
            })?;
            if problem.is_some() {
                return Ok(LoopControl::Stop);
            }
            loop {
                let now = monotonic_ns();
                // warm-up steps are done when sent: they make no frame to wait for
                let completed = published.min(warmup) + plans;
                match schedule.decide(now, published, completed) {
                    ReplayDecision::Publish => {
                        let t = steps[published as usize];
                        if let Err(e) = inputs.fill(t, &mut ego_status, &mut object_list) {
                            problem = Some(format!("step {t}: {e}"));
                            return Ok(LoopControl::Stop);
                        }
                        // the objects first: the adapter builds the frame when the ego comes
                        objects.send_copy_to_all(&object_list, SEND_TIMEOUT)?;
                        egos.send_copy_to_all(&ego_status, SEND_TIMEOUT)?;
                        schedule.mark_published(monotonic_ns());
                        published += 1;
                        last_progress_ns = monotonic_ns();
                    }
                    ReplayDecision::WaitUntil { deadline_ns } => {
                        next_wake_ns.set(Some(deadline_ns));
                        return Ok(LoopControl::Continue);
                    }
                    ReplayDecision::WaitForChain | ReplayDecision::Done => {
                        if published >= total && plans >= frames_expected {
                            return Ok(LoopControl::Stop);
                        }
                        let give_up_ns = last_progress_ns + answer_timeout_ns;
                        if now >= give_up_ns {
                            problem = Some(format!(
                                "no SafeTrajectory for frame {} within adapter.answer_timeout_ms \
                                 = {} (is the adapter in live mode with live_trigger = \
                                 \"ego_status\"?)",
                                plans + 1,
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
        ?exit,
        "sent {published} of {total} steps, {plans} plans back"
    );
    if let Some(p) = problem {
        return Err(LauncherError::Live(p));
    }
    if exit != LoopExit::Stopped {
        return Err(LauncherError::Live(format!(
            "stopped by a signal after {published} steps and {plans} plans"
        )));
    }
    Ok(ReplayFeedReport {
        steps: published,
        frames_expected,
        plans,
    })
}
