//! Starts the four stages as child processes, watches them, restarts them, stops them. One
//! thread waits on signals only (SIGCHLD for a child's exit, SIGINT/SIGTERM from the user,
//! SIGUSR1 from the stop and back-off timers): no polling. Every child is reaped.
//!
//! A stage that dies while the pipeline runs is restarted (`[supervision]`: a budget of
//! restarts per window, exponential back-off), each restart logged and appended to the run file
//! as a [`ipc_link::RunEvent`]. As soon as the death is seen, the dead node's iceoryx2 resources
//! are removed ([`Ipc::remove_dead_nodes`]), so the stage before it, whose publisher may be
//! waiting on the dead subscriber's full buffer, goes on at once. While a stage is down the
//! safety stage answers every frame at its deadline with its fallback; a dead safety stage is
//! restarted like the others. The pipeline stops on the user's signal, at the end of a replay,
//! when a stage keeps dying (its budget used) or when the feed (the perception adapter) fails:
//! the replay is the source of the frames, and a new one would start the scenario over.

use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::LauncherError;
use ipc_link::{Ipc, PlannerConfig, RunEvent, append_run_event};
use signal_hook::consts::{SIGCHLD, SIGINT, SIGTERM, SIGUSR1};
use signal_hook::iterator::Signals;

use crate::bins::StageBinaries;
use crate::restart::{Restart, RestartPolicy};

/// Where frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Feed {
    /// The perception adapter replays this scenario file; the run ends when its last frame
    /// is answered.
    Replay(PathBuf),
    /// Another process publishes PerceptionFrames (a simulator, a test); the run ends on
    /// SIGINT/SIGTERM.
    External,
    /// The perception adapter in live mode: the map (and route) from these files, the ego and
    /// the objects from the EgoStatus and ObjectList services (a vehicle, the replay
    /// publisher); the run ends on SIGINT/SIGTERM.
    Live {
        map: PathBuf,
        route: Option<PathBuf>,
        /// `timer` | `ego_status`, overriding `[adapter].live_trigger`.
        trigger: Option<String>,
    },
}

/// What `launcher run` was asked to do.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    pub config: PathBuf,
    pub feed: Feed,
    /// Replay mode for the adapter (realtime | <N>x | afap), overriding the config.
    pub mode: Option<String>,
    /// iceoryx2 prefix, overriding the config.
    pub prefix: Option<String>,
    /// Run file; default `<run_dir>/<scenario>-<unix time>-<pid>.jsonl`.
    pub run_file: Option<PathBuf>,
    /// Observers the adapter waits for before the first frame (tests).
    pub extra_subscribers: usize,
    pub max_frames: Option<usize>,
    /// Replay passes over the scenario (a soak; 1 = once).
    pub repeat: u64,
    /// Model file for the inference stage, overriding the config.
    pub model: Option<PathBuf>,
    /// Per-frame deadline for the replay, overriding [pipeline].deadline_ms.
    pub deadline_ms: Option<f64>,
    /// How long stopped stages get to exit after SIGTERM before SIGKILL.
    pub stop_timeout: Duration,
    /// An external post-processor in the safety stage's place: program and arguments. It is
    /// given `--config`, `--prefix` and `--run-file` like the default stage.
    pub safety_command: Option<Vec<String>>,
    /// Record every message of the run to this MCAP file (the `recorder` binary beside the
    /// stages: started first, stopped last, not restarted).
    pub record: Option<PathBuf>,
}

impl LaunchOptions {
    pub fn new(config: PathBuf) -> Self {
        Self {
            config,
            feed: Feed::External,
            mode: None,
            prefix: None,
            run_file: None,
            extra_subscribers: 0,
            max_frames: None,
            repeat: 1,
            model: None,
            deadline_ms: None,
            stop_timeout: Duration::from_secs(5),
            safety_command: None,
            record: None,
        }
    }
}

/// How one stage ended.
#[derive(Debug, Clone)]
pub struct StageExit {
    pub stage: &'static str,
    pub status: ExitStatus,
}

