//! `map-scaling`: adapter start-up, frame build, tensorize and one closed-loop EMoE step on
//! generated grid-city maps of growing size and on the real recordings, written as
//! `PREFIX.md` and `PREFIX.json`. A thin shell over `learned_planner::map_scaling`.

use anyhow::{Context, Result, bail};
use clap::Parser;
use learned_planner::map_scaling::{
    MapScalingOptions, MapScalingRun, measure_map, run_markdown, write_scenario,
};
use learned_planner::{DEFAULT_MODEL_PATH, EmoePlanner, EmoePlannerConfig, scenario_files};
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "map-scaling",
    about = "What a map's size costs the planning chain"
)]
struct Cli {
    /// Lane counts of the generated grid cities (the nearest grid is built).
    #[arg(long, value_delimiter = ',', default_value = "100,1000,10000")]
    sizes: Vec<usize>,
    /// Real scenarios (files or directories); none with --no-real.
    #[arg(long, default_value = "../shared/data/real")]
    real: Vec<PathBuf>,
    #[arg(long)]
    no_real: bool,
    /// The ONNX model of the closed-loop step.
    #[arg(long, default_value = DEFAULT_MODEL_PATH)]
    model: PathBuf,
    /// Skip the closed-loop step (no model needed).
    #[arg(long)]
    no_closed_loop: bool,
    /// Skip the closed loop on maps with more lanes than this.
    #[arg(long)]
    closed_loop_max_lanes: Option<usize>,
    #[arg(long, default_value_t = 3)]
    startup_reps: usize,
    #[arg(long, default_value_t = 50)]
    frames: usize,
    #[arg(long, default_value_t = 40)]
    steps: usize,
    /// What this run is (the table's heading).
    #[arg(long, default_value = "after")]
    label: String,
    /// The commit measured (the table says so).
    #[arg(long, default_value = "")]
    commit: String,
    /// A run written earlier (PREFIX.json) to show beside this one.
    #[arg(long)]
    before: Option<PathBuf>,
    /// Output prefix: writes PREFIX.md and PREFIX.json (appended, a dot in PREFIX kept).
    #[arg(long, default_value = "docs/results/map-scaling")]
    out: PathBuf,
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "?".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} cores, load average {load} at the start")
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let options = MapScalingOptions {
        startup_reps: cli.startup_reps,
        frames: cli.frames,
        steps: cli.steps,
        closed_loop_max_lanes: cli.closed_loop_max_lanes,
    };
    let mut planner = if cli.no_closed_loop {
        None
    } else {
        let mut config = EmoePlannerConfig::new(&cli.model);
        config.name = "emoe".into();
        Some(
            EmoePlanner::new(config)
                .context("the closed-loop step's planner (or --no-closed-loop)")?,
        )
    };
    let mut run = MapScalingRun {
        label: cli.label.clone(),
        command: std::env::args().collect::<Vec<_>>().join(" "),
        machine: machine(),
        commit: cli.commit.clone(),
        rows: Vec::new(),
    };
    let work = std::env::temp_dir().join(format!("map-scaling-{}", std::process::id()));
    std::fs::create_dir_all(&work)?;
    let mut maps: Vec<(String, PathBuf)> = Vec::new();
    for &n in &cli.sizes {
        let grid = scenario::GridCity::with_lanes(n);
        let name = format!("grid-{}", grid.lane_count());
        let path = work.join(format!("{name}.json"));
        write_scenario(&grid.build(&name), &path)?;
        maps.push((name, path));
    }
    if !cli.no_real {
        let files = scenario_files(&cli.real)?;
        if files.is_empty() {
            bail!("no real scenarios under {:?} (or pass --no-real)", cli.real);
        }
        for f in files {
            let name = f.file_stem().map_or_else(
                || f.display().to_string(),
                |s| s.to_string_lossy().into_owned(),
            );
            maps.push((name, f));
        }
    }
    for (name, path) in &maps {
        eprintln!("map-scaling: {name}");
        let row = measure_map(name, path, &options, planner.as_mut())
            .with_context(|| format!("{name} ({})", path.display()))?;
        eprintln!("  {row:?}");
        run.rows.push(row);
    }
    let _ = std::fs::remove_dir_all(&work);

    let mut md = String::from("# Map scaling\n\n");
    md.push_str(
        "What a map's size costs: the adapter's start-up (`Scenario::load` of the JSON file + \
         `FrameBuilder::new`), one `FrameBuilder::build_logged`, one `Tensorizer::tensorize`, \
         `sim::World::new`, the EMoE planner's per-scenario `reset` and one closed-loop step \
         (`sim::simulate` wall time less `reset`, per step; ONNX Runtime included, then \
         without it). Milliseconds, medians. Generated maps: `scenario::GridCity` grid cities \
         of straight two-way roads and one connector per junction movement, without \
         intersection flags or lane connectivity (nuScenes-style centrelines), with crosswalks \
         and kerbs; then the five real recordings. Targets (issue 14): per-frame cost from 100 \
         to 10,000 lanes grows at most 2x; start-up under 1 s at 10,000 lanes. Regenerate with \
         `bash scripts/map-scaling.sh`. The machine is shared (see the load average): single \
         figures move by tens of per cent between runs; the ratios are what to read. A `-` in \
         a closed-loop column: not run (`--closed-loop-max-lanes`); the code before the \
         indexes rebuilt the frame builder (its `builder` column) at every closed-loop \
         step.\n\n",
    );
    md.push_str(&run_markdown(&run));
    if let Some(before) = &cli.before {
        let text = std::fs::read_to_string(before)
            .with_context(|| format!("--before {}", before.display()))?;
        let before: MapScalingRun = serde_json::from_str(&text)?;
        md.push('\n');
        md.push_str(&run_markdown(&before));
        let _ = writeln!(md, "\nRatios before / after:\n");
        let _ = writeln!(md, "| map | start-up | frame | closed-loop step |");
        let _ = writeln!(md, "|---|---:|---:|---:|");
        for a in &run.rows {
            let Some(b) = before.rows.iter().find(|b| b.map == a.map) else {
                continue;
            };
            let ratio = |x: Option<f64>, y: Option<f64>| match (x, y) {
                (Some(x), Some(y)) if y > 0.0 => format!("{:.0}x", x / y),
                _ => "-".into(),
            };
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} |",
                a.map,
                ratio(Some(b.startup_ms), Some(a.startup_ms)),
                ratio(Some(b.frame_ms), Some(a.frame_ms)),
                ratio(b.step_ms, a.step_ms),
            );
        }
    }
    let md_path = learned_planner::report_path(&cli.out, "md");
    let json_path = learned_planner::report_path(&cli.out, "json");
    std::fs::write(&md_path, md).with_context(|| md_path.display().to_string())?;
    std::fs::write(&json_path, serde_json::to_string_pretty(&run)?)
        .with_context(|| json_path.display().to_string())?;
    eprintln!(
        "map-scaling: wrote {} and {}",
        md_path.display(),
        json_path.display()
    );
    Ok(())
}
