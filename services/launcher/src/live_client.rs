//! The vehicle's side of the live feed, one cycle at a time: publish the ObjectList and the
//! EgoStatus of a step, take the SafeTrajectory of the frame they make. For a client that
//! steps in lock-step with the pipeline (a simulator in the loop, a test) against an adapter
//! with `live_trigger = "ego_status"`; the replay publisher ([`crate::run_replay_feed`]) shares
//! its start-up wait.

use crate::LauncherError;
use ipc_link::{
    Ipc, IpcSettings, LinkPublisher, LinkSubscriber, LoopControl, LoopExit, PlannerConfig,
    ServiceNames, run_event_loop,
};
use ipc_types::{
    EgoStatus, FeatureTensors, ObjectList, PerceptionFrame, PlanCandidates, SafeTrajectory,
    Zeroable, monotonic_ns,
};

/// Whether the live pipeline is up: the adapter (live mode) subscribed to both inputs, every
/// link of the chain with its publisher and subscriber, and `extra` observers beyond the
/// chain's own on PerceptionFrame and SafeTrajectory.
pub(crate) fn live_pipeline_ready(
    ipc: &Ipc,
    names: &ServiceNames,
    egos: &LinkPublisher<EgoStatus>,
    objects: &LinkPublisher<ObjectList>,
    answers: &LinkSubscriber<SafeTrajectory>,
    extra: usize,
) -> bool {
    egos.subscriber_count() >= 1
        && objects.subscriber_count() >= 1
        && ipc.subscriber_count::<PerceptionFrame>(&names.perception_frame) >= 2 + extra
        && ipc.subscriber_count::<FeatureTensors>(&names.feature_tensors) >= 1
        && ipc.subscriber_count::<PlanCandidates>(&names.plan_candidates) >= 1
        && ipc.publisher_count::<PerceptionFrame>(&names.perception_frame) >= 1
        && ipc.publisher_count::<FeatureTensors>(&names.feature_tensors) >= 1
        && ipc.publisher_count::<PlanCandidates>(&names.plan_candidates) >= 1
        && answers.publisher_count() >= 1
        && answers.subscriber_count() > extra
}

/// Waits (on a 20 ms WaitSet tick) until `ready()` holds, at most `[adapter].startup_timeout_ms`;
/// then attaches the input publishers to the adapter's ports, so the first sends wait for a
/// full buffer instead of dropping (a publisher only blocks on receivers it has attached).
pub(crate) fn wait_for_live_pipeline(
    config: &PlannerConfig,
    settings: &IpcSettings,
    egos: &LinkPublisher<EgoStatus>,
    objects: &LinkPublisher<ObjectList>,
    answers: &LinkSubscriber<SafeTrajectory>,
    mut ready: impl FnMut() -> bool,
) -> Result<(), LauncherError> {
    let deadline_ns = monotonic_ns() + config.adapter.startup_timeout_ms.saturating_mul(1_000_000);
    let mut is_ready = ready();
    if !is_ready {
        let exit = run_event_loop(
            &[answers],
            || Some((monotonic_ns() + 20_000_000).min(deadline_ns)),
            |_| {
                answers.drain(|_| Ok(()))?;
                is_ready = ready();
                Ok(if is_ready || monotonic_ns() >= deadline_ns {
                    LoopControl::Stop
                } else {
                    LoopControl::Continue
                })
            },
        )?;
        if exit != LoopExit::Stopped {
            return Err(LauncherError::Live(format!(
                "stopped during start-up ({exit:?})"
            )));
        }
        if !is_ready {
            return Err(LauncherError::Live(format!(
                "the live pipeline did not come up within adapter.startup_timeout_ms = {} \
                 (is `launcher run --live` running with this prefix, {}?)",
                config.adapter.startup_timeout_ms, settings.prefix
            )));
        }
    }
    egos.refresh_connections()?;
    objects.refresh_connections()?;
    Ok(())
}

/// How long an input may take to reach every subscriber.
pub(crate) const SEND_TIMEOUT: core::time::Duration = core::time::Duration::from_secs(10);

