//! Hot-swap: one model serves while a side thread loads and validates the next; the serving
//! thread swaps it in only between two frames.
//!
//! A new model arrives by atomic rename over the configured path (the side thread polls the
//! file's identity: device, inode, size, mtime) or by an explicit request: [`ModelSlot::request_load`]
//! (the stage's control service; the swap event names the request) or [`SwapRequester::request`]
//! (any thread). It goes through the whole of [`Model::load`] on the side thread: file
//! structure, contract hash, inputs and outputs, warm-up on the golden input. Only a model that
//! passed is handed over; a refused file is reported and the old model keeps serving. The old
//! model is dropped on the side thread too, so releasing a session never lands on a frame.

use crate::error::{InferError, LoadError};
use crate::model::{InferStats, InferenceConfig, Model};
use ipc_types::{FeatureTensors, PlanCandidates};
use std::collections::VecDeque;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::thread::JoinHandle;
use std::time::Duration;

/// How the side thread looks for new models.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HotSwapConfig {
    /// Poll the configured model path this often; `None`: only on request. A changed file is
    /// loaded once it has looked the same on two polls in a row, so a file written in place is
    /// not read half-written (an atomic rename is stable at once).
    pub poll_interval_ms: Option<u64>,
}

impl Default for HotSwapConfig {
    /// Polls every 500 ms: a model swap is not urgent, and a stat twice a second costs nothing.
    fn default() -> Self {
        HotSwapConfig {
            poll_interval_ms: Some(500),
        }
    }
}

/// Names one load asked for with [`ModelSlot::request_load`]; its [`SwapEvent`] carries it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct LoadId(pub u64);

/// What happened to a candidate model, reported on the serving thread.
#[derive(Debug, Clone, PartialEq)]
pub enum SwapEvent {
    /// The new model serves from this frame on.
    Swapped {
        old_version: String,
        new_version: String,
        path: PathBuf,
        /// The request it answers; `None` for a rename (or a [`SwapRequester`] request).
        request: Option<LoadId>,
    },
    /// The file was refused; the old model keeps serving.
    Refused {
        path: PathBuf,
        error: LoadError,
        request: Option<LoadId>,
    },
}

/// Why a swap request could not be sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SwapRequestError {
    #[error("the model loader thread has stopped")]
    LoaderGone,
}

/// The verdict of one requested load: the validated model's version, or why it was refused.
pub type SwapVerdict = Result<String, LoadError>;

enum Command {
    Load {
        path: PathBuf,
        reply: Option<Sender<SwapVerdict>>,
        id: Option<LoadId>,
    },
    Dispose(Box<Model>),
    Stop,
}

enum Ready {
    Model {
        model: Box<Model>,
        id: Option<LoadId>,
    },
    Refused {
        path: PathBuf,
        error: LoadError,
        id: Option<LoadId>,
    },
}

/// A cloneable handle that asks the side thread to load a model (from a control service, say).
#[derive(Debug, Clone)]
pub struct SwapRequester {
    tx: Sender<Command>,
}

impl SwapRequester {
    /// Asks for `path` (`None`: the configured path) to be loaded and validated. The returned
    /// receiver gets the verdict once validation ends; a validated model serves from the next
    /// [`ModelSlot::begin_frame`] after the verdict was sent.
    pub fn request(
        &self,
        path: Option<PathBuf>,
    ) -> Result<Receiver<SwapVerdict>, SwapRequestError> {
        let (reply, verdict) = mpsc::channel();
        self.tx
            .send(Command::Load {
                path: path.unwrap_or_default(),
                reply: Some(reply),
                id: None,
            })
            .map_err(|_| SwapRequestError::LoaderGone)?;
        Ok(verdict)
    }
}

impl core::fmt::Debug for Command {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Command::Load { path, .. } => write!(f, "Load({})", path.display()),
            Command::Dispose(m) => write!(f, "Dispose({})", m.version()),
            Command::Stop => f.write_str("Stop"),
        }
    }
}