/// A run that ended with every stage stopped cleanly.
#[derive(Debug, Clone)]
pub struct LaunchOutcome {
    pub run_file: PathBuf,
    pub prefix: String,
    pub exits: Vec<StageExit>,
    /// SIGINT or SIGTERM when the user stopped the run.
    pub stopped_by_signal: Option<i32>,
    /// Every restart of a stage that died, in order.
    pub restarts: Vec<Restart>,
}

/// The stage that feeds the pipeline: not restarted (see the module docs).
const FEED: &str = "perception-adapter";
/// The recorder (`--record`): started first, stopped after every stage, never restarted (a
/// new one would start the file over); its death ends the recording, not the run.
const RECORDER: &str = "recorder";

struct Stage {
    name: &'static str,
    command: Command,
    child: Child,
    status: Option<ExitStatus>,
    policy: RestartPolicy,
    /// When a stage that died is to be started again.
    restart_at: Option<Instant>,
}

#[derive(PartialEq, Eq)]
enum Phase {
    Running,
    Stopping { since: Instant },
}

fn terminate(stage: &Stage) {
    if stage.status.is_none() {
        // SAFETY: kill(2) on the pid of a child we have not reaped yet, so the pid is still
        // ours (a zombie at worst) and cannot have been reused.
        unsafe {
            libc::kill(stage.child.id() as libc::pid_t, libc::SIGTERM);
        }
    }
}

/// SIGUSR1 to this process after `delay`: wakes the signal wait for a timer.
fn wake_after(delay: Duration) {
    std::thread::spawn(move || {
        std::thread::sleep(delay);
        let _ = signal_hook::low_level::raise(SIGUSR1);
    });
}

