//! Starts, supervises and stops the pipeline from `config/planner.toml`; reads run stamps into
//! latency reports; runs the same frames through the libraries in one process (the reference
//! the process tests and the benchmark compare against); plays a scenario into the live feed
//! as a vehicle would ([`run_replay_feed`], the `replay-publisher` binary), or in lock-step
//! ([`LiveClient`]: a simulator driving the processes).
//!
//! ```no_run
//! use launcher::{Feed, LaunchOptions, StageBinaries, launch};
//! # fn main() -> anyhow::Result<()> {
//! let bins = StageBinaries::find(None)?;
//! let mut options = LaunchOptions::new("config/planner.toml".into());
//! options.feed = Feed::Replay("../shared/data/real/some.json".into());
//! let outcome = launch(&bins, &options)?;
//! println!("{}", launcher::format_report(&launcher::read_run(&outcome.run_file)?));
//! # Ok(()) }
//! ```

mod bins;
mod error;
mod inproc;
mod live_client;
mod replay_feed;
mod report;
mod restart;
mod supervise;

pub use bins::{STAGE_BINARIES, StageBinaries};
pub use error::LauncherError;
pub use inproc::{InProcessChain, InProcessTimes};
pub use live_client::LiveClient;
pub use replay_feed::{ReplayFeedOptions, ReplayFeedReport, run_replay_feed};
pub use report::{
    LatencyRow, LatencyStats, Run, format_plan_summary, format_report, latency_rows, read_run,
};
pub use restart::{Restart, RestartPolicy};
pub use supervise::{Feed, LaunchOptions, LaunchOutcome, StageExit, launch};
