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
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn row(scenario: &str, name: &'static str, us: &mut [f64], chosen: usize) -> Row {
    us.sort_by(f64::total_cmp);
    Row {
        scenario: scenario.to_string(),
        post_processor: name,
        frames: us.len(),
        chosen,
        p50_us: quantile(us, 0.5),
        p99_us: quantile(us, 0.99),
        max_us: us[us.len() - 1],
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out_dir = std::env::args().nth(1).map_or_else(
        || std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/results"),
        std::path::PathBuf::from,
    );
    let mut rows = Vec::new();
    let mut all: Vec<(&'static str, Vec<f64>, usize)> = safety::POST_PROCESSORS
        .iter()
        .map(|&n| (n, Vec::new(), 0))
        .collect();
    for path in common::real_scenarios() {
        let scn = common::load(&path);
        let name = path
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into());
        for (pp, all_us, all_chosen) in &mut all {
            let config = SafetyConfig {
                post_processor: (*pp).into(),
                ..Default::default()
            };
            let mut supervisor = Supervisor::new(config)?;
            let mut frames = common::RealFrames::new(&scn);
            let mut out = SafeTrajectory::boxed_zeroed();
            let mut us = Vec::new();
            let mut chosen = 0;
            for t in frames.steps() {
                if !frames.build(t) {
                    continue;
                }
                let start = Instant::now();
                let o =
                    supervisor.on_candidates(&frames.candidates, Some(&frames.frame), 0, &mut out);
                us.push(start.elapsed().as_secs_f64() * 1e6);
                chosen += usize::from(o.status == plan_status::CANDIDATE);
            }
            all_us.extend_from_slice(&us);
            *all_chosen += chosen;
            let r = row(&name, pp, &mut us, chosen);
            println!(
                "{:>8} {name}: p50 {:.0} us  p99 {:.0} us  max {:.0} us  ({} frames, {} chose a candidate)",
                r.post_processor, r.p50_us, r.p99_us, r.max_us, r.frames, r.chosen
            );
            rows.push(r);
        }
    }
    for (pp, us, chosen) in &mut all {
        let r = row("all", pp, us, *chosen);
        println!(
            "{:>8} all: p50 {:.0} us  p99 {:.0} us  max {:.0} us  ({} frames)",
            r.post_processor, r.p50_us, r.p99_us, r.max_us, r.frames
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
         thread; {cores} cores, load average {load} when it ended.\n",
        common::real_scenarios().len()
    )?;
    writeln!(
        md,
        "| scenario | post-processor | frames | chose a candidate | p50 us | p99 us | max us |"
    )?;
    writeln!(md, "| --- | --- | ---: | ---: | ---: | ---: | ---: |")?;
    let mut json = String::from("[\n");
    for (i, r) in rows.iter().enumerate() {
        writeln!(
            md,
            "| {} | {} | {} | {} | {:.0} | {:.0} | {:.0} |",
            r.scenario, r.post_processor, r.frames, r.chosen, r.p50_us, r.p99_us, r.max_us
        )?;
        write!(
            json,
            "  {{\"scenario\": \"{}\", \"post_processor\": \"{}\", \"frames\": {}, \"chosen\": {}, \
             \"p50_us\": {:.1}, \"p99_us\": {:.1}, \"max_us\": {:.1}}}{}\n",
            r.scenario,
            r.post_processor,
            r.frames,
            r.chosen,
            r.p50_us,
            r.p99_us,
            r.max_us,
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
