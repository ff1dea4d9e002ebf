//! Cost of one `Supervisor::on_candidates` call per post-processor on the real scenarios
//! (`../shared/data/real/`): every step with a full ego history, the perception adapter's frame
//! and candidates shaped from the logged ego future (see `tests/common`). Writes
//! `docs/results/postproc-real.{md,json}` (or the folder given).
//!
//! `cargo run --release -p safety --example postproc_real [OUT_DIR]`

#[path = "../tests/common/mod.rs"]
mod common;

use ipc_types::prelude::*;
use safety::{SafetyConfig, Supervisor};
use std::fmt::Write as _;
use std::time::Instant;

struct Row {
    scenario: String,
    post_processor: &'static str,
    frames: usize,
    chosen: usize,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    /// Frames whose answer carried each reason bit, as "name: count, ..."
    reasons: String,
    /// FNV-1a over every frame's answer (points, status, candidate) in order: two builds that
    /// publish the same plans on every frame have the same digest (the reasons are counted in
    /// their own column: a build may judge fewer candidates for the same plan).
    digest: u64,
}

/// Frames per reason bit, as "name: count, ...".
fn reason_counts(counts: &[usize; reason::NAMES.len()]) -> String {
    let parts: Vec<String> = reason::NAMES
        .iter()
        .zip(counts)
        .filter(|(_, n)| **n > 0)
        .map(|((_, name), n)| format!("{name}: {n}"))
        .collect();
    if parts.is_empty() {
        "-".into()
    } else {
        parts.join(", ")
    }
}

fn count_reasons(counts: &mut [usize; reason::NAMES.len()], bits: u32) {
    for (i, (b, _)) in reason::NAMES.iter().enumerate() {
        counts[i] += usize::from(bits & b != 0);
    }
}

/// Nearest rank (`ipc_types::latency`), NaN for no samples.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    ipc_types::latency::nearest_rank(sorted, q).unwrap_or(f64::NAN)
}

fn row(
    scenario: &str,
    name: &'static str,
    us: &mut [f64],
    chosen: usize,
    reasons: &[usize; reason::NAMES.len()],
    digest: u64,
) -> Row {
    us.sort_by(f64::total_cmp);
    Row {
        scenario: scenario.to_string(),
        post_processor: name,
        frames: us.len(),
        chosen,
        p50_us: quantile(us, 0.5),
        p99_us: quantile(us, 0.99),
        max_us: us[us.len() - 1],
        reasons: reason_counts(reasons),
        digest,
    }
}

/// A parked car where the most probable candidate is 3 s ahead.
fn block_the_path(frames: &mut common::RealFrames) {
    let f = &mut frames.frame;
    let n = f.static_count as usize;
    if n >= FRAME_STATICS {
        return;
    }
    let c = &frames.candidates;
    let p = safety::ego_to_map(c.map_from_ego, c.trajectories[0][29]);
    f.statics[n] = FrameStatic {
        track_id: 999_999,
        x: p[0],
        y: p[1],
        heading: p[2],
        length_m: 4.5,
        width_m: 2.0,
        kind: static_kind::PARKED_VEHICLE,
        _pad: [0; 7],
    };
    f.static_count += 1;
}

/// One way of running the stage, and what it did over every scenario.
struct Variant {
    label: &'static str,
    post_processor: &'static str,
    /// A parked car on the logged ego path 3 s ahead (see `block_the_path`).
    blocked: bool,
    /// `[safety.scoring] threads`.
    threads: usize,
    /// `keep_most_probable_when_safe` off: every frame scores all 24 candidates.
    every_candidate: bool,
    us: Vec<f64>,
    chosen: usize,
    reasons: [usize; 12],
    digest: u64,
}

