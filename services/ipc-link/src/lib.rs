//! The iceoryx2 links between stages: publish-subscribe plus event services, WaitSet loops,
//! loan-in-place helpers, signals; request-response control services ([`ControlServer`],
//! [`ControlClient`]). The only crate that names iceoryx2 API details; the stage
//! binaries open [`Ipc`], create [`LinkPublisher`]s and [`LinkSubscriber`]s and run
//! [`run_event_loop`].
//!
//! ```no_run
//! use ipc_link::{Ipc, IpcSettings, LoopControl, run_event_loop};
//! use ipc_types::SafeTrajectory;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let ipc = Ipc::open(&IpcSettings::default(), "example")?;
//! let sub = ipc.subscriber::<SafeTrajectory>("emoe/safe_trajectory")?;
//! let exit = run_event_loop(&[&sub], || None, |_wake| {
//!     sub.drain(|plan| {
//!         println!("frame {}", plan.header.frame_id);
//!         Ok(())
//!     })?;
//!     Ok(LoopControl::Continue)
//! })?;
//! println!("stopped: {exit:?}");
//! # Ok(())
//! # }
//! ```

mod compat;
mod config;
mod control;
mod counters;
mod error;
mod event_loop;
mod link;
mod run_file;
mod shm;

pub use config::{
    AdapterConfig, ConfigError, InferenceConfig, IpcSettings, PipelineConfig, PlannerConfig,
    SafetyConfig, ServiceNames, SupervisionConfig, TensorizerSection,
};
pub use control::{
    ControlClient, ControlMessage, ControlServer, HeldRequest, MAX_ACTIVE_REQUESTS_PER_CLIENT,
    MAX_CONTROL_CLIENTS, PendingReply,
};
pub use counters::StageCounters;
pub use error::{Cause, LinkError, Stated};
pub use event_loop::{LoopControl, LoopExit, Wake, Wakeable, run_event_loop};
pub use link::{
    DomainCleanup, Ipc, LinkPublisher, LinkSubscriber, Loan, Received, catch_termination_signals,
};
pub use run_file::{
    RunEvent, RunFileError, RunFileWriter, RunRecord, append_run_event, last_answered_frame_id,
    read_run_events, read_run_file, reason_names, status_name,
};
pub use shm::{ShmMapping, mapping_of};

/// Logging of a stage process: `RUST_LOG` or `info` (ONNX Runtime's chatter at `warn`), to
/// stderr, which the launcher passes through. Every stage binary calls this once at start.
pub fn init_stage_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,ort=warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}
