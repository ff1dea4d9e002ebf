//! One pipeline for one scenario: the launcher started as a child process in live mode over
//! the scenario's map, and a thread that owns the iceoryx2 client ([`launcher::LiveClient`],
//! single-threaded like every port here) and answers the planner's steps over channels.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use ipc_link::PlannerConfig;
use ipc_types::{EgoStatus, ObjectList, SafeTrajectory, Zeroable};
use launcher::LiveClient;

/// One step's inputs, sent back and forth (the ObjectList, 60 KB, boxed once).
pub(crate) struct StepInputs {
    pub ego: EgoStatus,
    pub objects: Box<ObjectList>,
}

impl StepInputs {
    pub fn new() -> Self {
        Self {
            ego: EgoStatus::default(),
            objects: ObjectList::boxed_zeroed(),
        }
    }
}

pub(crate) enum Reply {
    /// The pipeline is up and serving; start-up took this long.
    Ready { startup: Duration },
    /// The answer to the last step, and the inputs' box for the next one.
    Plan {
        plan: Box<SafeTrajectory>,
        inputs: StepInputs,
    },
    /// The pipeline failed; every later step fails with this.
    Failed(String),
}

/// What a session needs to start its pipeline.
#[derive(Debug, Clone)]
pub(crate) struct SessionSpec {
    pub launcher: PathBuf,
    pub bin_dir: PathBuf,
    /// The pipeline config written for the session (absolute paths, SIL overrides).
    pub config_text: String,
    pub model: PathBuf,
    pub deadline_ms: f64,
    pub stop_timeout: Duration,
    /// Keep the session's directory (config, map, run file, the launcher's log) after it ends.
    pub keep_dir: bool,
}

/// A running session, owned by the planner.
pub(crate) struct Session {
    requests: Option<SyncSender<StepInputs>>,
    replies: Receiver<Reply>,
    thread: Option<JoinHandle<()>>,
    pub scenario_id: String,
}

static SESSIONS: AtomicU64 = AtomicU64::new(0);

impl Session {
    /// Writes the scenario as the map file and starts the pipeline's thread; the first reply
    /// says whether it came up.
    pub fn start(spec: &SessionSpec, scenario: &scenario::Scenario) -> anyhow::Result<Self> {
        let n = SESSIONS.fetch_add(1, Ordering::Relaxed);
        let pid = std::process::id();
        let prefix = format!("sil{pid}x{n}_");
        let dir = std::env::temp_dir().join(format!("emoe-sil-{pid}-{n}"));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let map = dir.join("map.json");
        scenario
            .save(&map)
            .with_context(|| format!("writing the map file {}", map.display()))?;
        let config = dir.join("planner.toml");
        std::fs::write(&config, &spec.config_text)
            .with_context(|| format!("writing {}", config.display()))?;
        let (requests, requests_rx) = mpsc::sync_channel::<StepInputs>(1);
        let (replies_tx, replies) = mpsc::sync_channel::<Reply>(1);
        let spec = spec.clone();
        let thread = std::thread::Builder::new()
            .name(format!("sil-{n}"))
            .spawn(move || {
                let outcome = serve(&spec, &dir, &prefix, &requests_rx, &replies_tx);
                if let Err(e) = outcome {
                    let _ = replies_tx.send(Reply::Failed(format!("{e:#}")));
                    tracing::warn!(
                        "pipeline session {prefix} ended: {e:#} (files in {})",
                        dir.display()
                    );
                } else if !spec.keep_dir {
                    let _ = std::fs::remove_dir_all(&dir);
                }
            })
            .context("starting the session thread")?;
        Ok(Self {
            requests: Some(requests),
            replies,
            thread: Some(thread),
            scenario_id: scenario.id.clone(),
        })
    }

    /// Waits for the pipeline to come up.
    pub fn wait_ready(&self) -> Result<Duration, String> {
        match self.replies.recv() {
            Ok(Reply::Ready { startup }) => Ok(startup),
            Ok(Reply::Failed(e)) => Err(e),
            Ok(Reply::Plan { .. }) => Err("a plan before the pipeline was up".into()),
            Err(_) => Err("the session thread ended without a word".into()),
        }
    }