/// Starts the pipeline and supervises it until it ends: the replay's last frame answered,
/// a signal, a stage that keeps dying or the feed failing (an error naming the stage). A stage
/// that dies is restarted within its budget. Children are always reaped and the iceoryx2
/// domain cleaned before this returns.
pub fn launch(
    bins: &StageBinaries,
    options: &LaunchOptions,
) -> Result<LaunchOutcome, LauncherError> {
    let config_path = std::path::absolute(&options.config).map_err(|source| LauncherError::Io {
        what: "config",
        path: options.config.clone(),
        source,
    })?;
    let config = PlannerConfig::load(&config_path)?;
    // [safety] is checked here, before any stage starts: a bad limit is one line naming the key,
    // not a safety stage that dies at start and is restarted until its budget is spent
    let in_config = |source: LauncherError| LauncherError::InConfig {
        path: config_path.clone(),
        source: Box::new(source),
    };
    safety::safety_config_from_section(&config.safety)
        .map_err(LauncherError::from)
        .and_then(|c| safety::Supervisor::new(c).map_err(LauncherError::Safety))
        .map_err(in_config)?;
    tensorizer::TensorizerConfig::from_section(&config.tensorizer)
        .map_err(|e| in_config(e.into()))?;
    let ipc = config.ipc_for(options.prefix.as_deref());
    let run_file = match &options.run_file {
        Some(p) => p.clone(),
        None => default_run_file(&config, &options.feed),
    };
    if let Feed::Replay(s) = &options.feed
        && !s.is_file()
    {
        return Err(LauncherError::Missing {
            what: "scenario",
            path: s.clone(),
        });
    }
    if let Feed::Live { map, route, .. } = &options.feed {
        for f in std::iter::once(map).chain(route) {
            if !f.is_file() {
                return Err(LauncherError::Missing {
                    what: "live feed input",
                    path: f.clone(),
                });
            }
        }
    }
    // The run's file starts empty; the safety stage appends to it (a restarted one goes on).
    if let Some(dir) = run_file.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| LauncherError::Io {
            what: "run directory",
            path: dir.to_path_buf(),
            source,
        })?;
    }
    std::fs::File::create(&run_file).map_err(|source| LauncherError::Io {
        what: "run file",
        path: run_file.clone(),
        source,
    })?;

    // Whatever an earlier run killed with SIGKILL left in this domain is removed, and a link
    // service an outside client opened first with settings the stages cannot use is refused
    // here with one line saying what to do, instead of every stage failing (and restarting).
    match Ipc::prepare_domain(&ipc, &config.services) {
        Ok(0) => {}
        Ok(n) => tracing::info!(
            prefix = %ipc.prefix,
            dead_nodes = n,
            "removed what processes that died left in this iceoryx2 domain"
        ),
        Err(e) => return Err(e.into()),
    }
    // Registered before the first child starts, so no exit or Ctrl-C can slip through.
    let mut signals =
        Signals::new([SIGCHLD, SIGINT, SIGTERM, SIGUSR1]).map_err(LauncherError::Signals)?;
    let common = |cmd: &mut Command| {
        cmd.arg("--config")
            .arg(&config_path)
            .arg("--prefix")
            .arg(&ipc.prefix)
            .stdin(Stdio::null());
    };
    let mut stages: Vec<Stage> = Vec::new();
    let mut plan: Vec<(&'static str, Command)> = Vec::new();
    if let Some(out) = &options.record {
        let program = bins.path(RECORDER);
        if !program.is_file() {
            return Err(LauncherError::MissingRecorder(program));
        }
        let mut recorder = Command::new(program);
        common(&mut recorder);
        recorder
            .arg("--out")
            .arg(out)
            .arg("--run-file")
            .arg(&run_file)
            .arg("--stage-log")
            .arg(stage_log_path(out));
        if matches!(options.feed, Feed::Live { .. }) {
            recorder.arg("--live");
        }
        plan.push((RECORDER, recorder));
    }
    // while recording, the stages' log lines also go to a file the recorder attaches
    let stage_log = match &options.record {
        Some(out) => {
            let path = stage_log_path(out);
            let f = std::fs::File::create(&path).map_err(|source| LauncherError::Io {
                what: "stage log",
                path: path.clone(),
                source,
            })?;
            Some(std::sync::Arc::new(std::sync::Mutex::new(f)))
        }
        None => None,
    };
    let mut tees: Vec<std::thread::JoinHandle<()>> = Vec::new();
    // the recorder observes frames and plans like a test's observer: the replay waits for it
    let extra_subscribers = options.extra_subscribers + usize::from(options.record.is_some());
    let mut safety = match options.safety_command.as_deref() {
        Some([program, args @ ..]) => {
            let mut c = Command::new(program);
            c.args(args);
            c
        }
        _ => Command::new(bins.path("safety")),
    };
    common(&mut safety);
    safety.arg("--run-file").arg(&run_file);
    plan.push(("safety", safety));
    let mut inference = Command::new(bins.path("inference"));
    common(&mut inference);
    if let Some(m) = &options.model {
        inference.arg("--model").arg(m);
    }
    plan.push(("inference", inference));
    let mut tensorizer = Command::new(bins.path("tensorizer"));
    common(&mut tensorizer);
    plan.push(("tensorizer", tensorizer));
    if let Feed::Replay(scenario) = &options.feed {
        let mut adapter = Command::new(bins.path("perception-adapter"));
        common(&mut adapter);
        adapter.arg("--scenario").arg(scenario);
        adapter
            .arg("--extra-subscribers")
            .arg(extra_subscribers.to_string());
        if let Some(m) = &options.mode {
            adapter.arg("--mode").arg(m);
        }
        if let Some(n) = options.max_frames {
            adapter.arg("--max-frames").arg(n.to_string());
        }
        if options.repeat > 1 {
            adapter.arg("--repeat").arg(options.repeat.to_string());
        }
        if let Some(ms) = options.deadline_ms {
            adapter.arg("--deadline-ms").arg(ms.to_string());
        }
        plan.push((FEED, adapter));
    }
    if let Feed::Live {
        map,
        route,
        trigger,
    } = &options.feed
    {
        let mut adapter = Command::new(bins.path("perception-adapter"));
        common(&mut adapter);
        adapter.arg("--live").arg("--map").arg(map);
        if let Some(r) = route {
            adapter.arg("--route").arg(r);
        }
        if let Some(t) = trigger {
            adapter.arg("--trigger").arg(t);
        }
        if let Some(ms) = options.deadline_ms {
            adapter.arg("--deadline-ms").arg(ms.to_string());
        }
        plan.push((FEED, adapter));
    }
    let mut failure: Option<String> = None;
    for (name, mut cmd) in plan {
        if stage_log.is_some() && name != RECORDER {
            cmd.stderr(Stdio::piped());
        }
        match cmd.spawn() {
            Ok(mut child) => {
                tees.extend(tee_stderr(&mut child, stage_log.as_ref()));
                stages.push(Stage {
                    name,
                    command: cmd,
                    child,
                    status: None,
                    policy: RestartPolicy::new(&config.supervision),
                    restart_at: None,
                })
            }
            Err(e) => {
                let program = match (name, options.safety_command.as_deref()) {
                    ("safety", Some([program, ..])) => PathBuf::from(program),
                    _ => bins.path(name),
                };
                failure = Some(format!(
                    "stage {name}: cannot start {}: {e}",
                    program.display()
                ));
                break;
            }
        }
    }
    tracing::info!(prefix = %ipc.prefix, run_file = %run_file.display(), "pipeline started");

    let mut phase = if failure.is_some() {
        Phase::Stopping {
            since: Instant::now(),
        }
    } else {
        Phase::Running
    };
    let mut terminated = false;
    let mut recorder_stopped = false;
    let mut stopped_by_signal = None;
    let mut restarts: Vec<Restart> = Vec::new();
    loop {
        let now = Instant::now();
        for s in stages.iter_mut().filter(|s| s.status.is_none()) {
            let Ok(Some(status)) = s.child.try_wait() else {
                continue;
            };
            s.status = Some(status);
            tracing::info!(stage = s.name, %status, "stage exited");
            let replay_done = s.name == FEED && status.success();
            if phase != Phase::Running {
                if !status.success() && failure.is_none() && stopped_by_signal.is_none() {
                    failure = Some(format!("stage {} did not stop cleanly: {status}", s.name));
                }
                continue;
            }
            if replay_done {
                phase = Phase::Stopping { since: now };
                continue;
            }
            if s.name == RECORDER {
                tracing::error!(%status, "the recorder died: the recording ends here");
                continue;
            }
            if s.name == FEED {
                failure = Some(format!("stage {} died: {status}", s.name));
                phase = Phase::Stopping { since: now };
                continue;
            }
            // Free the dead node's ports now, not when the new process starts: the stage
            // before it may be waiting on its full buffer.
            match Ipc::remove_dead_nodes(&ipc) {
                Ok(n) => tracing::debug!(stage = s.name, dead_nodes = n, "dead nodes removed"),
                Err(e) => tracing::warn!(stage = s.name, error = %e.chain(), "removing dead nodes"),
            }
            let Some(backoff) = s.policy.on_death(now) else {
                let c = &config.supervision;
                failure = Some(format!(
                    "stage {} died: {status}; it keeps dying: {} restarts within {} s \
                     (supervision.max_restarts, supervision.restart_window_s)",
                    s.name, c.max_restarts, c.restart_window_s
                ));
                phase = Phase::Stopping { since: now };
                continue;
            };
            let restart = Restart {
                stage: s.name,
                exit: status.to_string(),
                attempt: s.policy.total(),
                backoff,
            };
            tracing::warn!(
                stage = s.name,
                %status,
                attempt = restart.attempt,
                backoff_ms = backoff.as_millis() as u64,
                "stage died: restarting it"
            );
            let event = RunEvent {
                event: "restart".into(),
                stage: s.name.into(),
                exit: restart.exit.clone(),
                attempt: restart.attempt,
                died_ns: ipc_types::monotonic_ns(),
                backoff_ms: backoff.as_millis() as u64,
            };
            if let Err(e) = append_run_event(&run_file, &event) {
                tracing::error!(error = %e, "run file");
            }
            restarts.push(restart);
            s.restart_at = Some(now + backoff);
            wake_after(backoff);
        }
        if phase == Phase::Running {
            for s in stages.iter_mut() {
                if s.restart_at.is_none_or(|t| t > Instant::now()) {
                    continue;
                }
                s.restart_at = None;
                match s.command.spawn() {
                    Ok(mut child) => {
                        tees.extend(tee_stderr(&mut child, stage_log.as_ref()));
                        tracing::info!(stage = s.name, pid = child.id(), "stage restarted");
                        s.child = child;
                        s.status = None;
                    }
                    Err(e) => {
                        failure = Some(format!("stage {}: cannot restart it: {e}", s.name));
                        phase = Phase::Stopping {
                            since: Instant::now(),
                        };
                    }
                }
            }
        } else {
            // no restart once the pipeline stops
            stages.iter_mut().for_each(|s| s.restart_at = None);
        }
        if stages
            .iter()
            .all(|s| s.status.is_some() && s.restart_at.is_none())
        {
            break;
        }
        if let Phase::Stopping { since } = phase {
            if !terminated {
                stages
                    .iter()
                    .filter(|s| s.name != RECORDER)
                    .for_each(terminate);
                terminated = true;
                // wakes the wait below when the stages have had their time
                wake_after(options.stop_timeout);
            }
            // the recorder last: what the stages sent before they stopped is in its buffers
            if stages
                .iter()
                .all(|s| s.name == RECORDER || s.status.is_some())
                && !recorder_stopped
            {
                // every stage's last log lines are in the file before the recorder attaches it
                tees.drain(..).for_each(|t| {
                    let _ = t.join();
                });
                stages
                    .iter()
                    .filter(|s| s.name == RECORDER)
                    .for_each(terminate);
                recorder_stopped = true;
            }
            if since.elapsed() >= options.stop_timeout {
                for s in stages.iter_mut().filter(|s| s.status.is_none()) {
                    tracing::warn!(stage = s.name, "did not stop after SIGTERM: killing it");
                    if failure.is_none() {
                        failure = Some(format!(
                            "stage {} did not stop within {:?} of SIGTERM",
                            s.name, options.stop_timeout
                        ));
                    }
                    let _ = s.child.kill();
                }
            }
        }
        for signal in signals.wait() {
            match signal {
                SIGINT | SIGTERM => {
                    stopped_by_signal.get_or_insert(signal);
                    if phase == Phase::Running {
                        tracing::info!(signal, "stopping the pipeline");
                        phase = Phase::Stopping {
                            since: Instant::now(),
                        };
                    }
                }
                _ => {} // SIGCHLD, SIGUSR1: the loop re-checks the children and the clock
            }
        }
    }

    match Ipc::clean_domain(&ipc) {
        Ok(c) if c.alive_nodes > 0 => tracing::warn!(
            prefix = %ipc.prefix,
            alive = c.alive_nodes,
            "other processes still use this iceoryx2 prefix; left its segment in place"
        ),
        Ok(_) => {}
        Err(e) => {
            tracing::warn!(prefix = %ipc.prefix, error = %e.chain(), "cleaning the iceoryx2 domain")
        }
    }
    if let Some(f) = failure {
        return Err(LauncherError::Pipeline(f));
    }
    Ok(LaunchOutcome {
        run_file,
        prefix: ipc.prefix,
        exits: stages
            .iter()
            .filter_map(|s| {
                s.status.map(|status| StageExit {
                    stage: s.name,
                    status,
                })
            })
            .collect(),
        stopped_by_signal,
        restarts,
    })
}

