//! Cuts training samples from scenarios with the service's own frame builder and tensorizer
//! and writes safetensors shards plus `manifest.json` (see the `dataset` crate).
//!
//! `cargo run --release -p dataset --bin build-dataset -- --out DIR [--config FILE.json]
//!  [--stride N] [--max-per-scene N] [--force-split test] INPUT...`

use anyhow::Context;
use clap::Parser;
use dataset::{DatasetConfig, Split, build_dataset};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(about = "Build EMoE training shards from scenario files")]
struct Args {
    /// Scenario files or directories of them (.json, .bin, .bincode).
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Output directory (shards and manifest.json).
    #[arg(long)]
    out: PathBuf,
    /// A JSON DatasetConfig; flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// A sample every N steps.
    #[arg(long)]
    stride: Option<usize>,
    /// Most training samples per scene type (0: no cap).
    #[arg(long)]
    max_per_scene: Option<usize>,
    /// Put every scenario into this split (train, val, test).
    #[arg(long)]
    force_split: Option<String>,
    /// Samples per shard.
    #[arg(long)]
    shard_samples: Option<usize>,
    /// JSON lines of closed-loop states labelled by the expert (`dagger-collect`), added to
    /// the config's `visited` files.
    #[arg(long)]
    visited: Vec<PathBuf>,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let mut config = match &args.config {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?
        }
        None => DatasetConfig::default(),
    };
    if let Some(s) = args.stride {
        config.stride_steps = s;
    }
    if let Some(m) = args.max_per_scene {
        config.max_per_scene_train = (m > 0).then_some(m);
    }
    if let Some(s) = &args.force_split {
        config.force_split = Some(s.parse::<Split>()?);
    }
    if let Some(n) = args.shard_samples {
        config.shard_samples = n;
    }
    config.visited.extend(args.visited.iter().cloned());
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} scenarios {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let manifest = build_dataset(&args.inputs, &args.out, &config, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish();
    for (split, e) in &manifest.splits {
        println!(
            "{:5} {:6} samples from {:4} scenarios in {} shards  {:?}",
            split.name(),
            e.samples,
            e.scenarios,
            e.shards.len(),
            e.per_scene
        );
    }
    println!("dropped: {:?}", manifest.dropped);
    println!("manifest: {}", args.out.join("manifest.json").display());
    Ok(())
}