    /// One step: the inputs out, the plan back (within `timeout`).
    pub fn step(
        &self,
        inputs: StepInputs,
        timeout: Duration,
    ) -> Result<(Box<SafeTrajectory>, StepInputs), String> {
        let Some(requests) = &self.requests else {
            return Err("session closed".into());
        };
        requests
            .send(inputs)
            .map_err(|_| "the pipeline session has ended".to_string())?;
        match self.replies.recv_timeout(timeout) {
            Ok(Reply::Plan { plan, inputs }) => Ok((plan, inputs)),
            Ok(Reply::Failed(e)) => Err(e),
            Ok(Reply::Ready { .. }) => Err("a second start-up reply".into()),
            Err(e) => Err(format!("no plan from the pipeline session: {e}")),
        }
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        // closing the channel ends the thread's loop; it stops the pipeline
        self.requests = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The session thread: start the launcher, connect, answer steps until the planner closes the
/// channel, stop the launcher.
fn serve(
    spec: &SessionSpec,
    dir: &Path,
    prefix: &str,
    requests: &Receiver<StepInputs>,
    replies: &SyncSender<Reply>,
) -> anyhow::Result<()> {
    let started = Instant::now();
    let config_path = dir.join("planner.toml");
    let config = PlannerConfig::load(&config_path)?;
    let settings = config.ipc_for(Some(prefix));
    let log_path = dir.join("launcher.log");
    let log =
        File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
    let mut child = Command::new(&spec.launcher)
        .arg("run")
        .arg("--config")
        .arg(&config_path)
        .arg("--live")
        .arg("--map")
        .arg(dir.join("map.json"))
        .args(["--live-trigger", "ego_status", "--prefix", prefix])
        .arg("--run-file")
        .arg(dir.join("run.jsonl"))
        .arg("--model")
        .arg(&spec.model)
        .arg("--deadline-ms")
        .arg(spec.deadline_ms.to_string())
        .arg("--bin-dir")
        .arg(&spec.bin_dir)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("starting {}", spec.launcher.display()))?;
    let outcome = (|| -> anyhow::Result<()> {
        let mut client = LiveClient::connect(&config, &settings, "sil-client")
            .map_err(|e| with_log(e, &mut child, &log_path))?;
        if replies
            .send(Reply::Ready {
                startup: started.elapsed(),
            })
            .is_err()
        {
            return Ok(());
        }
        while let Ok(inputs) = requests.recv() {
            client.send(&inputs.ego, &inputs.objects)?;
            let plan = Box::new(
                *client
                    .next_answer()
                    .map_err(|e| with_log(e, &mut child, &log_path))?,
            );
            if replies.send(Reply::Plan { plan, inputs }).is_err() {
                break;
            }
        }
        Ok(())
    })();
    // the client's node is gone before the launcher tidies the domain
    stop(&mut child, spec.stop_timeout, &log_path)?;
    outcome
}

/// `e` with the launcher's exit status (if it has gone) and the end of its log.
fn with_log(e: impl Into<anyhow::Error>, child: &mut Child, log: &Path) -> anyhow::Error {
    let status = match child.try_wait() {
        Ok(Some(s)) => format!("the launcher exited ({s})"),
        _ => "the launcher is running".into(),
    };
    e.into()
        .context(format!("{status}; its log ends:\n{}", log_tail(log)))
}

fn log_tail(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(12)..].join("\n")
}

/// SIGTERM, then SIGKILL after `timeout`; fails when the launcher did not stop cleanly.
fn stop(child: &mut Child, timeout: Duration, log: &Path) -> anyhow::Result<()> {
    if child.try_wait()?.is_none() {
        let pid = libc::pid_t::try_from(child.id()).context("pid out of range")?;
        // SAFETY: kill(2) with a pid of our own child and a valid signal number
        unsafe { libc::kill(pid, libc::SIGTERM) };
    }
    let until = Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait()? {
            if !status.success() {
                bail!(
                    "the launcher exited with {status}; its log ends:\n{}",
                    log_tail(log)
                );
            }
            return Ok(());
        }
        if Instant::now() >= until {
            let _ = child.kill();
            let _ = child.wait();
            bail!(
                "the launcher did not stop within {timeout:?} of SIGTERM (killed); its log \
                 ends:\n{}",
                log_tail(log)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