/// Where the stages' log lines of a recorded run go: beside the recording.
fn stage_log_path(record: &std::path::Path) -> PathBuf {
    let mut p = record.as_os_str().to_owned();
    p.push(".stages.log");
    PathBuf::from(p)
}

/// Copies a child's piped stderr line by line to the launcher's stderr and to `log` (the
/// recorded run's stage log); the thread ends when the child closes it.
fn tee_stderr(
    child: &mut Child,
    log: Option<&std::sync::Arc<std::sync::Mutex<std::fs::File>>>,
) -> Option<std::thread::JoinHandle<()>> {
    use std::io::{BufRead, Write};
    let (Some(err), Some(log)) = (child.stderr.take(), log) else {
        return None;
    };
    let log = std::sync::Arc::clone(log);
    Some(std::thread::spawn(move || {
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            eprintln!("{line}");
            if let Ok(mut f) = log.lock() {
                let _ = writeln!(f, "{line}");
            }
        }
    }))
}

fn default_run_file(config: &PlannerConfig, feed: &Feed) -> PathBuf {
    let stem = match feed {
        Feed::Replay(p) => p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "replay".into()),
        Feed::External => "external".into(),
        Feed::Live { map, .. } => format!(
            "live-{}",
            map.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "map".into())
        ),
    };
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    config
        .pipeline
        .run_dir
        .join(format!("{stem}-{secs}-{}.jsonl", std::process::id()))
}
