//! The run file: one JSON line per answered frame with its stamps and what was planned,
//! written by the safety stage (the last one to touch a frame) and read by
//! `launcher report`. JSON lines so a run that was cut short is still readable up to its
//! last complete line.

use std::io::{BufRead, Write};
use std::path::Path;

use ipc_types::{N_STAGES, PlanCandidates, SCENE_NAMES, SafeTrajectory, plan_status, reason};
use serde::{Deserialize, Serialize};

/// One answered frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub frame_id: u64,
    pub scenario_time_us: i64,
    /// `CLOCK_MONOTONIC` ns: the chain's deadline for the frame.
    pub deadline_ns: u64,
    /// `[received_ns, published_ns]` per stage, in `Stage` order (0 where a stage never saw
    /// the frame, e.g. a frame rejected upstream).
    pub stamps_ns: [[u64; 2]; N_STAGES],
    pub status: String,
    pub reasons: Vec<String>,
    /// Chosen candidate; -1 for a fallback.
    pub candidate_index: i32,
    pub probability: f32,
    /// The router's scene, where the frame reached inference.
    pub routed_scene: Option<String>,
    /// The ONNX Runtime call alone, microseconds, where inference ran.
    pub ort_us: Option<u32>,
    /// Plan endpoint (last point), map frame, m.
    pub end_x_m: f64,
    pub end_y_m: f64,
    pub model_version: String,
    pub flags: u32,
    /// A line for candidates that came after their frame was answered at its deadline: kept
    /// for the per-stage figures (where the time went), not an answer.
    #[serde(default)]
    pub late: bool,
}

/// Name of a `plan_status` code.
pub fn status_name(status: u8) -> &'static str {
    plan_status::name(status)
}

/// Names of the bits set in a `reason` bit set.
pub fn reason_names(bits: u32) -> Vec<String> {
    reason::NAMES
        .iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|(_, n)| n.to_string())
        .collect()
}

impl RunRecord {
    /// The record of a published plan; `candidates` where the frame reached inference.
    pub fn of(plan: &SafeTrajectory, candidates: Option<&PlanCandidates>) -> Self {
        let h = &plan.header;
        let last = plan.points[plan.points.len() - 1];
        Self {
            frame_id: h.frame_id,
            scenario_time_us: h.scenario_time_us,
            deadline_ns: h.deadline_ns,
            stamps_ns: h.stamps.map(|s| [s.received_ns, s.published_ns]),
            status: status_name(plan.status).to_string(),
            reasons: reason_names(plan.reasons),
            candidate_index: plan.candidate_index,
            probability: plan.probability,
            routed_scene: candidates
                .filter(|c| c.candidate_count > 0)
                .and_then(|c| SCENE_NAMES.get(c.routed_scene as usize))
                .map(|s| s.to_string()),
            ort_us: candidates
                .filter(|c| c.candidate_count > 0)
                .map(|c| c.inference_us),
            end_x_m: last[0],
            end_y_m: last[1],
            model_version: h.model_version_str().unwrap_or("").to_string(),
            flags: h.flags,
            late: false,
        }
    }

    /// The line of candidates that arrived after their frame was answered; `received_ns`:
    /// when the safety stage got them.
    pub fn of_late(candidates: &PlanCandidates, received_ns: u64) -> Self {
        let h = &candidates.header;
        let mut stamps_ns = h.stamps.map(|s| [s.received_ns, s.published_ns]);
        stamps_ns[ipc_types::Stage::Safety as usize] = [received_ns, 0];
        Self {
            frame_id: h.frame_id,
            scenario_time_us: h.scenario_time_us,
            deadline_ns: h.deadline_ns,
            stamps_ns,
            status: "late".into(),
            reasons: Vec::new(),
            candidate_index: -1,
            probability: 0.0,
            routed_scene: SCENE_NAMES
                .get(candidates.routed_scene as usize)
                .filter(|_| candidates.candidate_count > 0)
                .map(|s| s.to_string()),
            ort_us: (candidates.candidate_count > 0).then_some(candidates.inference_us),
            end_x_m: 0.0,
            end_y_m: 0.0,
            model_version: h.model_version_str().unwrap_or("").to_string(),
            flags: h.flags,
            late: true,
        }
    }
}

/// A line the launcher appends to the run file when it restarts a stage (the frame lines are
/// the safety stage's): which stage died, how, and how long the launcher waited.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunEvent {
    /// `"restart"`.
    pub event: String,
    pub stage: String,
    /// How the stage ended (`signal: 9 (SIGKILL)`, `exit status: 1`).
    pub exit: String,
    /// The restart's number for this stage in this run, from 1.
    pub attempt: u32,
    /// `CLOCK_MONOTONIC` ns when the death was seen.
    pub died_ns: u64,
    /// The back-off before the new process started, ms.
    pub backoff_ms: u64,
}

/// Appends `event` to the run file at `path` as one line in one write (the safety stage
/// appends to the same file; `O_APPEND` keeps whole lines apart).
pub fn append_run_event(path: &Path, event: &RunEvent) -> Result<(), RunFileError> {
    let err = |source| RunFileError::Io {
        path: path.display().to_string(),
        source,
    };
    let mut line = serde_json::to_string(event).map_err(|e| err(std::io::Error::other(e)))?;
    line.push('\n');
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .and_then(|mut f| f.write_all(line.as_bytes()))
        .map_err(err)
}

