//! The latency report and the plan summary of a run file: per stage (time inside the stage)
//! and per link (publish to receive), end to end (PerceptionFrame published to SafeTrajectory
//! published) and the part of it outside the ONNX Runtime call. Percentiles by nearest rank
//! (`ipc_types::latency`, the project's one convention).

use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;

use ipc_link::{RunRecord, read_run_file};
use serde::Serialize;

/// A run file's records.
pub type Run = Vec<RunRecord>;

/// Reads a run file.
pub fn read_run(path: &Path) -> Result<Run, crate::LauncherError> {
    Ok(read_run_file(path)?)
}

pub use ipc_types::latency::LatencyStats;

/// One line of the latency report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LatencyRow {
    pub name: String,
    pub stats: LatencyStats,
}

fn ms(from_ns: u64, to_ns: u64) -> Option<f64> {
    (from_ns != 0 && to_ns >= from_ns).then(|| (to_ns - from_ns) as f64 / 1e6)
}

/// The report's rows: links and stages in chain order, ORT alone, end to end, and end to end
/// minus ORT. A frame contributes to a row only where both of the row's stamps are set (a
/// frame refused upstream has no inference stamps).
pub fn latency_rows(run: &[RunRecord]) -> Vec<LatencyRow> {
    const A: usize = 0;
    const T: usize = 1;
    const I: usize = 2;
    const S: usize = 3;
    let pub_ = |r: &RunRecord, s: usize| r.stamps_ns[s][1];
    let recv = |r: &RunRecord, s: usize| r.stamps_ns[s][0];
    type Pick = Box<dyn Fn(&RunRecord) -> Option<f64>>;
    let rows: Vec<(&str, Pick)> = vec![
        (
            "link adapter -> tensorizer",
            Box::new(move |r| ms(pub_(r, A), recv(r, T))),
        ),
        ("tensorizer", Box::new(move |r| ms(recv(r, T), pub_(r, T)))),
        (
            "link tensorizer -> inference",
            Box::new(move |r| ms(pub_(r, T), recv(r, I))),
        ),
        ("inference", Box::new(move |r| ms(recv(r, I), pub_(r, I)))),
        (
            "  of which ONNX Runtime",
            Box::new(|r| r.ort_us.map(|us| us as f64 / 1e3)),
        ),
        (
            "link inference -> safety",
            Box::new(move |r| ms(pub_(r, I), recv(r, S))),
        ),
        ("safety", Box::new(move |r| ms(recv(r, S), pub_(r, S)))),
        ("end to end", Box::new(move |r| ms(pub_(r, A), pub_(r, S)))),
        (
            "end to end outside ONNX Runtime",
            Box::new(move |r| {
                let e2e = ms(pub_(r, A), pub_(r, S))?;
                Some(e2e - r.ort_us? as f64 / 1e3)
            }),
        ),
    ];
    rows.into_iter()
        .filter_map(|(name, pick)| {
            // late candidates (answered at the deadline before they came) count where the
            // time went, per stage and link, but not end to end: they were not the answer
            let whole_chain = name.starts_with("end to end");
            let v: Vec<f64> = run
                .iter()
                .filter(|r| !(whole_chain && r.late))
                .filter_map(&pick)
                .collect();
            LatencyStats::of(&v).map(|stats| LatencyRow {
                name: name.to_string(),
                stats,
            })
        })
        .collect()
}

/// The latency report as text.
pub fn format_report(run: &[RunRecord]) -> String {
    let mut s = String::new();
    let answers = run.iter().filter(|r| !r.late).count();
    let missed = run
        .iter()
        .filter(|r| !r.late && r.reasons.iter().any(|x| x == "deadline_missed"))
        .count();
    let late = run.len() - answers;
    let _ = writeln!(
        s,
        "latency over {answers} frames, ms ({missed} answered by the safety fallback at their \
         deadline; {late} candidate sets came after it)"
    );
    let _ = writeln!(
        s,
        "{:<34} {:>6} {:>9} {:>9} {:>9} {:>9}",
        "", "n", "p50", "p95", "p99", "max"
    );
    for row in latency_rows(run) {
        let st = row.stats;
        let _ = writeln!(
            s,
            "{:<34} {:>6} {:>9.3} {:>9.3} {:>9.3} {:>9.3}",
            row.name, st.n, st.p50_ms, st.p95_ms, st.p99_ms, st.max_ms
        );
    }
    s
}