/// The serving model plus the side thread that prepares the next one.
pub struct ModelSlot {
    current: Model,
    ready_rx: Receiver<Ready>,
    cmd_tx: Sender<Command>,
    thread: Option<JoinHandle<()>>,
    // Preallocated so recording an event does not allocate on a frame.
    events: VecDeque<SwapEvent>,
    swaps: u64,
    refusals: u64,
    next_load_id: u64,
}

const MAX_QUEUED_EVENTS: usize = 64;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FileIdentity {
    dev: u64,
    ino: u64,
    size: u64,
    mtime_ns: i128,
}

fn identity(path: &Path) -> Option<FileIdentity> {
    let m = std::fs::metadata(path).ok()?;
    Some(FileIdentity {
        dev: m.dev(),
        ino: m.ino(),
        size: m.size(),
        mtime_ns: i128::from(m.mtime()) * 1_000_000_000 + i128::from(m.mtime_nsec()),
    })
}

fn loader_thread(
    config: InferenceConfig,
    hot: HotSwapConfig,
    cmd_rx: Receiver<Command>,
    ready_tx: Sender<Ready>,
    loaded: Option<FileIdentity>,
) {
    // `attempted`: the identity last loaded or refused, so a bad file is refused once, not on
    // every poll. `seen`: the previous poll's observation, for the two-polls-stable rule.
    let mut attempted = loaded;
    let mut seen = loaded;
    let poll = hot.poll_interval_ms.map(Duration::from_millis);
    let load = |path: &Path, id: Option<LoadId>| -> Ready {
        match Model::load_path(&config, path) {
            Ok(m) => Ready::Model {
                model: Box::new(m),
                id,
            },
            Err(error) => {
                tracing::error!(path = %path.display(), "model refused, the old one keeps serving: {error}");
                Ready::Refused {
                    path: path.to_path_buf(),
                    error,
                    id,
                }
            }
        }
    };
    loop {
        let cmd = match poll {
            Some(p) => cmd_rx.recv_timeout(p),
            None => cmd_rx.recv().map_err(|_| RecvTimeoutError::Disconnected),
        };
        match cmd {
            Ok(Command::Load { path, reply, id }) => {
                let path = if path.as_os_str().is_empty() {
                    config.model_path.clone()
                } else {
                    path
                };
                if path == config.model_path {
                    attempted = identity(&path);
                    seen = attempted;
                }
                let ready = load(&path, id);
                let verdict = match &ready {
                    Ready::Model { model, .. } => Ok(model.version().to_string()),
                    Ready::Refused { error, .. } => Err(error.clone()),
                };
                // Hand over before replying: once the requester has its verdict, the very next
                // `begin_frame` sees the model (or the refusal).
                if ready_tx.send(ready).is_err() {
                    return;
                }
                if let Some(reply) = reply {
                    // The requester may have stopped waiting; the swap still happens.
                    let _ = reply.send(verdict);
                }
            }
            Ok(Command::Dispose(old)) => drop(old),
            Ok(Command::Stop) | Err(RecvTimeoutError::Disconnected) => return,
            Err(RecvTimeoutError::Timeout) => {
                let now = identity(&config.model_path);
                let stable = now.is_some() && now == seen;
                seen = now;
                if stable && now != attempted {
                    attempted = now;
                    tracing::info!(path = %config.model_path.display(), "model file changed, loading it");
                    if ready_tx.send(load(&config.model_path, None)).is_err() {
                        return;
                    }
                }
            }
        }
    }
}

impl ModelSlot {
    /// Loads the configured model on this thread (an error here means nothing can serve) and
    /// starts the side thread.
    pub fn start(config: InferenceConfig, hot: HotSwapConfig) -> Result<ModelSlot, LoadError> {
        let loaded = identity(&config.model_path);
        let current = Model::load(&config)?;
        let (cmd_tx, cmd_rx) = mpsc::channel();
        let (ready_tx, ready_rx) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("model-loader".into())
            .spawn(move || loader_thread(config, hot, cmd_rx, ready_tx, loaded))
            .map_err(|e| LoadError::Read {
                path: String::new(),
                reason: format!("cannot start the model loader thread: {e}"),
            })?;
        Ok(ModelSlot {
            current,
            ready_rx,
            cmd_tx,
            thread: Some(thread),
            events: VecDeque::with_capacity(MAX_QUEUED_EVENTS),
            swaps: 0,
            refusals: 0,
            next_load_id: 1,
        })
    }