/// Whether a run-file line is a [`RunEvent`] rather than a frame's record.
fn is_event_line(line: &str) -> bool {
    line.trim_start().starts_with("{\"event\"")
}

/// Errors reading or writing a run file; each names the file (and line).
#[derive(Debug, thiserror::Error)]
pub enum RunFileError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Parse {
        path: String,
        line: usize,
        message: String,
    },
}

/// Appends records to a run file, one flushed line each, so a stage that is killed loses at
/// most the line it was writing. The file is opened for appending: a restarted safety stage
/// goes on where the one before stopped (the launcher empties the file when a run starts).
pub struct RunFileWriter {
    path: String,
    out: std::io::BufWriter<std::fs::File>,
}

impl RunFileWriter {
    pub fn create(path: &Path) -> Result<Self, RunFileError> {
        let err = |source| RunFileError::Io {
            path: path.display().to_string(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(err)?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(err)?;
        Ok(Self {
            path: path.display().to_string(),
            out: std::io::BufWriter::new(file),
        })
    }

    pub fn write(&mut self, record: &RunRecord) -> Result<(), RunFileError> {
        let err = |source| RunFileError::Io {
            path: self.path.clone(),
            source,
        };
        serde_json::to_writer(&mut self.out, record).map_err(|e| err(std::io::Error::other(e)))?;
        self.out.write_all(b"\n").map_err(err)?;
        self.out.flush().map_err(err)
    }
}

/// Reads every frame record of a run file (the launcher's [`RunEvent`] lines are skipped:
/// [`read_run_events`]).
pub fn read_run_file(path: &Path) -> Result<Vec<RunRecord>, RunFileError> {
    read_lines(path, |line| !is_event_line(line))
}

/// The last frame answered in a run file (the highest frame id of its answers, `late` lines
/// and events aside), for a restarted safety stage to go on after it; `None` when the file does
/// not exist or holds no answer. A torn last line (the stage was killed while writing it) is
/// skipped.
pub fn last_answered_frame_id(path: &Path) -> Result<Option<u64>, RunFileError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(RunFileError::Io {
                path: path.display().to_string(),
                source,
            });
        }
    };
    Ok(text
        .lines()
        .filter(|l| !l.trim().is_empty() && !is_event_line(l))
        .filter_map(|l| serde_json::from_str::<RunRecord>(l).ok())
        .filter(|r| !r.late)
        .map(|r| r.frame_id)
        .max())
}

/// Reads the launcher's [`RunEvent`] lines of a run file (restarts).
pub fn read_run_events(path: &Path) -> Result<Vec<RunEvent>, RunFileError> {
    read_lines(path, is_event_line)
}

fn read_lines<T: serde::de::DeserializeOwned>(
    path: &Path,
    keep: impl Fn(&str) -> bool,
) -> Result<Vec<T>, RunFileError> {
    let p = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|source| RunFileError::Io {
        path: p.clone(),
        source,
    })?;
    let mut records = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|source| RunFileError::Io {
            path: p.clone(),
            source,
        })?;
        if line.trim().is_empty() || !keep(&line) {
            continue;
        }
        let r = serde_json::from_str(&line).map_err(|e| RunFileError::Parse {
            path: p.clone(),
            line: i + 1,
            message: e.to_string(),
        })?;
        records.push(r);
    }
    Ok(records)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::Zeroable;

    #[test]
    fn a_restarted_writer_appends_and_events_are_read_apart() {
        let path = std::env::temp_dir().join(format!("emoe-run-file-{}.jsonl", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let mut plan = SafeTrajectory::boxed_zeroed();
        plan.header.frame_id = 1;
        RunFileWriter::create(&path)
            .and_then(|mut w| w.write(&RunRecord::of(&plan, None)))
            .expect("first writer");
        let event = RunEvent {
            event: "restart".into(),
            stage: "safety".into(),
            exit: "signal: 9 (SIGKILL)".into(),
            attempt: 1,
            died_ns: 7,
            backoff_ms: 100,
        };
        append_run_event(&path, &event).expect("event");
        plan.header.frame_id = 2;
        // the restarted stage opens the same file again: nothing before is lost
        RunFileWriter::create(&path)
            .and_then(|mut w| w.write(&RunRecord::of(&plan, None)))
            .expect("second writer");
        let records = read_run_file(&path).expect("records");
        assert_eq!(
            records.iter().map(|r| r.frame_id).collect::<Vec<_>>(),
            [1, 2]
        );
        assert_eq!(read_run_events(&path).expect("events"), [event]);
        // a torn last line (killed mid-write) does not hide the last complete answer
        std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .and_then(|mut f| f.write_all(b"{\"frame_id\": 3, \"scen"))
            .expect("torn line");
        assert_eq!(last_answered_frame_id(&path).expect("read"), Some(2));
        assert_eq!(
            last_answered_frame_id(&path.with_extension("none")).expect("missing"),
            None
        );
        let _ = std::fs::remove_file(&path);
    }
}