/// What was planned: counts by status, routed scene and reason, and a line per frame for the
/// first and last frames and every frame that was not a model candidate.
pub fn format_plan_summary(run: &[RunRecord]) -> String {
    let mut s = String::new();
    let mut by_status: BTreeMap<&str, usize> = BTreeMap::new();
    let mut by_scene: BTreeMap<&str, usize> = BTreeMap::new();
    let mut by_reason: BTreeMap<&str, usize> = BTreeMap::new();
    let run: Vec<&RunRecord> = run.iter().filter(|r| !r.late).collect();
    for r in &run {
        *by_status.entry(&r.status).or_default() += 1;
        *by_scene
            .entry(r.routed_scene.as_deref().unwrap_or("(no inference)"))
            .or_default() += 1;
        for reason in &r.reasons {
            *by_reason.entry(reason).or_default() += 1;
        }
    }
    let join = |m: &BTreeMap<&str, usize>| {
        m.iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(s, "planned {} frames", run.len());
    let _ = writeln!(s, "  status: {}", join(&by_status));
    let _ = writeln!(s, "  routed scene: {}", join(&by_scene));
    if !by_reason.is_empty() {
        let _ = writeln!(s, "  reasons: {}", join(&by_reason));
    }
    if let Some(v) = run
        .iter()
        .map(|r| r.model_version.as_str())
        .find(|v| !v.is_empty())
    {
        let _ = writeln!(s, "  model: {v}");
    }
    let _ = writeln!(
        s,
        "  {:>6} {:>9} {:<12} {:>5} {:>6} {:<20} {:>22} reasons",
        "frame", "t [s]", "status", "cand", "prob", "routed scene", "plan end (map, m)"
    );
    // first and last frames, and the first fallbacks: a summary, not the whole run file
    const MAX_FALLBACK_LINES: usize = 10;
    let n = run.len();
    let mut fallback_lines = 0;
    let mut skipped = 0;
    for (i, r) in run.iter().enumerate() {
        let edge = i < 3 || i + 3 >= n;
        let fallback = r.status != "candidate";
        if !edge {
            if !fallback {
                continue;
            }
            if fallback_lines >= MAX_FALLBACK_LINES {
                skipped += 1;
                continue;
            }
            fallback_lines += 1;
        }
        let _ = writeln!(
            s,
            "  {:>6} {:>9.1} {:<12} {:>5} {:>6.3} {:<20} {:>10.1},{:>10.1} {}",
            r.frame_id,
            r.scenario_time_us as f64 / 1e6,
            r.status,
            r.candidate_index,
            r.probability,
            r.routed_scene.as_deref().unwrap_or("-"),
            r.end_x_m,
            r.end_y_m,
            r.reasons.join(",")
        );
    }
    if skipped > 0 {
        let _ = writeln!(
            s,
            "  ... and {skipped} more fallback frames (see the run file)"
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(frame_id: u64, base: u64, ort_us: Option<u32>) -> RunRecord {
        RunRecord {
            frame_id,
            scenario_time_us: frame_id as i64 * 100_000,
            deadline_ns: base + 36_000_000,
            stamps_ns: [
                [base - 1_000, base],
                [base + 100_000, base + 600_000],
                [base + 700_000, base + 20_700_000],
                [base + 20_800_000, base + 21_000_000],
            ],
            status: "candidate".into(),
            reasons: vec![],
            candidate_index: 3,
            probability: 0.2,
            routed_scene: Some("straight".into()),
            ort_us,
            end_x_m: 1.0,
            end_y_m: 2.0,
            model_version: "m".into(),
            flags: 0,
            late: false,
        }
    }

    #[test]
    fn rows_come_from_the_stamps() {
        let run = vec![record(1, 1_000_000_000, Some(19_000))];
        let rows = latency_rows(&run);
        let get = |name: &str| {
            rows.iter()
                .find(|r| r.name == name)
                .map(|r| r.stats.p50_ms)
                .expect("row present")
        };
        assert!((get("end to end") - 21.0).abs() < 1e-9);
        assert!((get("tensorizer") - 0.5).abs() < 1e-9);
        assert!((get("end to end outside ONNX Runtime") - 2.0).abs() < 1e-9);
        assert!((get("link inference -> safety") - 0.1).abs() < 1e-9);
    }

    #[test]
    fn late_candidates_count_per_stage_but_not_end_to_end() {
        let mut late = record(2, 2_000_000_000, Some(90_000));
        late.late = true;
        late.stamps_ns[2] = [2_000_700_000, 2_090_700_000];
        let run = vec![record(1, 1_000_000_000, Some(19_000)), late];
        let rows = latency_rows(&run);
        let n = |name: &str| rows.iter().find(|r| r.name == name).map(|r| r.stats.n);
        assert_eq!(n("inference"), Some(2));
        assert_eq!(n("end to end"), Some(1));
        assert!(format_plan_summary(&run).contains("planned 1 frames"));
    }

    #[test]
    fn a_frame_without_inference_counts_only_where_stamped() {
        let mut r = record(2, 2_000_000_000, None);
        r.stamps_ns[1] = [0, 0];
        r.stamps_ns[2] = [0, 0];
        let rows = latency_rows(&[r]);
        assert!(rows.iter().all(|row| row.name != "tensorizer"));
        assert!(rows.iter().any(|row| row.name == "end to end"));
    }
}
