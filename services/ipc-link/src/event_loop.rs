//! The one loop every stage runs: sleep in an iceoryx2 WaitSet until a link's event arrives or
//! the caller's next deadline passes, then hand control to the caller. No polling, no sleeps;
//! SIGINT and SIGTERM end the loop (the WaitSet sees them), so the caller drops its ports and
//! iceoryx2 removes the shared memory.

use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use ipc_types::ZeroCopySend;

use crate::error::LinkError;
use crate::link::LinkSubscriber;

/// Most subscribers one loop watches; a stage has two at most.
pub const MAX_ATTACHMENTS: usize = 8;

/// Something the loop can sleep on: a link's receiving end.
pub trait Wakeable {
    #[doc(hidden)]
    fn wake_listener(&self) -> &Listener<ipc::Service>;
}

impl<T: core::fmt::Debug + ZeroCopySend + 'static> Wakeable for LinkSubscriber<T> {
    fn wake_listener(&self) -> &Listener<ipc::Service> {
        self.listener()
    }
}

/// Why the loop woke: which attachments (by index in the slice given to
/// [`run_event_loop`]) had events, and whether the caller's deadline has passed.
#[derive(Debug, Clone, Copy, Default)]
pub struct Wake {
    fired: [bool; MAX_ATTACHMENTS],
    /// The deadline returned by `next_deadline_ns` has passed.
    pub deadline_passed: bool,
}

impl Wake {
    /// Whether attachment `index` had an event.
    pub fn has_data(&self, index: usize) -> bool {
        self.fired.get(index).copied().unwrap_or(false)
    }
}

/// What the caller wants after handling a wake.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopControl {
    Continue,
    Stop,
}

/// How the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopExit {
    /// The caller returned [`LoopControl::Stop`].
    Stopped,
    /// SIGINT.
    Interrupt,
    /// SIGTERM.
    Terminate,
}

/// Sleeps until one of `subscribers` has an event or the monotonic time returned by
/// `next_deadline_ns` (nanoseconds, [`ipc_types::monotonic_ns`]) passes, then calls `on_wake`.
/// `next_deadline_ns` is asked before every sleep, so a stage can wake at each frame's deadline
/// (the safety stage) or at the next replay step (the adapter). `on_wake` must drain the
/// subscribers that fired, or the WaitSet wakes again at once.
pub fn run_event_loop(
    subscribers: &[&dyn Wakeable],
    mut next_deadline_ns: impl FnMut() -> Option<u64>,
    mut on_wake: impl FnMut(&Wake) -> Result<LoopControl, LinkError>,
) -> Result<LoopExit, LinkError> {
    if subscribers.len() > MAX_ATTACHMENTS {
        return Err(LinkError::waitset(
            "attach",
            crate::error::Stated(format!(
                "{} attachments, at most {MAX_ATTACHMENTS}",
                subscribers.len()
            )),
        ));
    }
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| LinkError::waitset("create", e))?;
    let mut guards = Vec::with_capacity(subscribers.len());
    for s in subscribers {
        guards.push(
            waitset
                .attach_notification(s.wake_listener())
                .map_err(|e| LinkError::waitset("attach notification", e))?,
        );
    }
    // A WaitSet with nothing attached refuses to wait; a pure timer (a feed with no answers to
    // wait for) still needs one attachment, so give it an interval far beyond any deadline.
    let _keepalive = if guards.is_empty() {
        Some(
            waitset
                .attach_interval(Duration::from_secs(3600))
                .map_err(|e| LinkError::waitset("attach interval", e))?,
        )
    } else {
        None
    };
    loop {
        let deadline = next_deadline_ns();
        let timeout = match deadline {
            Some(d) => Duration::from_nanos(d.saturating_sub(ipc_types::monotonic_ns())),
            None => Duration::MAX,
        };
        let mut wake = Wake::default();
        let result = waitset
            .wait_and_process_once_with_timeout(
                |id| {
                    for (i, g) in guards.iter().enumerate() {
                        if id.has_event_from(g) {
                            wake.fired[i] = true;
                        }
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(|e| LinkError::waitset("wait", e))?;
        match result {
            WaitSetRunResult::Interrupt => return Ok(LoopExit::Interrupt),
            WaitSetRunResult::TerminationRequest => return Ok(LoopExit::Terminate),
            WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => {}
        }
        wake.deadline_passed = deadline.is_some_and(|d| ipc_types::monotonic_ns() >= d);
        if on_wake(&wake)? == LoopControl::Stop {
            return Ok(LoopExit::Stopped);
        }
    }
}
