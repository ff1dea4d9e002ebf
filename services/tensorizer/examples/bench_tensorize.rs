//! Micro-benchmark of `Tensorizer::tensorize` (and, for scale, `FrameBuilder::build_logged`)
//! on every frame of the real scenarios. Writes p50/p99/max in microseconds to a JSON file; no
//! timing is asserted anywhere.
//!
//! `cargo run --release -p tensorizer --example bench_tensorize -- [--reps N] [--out FILE]
//!  [--data DIR] [--no-validate-input]`

use anyhow::{Context, bail};
use ipc_types::prelude::*;
use perception_adapter::{FrameBuilder, FrameBuilderConfig};
use std::path::PathBuf;
use std::time::Instant;
use tensorizer::{Tensorizer, TensorizerConfig};

/// Nearest rank (`ipc_types::latency`), NaN for no samples.
fn percentile(sorted: &[f64], q: f64) -> f64 {
    ipc_types::latency::nearest_rank(sorted, q).unwrap_or(f64::NAN)
}

fn summary(mut v: Vec<f64>) -> serde_json::Value {
    v.sort_by(f64::total_cmp);
    serde_json::json!({
        "samples": v.len(),
        "p50_us": percentile(&v, 0.5),
        "p99_us": percentile(&v, 0.99),
        "max_us": v.last().copied().unwrap_or(f64::NAN),
        "mean_us": v.iter().sum::<f64>() / v.len().max(1) as f64,
    })
}

fn main() -> anyhow::Result<()> {
    let mut reps = 20usize;
    let mut validate_input = true;
    let mut out = PathBuf::from("target/bench/tensorize.json");
    let mut data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real");
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--reps" => reps = args.next().context("--reps N")?.parse()?,
            "--out" => out = args.next().context("--out FILE")?.into(),
            "--data" => data = args.next().context("--data DIR")?.into(),
            "--no-validate-input" => validate_input = false,
            other => bail!("unknown argument {other}"),
        }
    }
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&data)
        .with_context(|| format!("reading {}", data.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    paths.sort();
    let mut frame = PerceptionFrame::boxed_zeroed();
    let mut tensors = FeatureTensors::boxed_zeroed();
    let mut tensorizer = Tensorizer::new(TensorizerConfig {
        validate_input,
        ..TensorizerConfig::default()
    });
    let mut tensorize_us = Vec::new();
    let mut build_us = Vec::new();
    let mut per_scenario = Vec::new();
    let mut frames = 0usize;
    for p in &paths {
        let s = scenario::Scenario::load(p)?;
        let mut builder = FrameBuilder::new(&s, FrameBuilderConfig::default())?;
        let mut mine = Vec::new();
        for t in 0..s.num_steps {
            let t0 = Instant::now();
            builder.build_logged(t, t as u64 + 1, &mut frame)?;
            build_us.push(t0.elapsed().as_secs_f64() * 1e6);
            for _ in 0..reps {
                let t0 = Instant::now();
                let stats = tensorizer.tensorize(&frame, &mut tensors)?;
                let us = t0.elapsed().as_secs_f64() * 1e6;
                std::hint::black_box(stats);
                tensorize_us.push(us);
                mine.push(us);
            }
            frames += 1;
        }
        per_scenario.push(serde_json::json!({
            "scenario": p.file_name().map(|n| n.to_string_lossy().into_owned()),
            "frames": s.num_steps,
            "tensorize": summary(mine),
        }));
    }
    let report = serde_json::json!({
        "what": "Tensorizer::tensorize on every frame of the real scenarios (default config), \
                 each frame repeated `reps` times; build_logged once per frame",
        "profile": if cfg!(debug_assertions) { "debug" } else { "release" },
        "frames": frames,
        "reps": reps,
        "validate_input": validate_input,
        "tensorize": summary(tensorize_us),
        "build_logged": summary(build_us),
        "per_scenario": per_scenario,
    });
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&out, serde_json::to_string_pretty(&report)?)?;
    println!("{}", serde_json::to_string_pretty(&report["tensorize"])?);
    println!("build_logged: {}", report["build_logged"]);
    println!("written to {}", out.display());
    Ok(())
}
