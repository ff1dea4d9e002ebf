//! The launcher library's errors: starting and supervising the pipeline, finding the stage
//! binaries, the in-process chain, the live client and run files. Each names what failed and
//! keeps its cause as the source.

use std::path::PathBuf;

/// What went wrong in [`crate::launch`], [`crate::run_replay_feed`], [`crate::StageBinaries`],
/// [`crate::InProcessChain`], [`crate::LiveClient`] or [`crate::read_run`].
#[derive(Debug, thiserror::Error)]
pub enum LauncherError {
    #[error(
        "stage binary {0} not found; build the stages with `cargo build --release -p \
         perception-adapter -p tensorizer -p inference -p safety -p launcher` (or point \
         EMOE_BIN_DIR at them)"
    )]
    MissingBinary(PathBuf),
    #[error("cannot tell the launcher's own directory")]
    OwnDirectory(#[source] Option<std::io::Error>),
    #[error(transparent)]
    Tensorizer(#[from] tensorizer::SectionError),
    #[error(transparent)]
    SafetySection(#[from] safety::SectionError),
    #[error("config key safety.post_processor")]
    Safety(#[source] safety::SafetyError),
    #[error(
        "loading the model {path} (run `source scripts/env.sh` for ORT_DYLIB_PATH and export the \
         model if it is missing)"
    )]
    Model {
        path: PathBuf,
        #[source]
        source: inference::LoadError,
    },
    /// A frame the in-process chain could not take through (the pipeline answers those with a
    /// fallback; the in-process chain is for valid input).
    #[error(transparent)]
    Chain(#[from] chain::ChainError),
    #[error(transparent)]
    Link(#[from] ipc_link::LinkError),
    #[error("run file")]
    RunFile(#[from] ipc_link::RunFileError),
    /// The live pipeline did not answer as it should: a timeout, a signal, another frame.
    #[error("{0}")]
    Live(String),
    #[error(transparent)]
    Config(#[from] ipc_link::ConfigError),
    /// A section of the config that the stages would refuse, found before any stage starts.
    #[error("{}", path.display())]
    InConfig {
        path: PathBuf,
        #[source]
        source: Box<LauncherError>,
    },
    #[error("{what} {} does not exist", path.display())]
    Missing { what: &'static str, path: PathBuf },
    #[error("--record needs {}: `cargo build --release -p recorder`", .0.display())]
    MissingRecorder(PathBuf),
    #[error("{what} {}", path.display())]
    Io {
        what: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("registering the signal handlers")]
    Signals(#[source] std::io::Error),
    #[error("scenario {id}")]
    Scenario {
        id: String,
        #[source]
        source: perception_adapter::BuildError,
    },
    /// The pipeline ended on a failure: a stage out of restarts, the feed failing, ... (the
    /// message names the stage).
    #[error("{0}")]
    Pipeline(String),
}