/// A lock-step client of the live feed. Single-threaded, like every iceoryx2 port here: keep
/// it on the thread that made it.
pub struct LiveClient {
    // the ports hang off the node: dropped before it
    egos: LinkPublisher<EgoStatus>,
    objects: LinkPublisher<ObjectList>,
    answers: LinkSubscriber<SafeTrajectory>,
    _ipc: Ipc,
    answer_timeout_ns: u64,
    /// Frames answered so far: the next answer must be for frame `answered + 1`.
    answered: u64,
    answer: Box<SafeTrajectory>,
}

impl core::fmt::Debug for LiveClient {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LiveClient")
            .field("answered", &self.answered)
            .finish_non_exhaustive()
    }
}

impl LiveClient {
    /// Opens the input publishers and the SafeTrajectory subscriber on the pipeline of
    /// `settings` (its prefix) and waits until the live pipeline is up.
    pub fn connect(
        config: &PlannerConfig,
        settings: &IpcSettings,
        node_name: &str,
    ) -> Result<Self, LauncherError> {
        let ipc = Ipc::open(settings, node_name)?;
        let names = &config.services;
        let egos = ipc.publisher::<EgoStatus>(&names.ego_status)?;
        let objects = ipc.publisher::<ObjectList>(&names.object_list)?;
        let answers = ipc.subscriber::<SafeTrajectory>(&names.safe_trajectory)?;
        answers.connect()?;
        wait_for_live_pipeline(config, settings, &egos, &objects, &answers, || {
            live_pipeline_ready(&ipc, names, &egos, &objects, &answers, 0)
        })?;
        Ok(Self {
            egos,
            objects,
            answers,
            _ipc: ipc,
            answer_timeout_ns: config.adapter.answer_timeout_ms.saturating_mul(1_000_000),
            answered: 0,
            answer: SafeTrajectory::boxed_zeroed(),
        })
    }

    /// Publishes one step's inputs, the ObjectList first (a step-synchronous adapter builds
    /// the frame when the EgoStatus comes, from the objects sent before it).
    pub fn send(&self, ego: &EgoStatus, objects: &ObjectList) -> Result<(), LauncherError> {
        self.objects.send_copy_to_all(objects, SEND_TIMEOUT)?;
        self.egos.send_copy_to_all(ego, SEND_TIMEOUT)?;
        Ok(())
    }

    /// Waits for the SafeTrajectory of the next frame (at most `[adapter].answer_timeout_ms`)
    /// and returns it; fails on a timeout, a signal, or an answer for another frame.
    pub fn next_answer(&mut self) -> Result<&SafeTrajectory, LauncherError> {
        let expected = self.answered + 1;
        let give_up_ns = monotonic_ns() + self.answer_timeout_ns;
        let mut got: Option<u64> = None;
        let exit = run_event_loop(
            &[&self.answers],
            || Some(give_up_ns),
            |_| {
                if got.is_none() {
                    self.answers.consume_events()?;
                    if let Some(plan) = self.answers.take()? {
                        got = Some(plan.header.frame_id);
                        *self.answer = *plan;
                    }
                }
                Ok(if got.is_some() || monotonic_ns() >= give_up_ns {
                    LoopControl::Stop
                } else {
                    LoopControl::Continue
                })
            },
        )?;
        if exit != LoopExit::Stopped {
            return Err(LauncherError::Live(format!(
                "stopped by a signal while waiting for the plan of frame {expected}"
            )));
        }
        match got {
            None => Err(LauncherError::Live(format!(
                "no SafeTrajectory for frame {expected} within adapter.answer_timeout_ms = {} \
                 (is the adapter in live mode with live_trigger = \"ego_status\"?)",
                self.answer_timeout_ns / 1_000_000
            ))),
            Some(id) if id != expected => Err(LauncherError::Live(format!(
                "SafeTrajectory for frame {id} arrived when frame {expected} was next"
            ))),
            Some(_) => {
                self.answered = expected;
                Ok(&self.answer)
            }
        }
    }

    /// Frames answered so far.
    pub fn answered(&self) -> u64 {
        self.answered
    }
}