    /// Asks the side thread to load and validate `path` (`None`: the configured path). Returns
    /// at once; the outcome is the [`SwapEvent`] with this id, recorded by the
    /// [`ModelSlot::begin_frame`] that swaps the model in (or records the refusal), so the
    /// caller knows exactly between which two frames the swap happened.
    pub fn request_load(&mut self, path: Option<PathBuf>) -> Result<LoadId, SwapRequestError> {
        let id = LoadId(self.next_load_id);
        self.next_load_id += 1;
        self.cmd_tx
            .send(Command::Load {
                path: path.unwrap_or_default(),
                reply: None,
                id: Some(id),
            })
            .map_err(|_| SwapRequestError::LoaderGone)?;
        Ok(id)
    }

    /// A handle for explicit load requests.
    pub fn requester(&self) -> SwapRequester {
        SwapRequester {
            tx: self.cmd_tx.clone(),
        }
    }

    /// Call at the start of a frame, before [`ModelSlot::infer`]: swaps in the newest validated
    /// model, if one is waiting, and records what the side thread reported. Never blocks.
    /// Returns true when the serving model changed.
    pub fn begin_frame(&mut self) -> bool {
        let mut swapped = false;
        while let Ok(ready) = self.ready_rx.try_recv() {
            let event = match ready {
                Ready::Model { model: new, id } => {
                    let old = std::mem::replace(&mut self.current, *new);
                    self.swaps += 1;
                    swapped = true;
                    let event = SwapEvent::Swapped {
                        old_version: old.version().to_string(),
                        new_version: self.current.version().to_string(),
                        path: self.current.path().to_path_buf(),
                        request: id,
                    };
                    tracing::info!(
                        old = old.version(),
                        new = self.current.version(),
                        "model swapped between frames"
                    );
                    // Dropped on the side thread; if it is gone, drop it here.
                    if let Err(mpsc::SendError(Command::Dispose(old))) =
                        self.cmd_tx.send(Command::Dispose(Box::new(old)))
                    {
                        drop(old);
                    }
                    event
                }
                Ready::Refused { path, error, id } => {
                    self.refusals += 1;
                    SwapEvent::Refused {
                        path,
                        error,
                        request: id,
                    }
                }
            };
            if self.events.len() == MAX_QUEUED_EVENTS {
                self.events.pop_front();
            }
            self.events.push_back(event);
        }
        swapped
    }

    /// Runs one frame on the serving model (see [`Model::infer`]). Does not swap: call
    /// [`ModelSlot::begin_frame`] first, so a swap can only happen between frames.
    pub fn infer(
        &mut self,
        features: &FeatureTensors,
        out: &mut PlanCandidates,
    ) -> Result<InferStats, InferError> {
        self.current.infer(features, out)
    }

    /// The serving model.
    pub fn model(&self) -> &Model {
        &self.current
    }

    /// Swaps done since start.
    pub fn swap_count(&self) -> u64 {
        self.swaps
    }

    /// Model files refused since start (renames and requests), as recorded by
    /// [`ModelSlot::begin_frame`].
    pub fn refusal_count(&self) -> u64 {
        self.refusals
    }

    /// Takes the swap events recorded since the last call (at most the newest 64).
    pub fn drain_events(&mut self) -> impl Iterator<Item = SwapEvent> + '_ {
        self.events.drain(..)
    }
}

impl Drop for ModelSlot {
    fn drop(&mut self) {
        let _ = self.cmd_tx.send(Command::Stop);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl core::fmt::Debug for ModelSlot {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ModelSlot")
            .field("current", &self.current)
            .field("swaps", &self.swaps)
            .finish_non_exhaustive()
    }
}