impl Variant {
    fn new(label: &'static str, post_processor: &'static str) -> Self {
        Variant {
            label,
            post_processor,
            blocked: false,
            threads: 1,
            every_candidate: false,
            us: Vec::new(),
            chosen: 0,
            reasons: [0; 12],
            digest: safety::ANSWERS_DIGEST_START,
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out_dir = std::env::args().nth(1).map_or_else(
        || std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/results"),
        std::path::PathBuf::from,
    );
    let mut rows = Vec::new();
    // "blocked" puts a parked car on the logged ego path 3 s ahead, so that every candidate is
    // checked and refused (the default's worst case: 24 candidates through every check, then
    // the emergency-brake test and the fallback); "every candidate": the scoring stage scores
    // all 24 on every frame, on one thread and on two (the same answers: the same digest)
    let mut all = vec![
        Variant::new("basic", "basic"),
        Variant::new("scoring", "scoring"),
        Variant {
            threads: 2,
            ..Variant::new("scoring, 2 threads", "scoring")
        },
        Variant {
            every_candidate: true,
            ..Variant::new("scoring, every candidate", "scoring")
        },
        Variant {
            every_candidate: true,
            threads: 2,
            ..Variant::new("scoring, every candidate, 2 threads", "scoring")
        },
        Variant {
            blocked: true,
            ..Variant::new("basic, blocked", "basic")
        },
    ];
    for path in common::real_scenarios() {
        let scn = common::load(&path);
        let name = path
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into());
        for v in &mut all {
            let mut config = SafetyConfig {
                post_processor: v.post_processor.into(),
                ..Default::default()
            };
            config.scoring.threads = v.threads;
            config.scoring.keep_most_probable_when_safe = !v.every_candidate;
            let mut supervisor = Supervisor::new(config)?;
            let mut frames = common::RealFrames::new(&scn);
            let mut out = SafeTrajectory::boxed_zeroed();
            let mut us = Vec::new();
            let mut chosen = 0;
            let mut reasons = [0usize; reason::NAMES.len()];
            let mut digest = safety::ANSWERS_DIGEST_START;
            for t in frames.steps() {
                if !frames.build(t) {
                    continue;
                }
                if v.blocked {
                    block_the_path(&mut frames);
                }
                let start = Instant::now();
                let o =
                    supervisor.on_candidates(&frames.candidates, Some(&frames.frame), 0, &mut out);
                us.push(start.elapsed().as_secs_f64() * 1e6);
                chosen += usize::from(o.status == plan_status::CANDIDATE);
                count_reasons(&mut reasons, o.reasons);
                count_reasons(&mut v.reasons, o.reasons);
                safety::fold_answer(&mut digest, &out, false);
                safety::fold_answer(&mut v.digest, &out, false);
            }
            v.us.extend_from_slice(&us);
            v.chosen += chosen;
            let r = row(&name, v.label, &mut us, chosen, &reasons, digest);
            println!(
                "{:>8} {name}: p50 {:.0} us  p99 {:.0} us  max {:.0} us  ({} frames, {} chose a candidate; reasons {})",
                r.post_processor, r.p50_us, r.p99_us, r.max_us, r.frames, r.chosen, r.reasons
            );
            rows.push(r);
        }
    }
    for v in &mut all {
        let r = row("all", v.label, &mut v.us, v.chosen, &v.reasons, v.digest);
        println!(
            "{:>8} all: p50 {:.0} us  p99 {:.0} us  max {:.0} us  ({} frames, answers' digest {:016x})",
            r.post_processor, r.p50_us, r.p99_us, r.max_us, r.frames, r.digest
        );
        rows.push(r);
    }
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let load = load.split_whitespace().next().unwrap_or("?");
    let mut md = String::new();
    writeln!(
        md,
        "# Safety post-processors on the real scenarios: time per frame\n"
    )?;
    writeln!(
        md,
        "`cargo run --release -p safety --example postproc_real` — one `Supervisor::on_candidates` \
         call per frame (validation, the post-processor, the stage's bookkeeping), every step with \
         a full ego history of the {} real scenarios; frames from the perception adapter, 24 \
         candidates shaped from the logged ego future (`services/safety/tests/common`). One \
         thread unless the row says 2 (`[safety.scoring] threads`: the caller and a helper); \
         {cores} cores, load average {load} when it ended. \"every candidate\": \
         `keep_most_probable_when_safe` off, so every frame scores all 24 candidates and the \
         braking proposal (the stage's worst case; with the released model most frames of \
         `3bffdcff` do). \"basic, blocked\": the same \
         frames with a parked car put where the most probable candidate is 3 s ahead, so every \
         candidate goes through the default checks and is refused (the worst case). Reasons: \
         frames whose answer carried each reason bit.\n",
        common::real_scenarios().len()
    )?;
    writeln!(
        md,
        "| scenario | post-processor | frames | chose a candidate | p50 us | p99 us | max us | reasons |"
    )?;
    writeln!(md, "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |")?;
    let mut json = String::from("[\n");
    for (i, r) in rows.iter().enumerate() {
        writeln!(
            md,
            "| {} | {} | {} | {} | {:.0} | {:.0} | {:.0} | {} |",
            r.scenario,
            r.post_processor,
            r.frames,
            r.chosen,
            r.p50_us,
            r.p99_us,
            r.max_us,
            r.reasons
        )?;
        writeln!(
            json,
            "  {{\"scenario\": \"{}\", \"post_processor\": \"{}\", \"frames\": {}, \"chosen\": {}, \
             \"p50_us\": {:.1}, \"p99_us\": {:.1}, \"max_us\": {:.1}, \"reasons\": \"{}\", \"digest\": \"{:016x}\"}}{}",
            r.scenario,
            r.post_processor,
            r.frames,
            r.chosen,
            r.p50_us,
            r.p99_us,
            r.max_us,
            r.reasons,
            r.digest,
            if i + 1 < rows.len() { "," } else { "" }
        )?;
    }
    json.push_str("]\n");
    std::fs::create_dir_all(&out_dir)?;
    std::fs::write(out_dir.join("postproc-real.md"), md)?;
    std::fs::write(out_dir.join("postproc-real.json"), json)?;
    println!(
        "wrote {}",
        out_dir.join("postproc-real.{md,json}").display()
    );
    Ok(())
}
