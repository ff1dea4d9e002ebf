//! `fuzz-borders`: runs the border fuzzer (see the `border_fuzz` crate) and writes what it saw.
//!
//!   fuzz-borders --execs 1000000 [--target NAME,...] [--seed S] [--out DIR]
//!
//! `--execs` is per target unless `--budget` gives per-target counts (`name=N,...`). A watchdog
//! thread aborts the run, naming the target and exec, when one input takes longer than
//! `--hang-s` (a hang). Exit status 1 when any crash was found. Writes `DIR/fuzz.json` and
//! `DIR/fuzz.md` (execs, accepted, refused by reason, crashes, seconds).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use border_fuzz::{Fuzzer, Target, TargetReport};
use clap::Parser;

#[derive(Parser)]
#[command(about = "Fuzzes every border where outside bytes enter the pipeline")]
struct Args {
    /// Inputs per target (when --budget does not name it).
    #[arg(long, default_value_t = 10_000)]
    execs: u64,
    /// Per-target inputs, `name=N,...`, overriding --execs for those named.
    #[arg(long)]
    budget: Option<String>,
    /// Targets, comma-separated (default: all).
    #[arg(long)]
    target: Option<String>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// First exec index (replays a reported exec with --execs 1).
    #[arg(long, default_value_t = 0)]
    first: u64,
    /// The repository root (seeds come from its data, model and config).
    #[arg(long, default_value = ".")]
    root: PathBuf,
    /// Where the report and any crashing inputs go.
    #[arg(long, default_value = "runs/fuzz")]
    out: PathBuf,
    /// One input taking longer than this is a hang.
    #[arg(long, default_value_t = 30.0)]
    hang_s: f64,
    /// Every this many accepted model files, one is loaded by ONNX Runtime (needs
    /// ORT_DYLIB_PATH).
    #[arg(long, default_value_t = 16)]
    deep_load_every: u64,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let targets: Vec<Target> = match &args.target {
        None => Target::ALL.to_vec(),
        Some(list) => list
            .split(',')
            .map(|n| {
                Target::from_name(n.trim()).ok_or_else(|| {
                    let names: Vec<&str> = Target::ALL.iter().map(|t| t.name()).collect();
                    anyhow::anyhow!("unknown target {n:?}; targets: {}", names.join(", "))
                })
            })
            .collect::<anyhow::Result<_>>()?,
    };
    let mut budget: BTreeMap<Target, u64> = targets.iter().map(|t| (*t, args.execs)).collect();
    if let Some(b) = &args.budget {
        for part in b.split(',') {
            let (name, n) = part
                .split_once('=')
                .ok_or_else(|| anyhow::anyhow!("--budget {part:?}: expected name=N"))?;
            let t = Target::from_name(name.trim())
                .ok_or_else(|| anyhow::anyhow!("--budget: unknown target {name:?}"))?;
            if let Some(slot) = budget.get_mut(&t) {
                *slot = n.trim().parse()?;
            }
        }
    }
    std::fs::create_dir_all(&args.out)?;
    let mut fuzzer = Fuzzer::new(&args.root, &args.out.join("scratch"), args.seed)?;
    fuzzer.deep_load_every = args.deep_load_every.max(1);
    if !fuzzer.loads_models() {
        eprintln!(
            "fuzz-borders: ORT_DYLIB_PATH is not set: model files get the structure check only \
             (source scripts/env.sh for the ONNX Runtime loads)"
        );
    }
    // panics are counted and reported, not printed one by one
    std::panic::set_hook(Box::new(|_| {}));

    // watchdog: the exec in progress and when it started
    let current = Arc::new((
        AtomicU64::new(u64::MAX),
        AtomicU64::new(0),
        AtomicU64::new(0),
    ));
    let start = Instant::now();
    {
        let current = current.clone();
        let hang = Duration::from_secs_f64(args.hang_s);
        let names: Vec<&'static str> = Target::ALL.iter().map(|t| t.name()).collect();
        std::thread::spawn(move || {
            loop {
                std::thread::sleep(Duration::from_millis(500));
                let (t, exec, since_ms) = (
                    current.0.load(Ordering::Relaxed),
                    current.1.load(Ordering::Relaxed),
                    current.2.load(Ordering::Relaxed),
                );
                if t == u64::MAX {
                    continue;
                }
                let now_ms = start.elapsed().as_millis() as u64;
                if now_ms.saturating_sub(since_ms) > hang.as_millis() as u64 {
                    eprintln!(
                        "fuzz-borders: HANG: target {} exec {exec} has run for more than {:?}",
                        names.get(t as usize).unwrap_or(&"?"),
                        hang
                    );
                    std::process::exit(3);
                }
            }
        });
    }

    let mut reports: Vec<(Target, TargetReport)> = Vec::new();
    let crash_dir = args.out.join("crashes");
    for &t in &targets {
        let n = budget[&t];
        let mut total = TargetReport::default();
        // in chunks, so the watchdog sees progress and the log shows it
        let chunk = 1000u64;
        let mut done = 0u64;
        let t_index = Target::ALL.iter().position(|x| *x == t).unwrap_or(0) as u64;
        while done < n {
            let this = chunk.min(n - done);
            for i in 0..this {
                let exec = args.first + done + i;
                current.0.store(t_index, Ordering::Relaxed);
                current.1.store(exec, Ordering::Relaxed);
                current
                    .2
                    .store(start.elapsed().as_millis() as u64, Ordering::Relaxed);
                let r = fuzzer.run(t, exec, 1, Some(&crash_dir));
                merge(&mut total, r);
            }
            done += this;
        }
        current.0.store(u64::MAX, Ordering::Relaxed);
        eprintln!(
            "fuzz-borders: {:<17} {:>9} execs, {:>9} accepted, {:>9} refused, {} crashes, {:.1} s",
            t.name(),
            total.execs,
            total.accepted,
            total.refused,
            total.crashes.len(),
            total.seconds
        );
        reports.push((t, total));
    }
    write_report(&args, &reports, fuzzer.loads_models())?;
    let crashes: usize = reports.iter().map(|(_, r)| r.crashes.len()).sum();
    if crashes > 0 {
        for (t, r) in &reports {
            for c in r.crashes.iter().take(5) {
                eprintln!(
                    "fuzz-borders: CRASH {} exec {} (replay: --target {} --seed {} --first {} --execs 1): {}",
                    t.name(),
                    c.exec,
                    t.name(),
                    args.seed,
                    c.exec,
                    c.what
                );
            }
        }
        std::process::exit(1);
    }
    Ok(())
}

fn merge(total: &mut TargetReport, r: TargetReport) {
    total.execs += r.execs;
    total.accepted += r.accepted;
    total.refused += r.refused;
    total.crashes.extend(r.crashes);
    for (k, v) in r.reasons {
        *total.reasons.entry(k).or_default() += v;
    }
    total.deep_loads += r.deep_loads;
    total.seconds += r.seconds;
}

fn write_report(args: &Args, reports: &[(Target, TargetReport)], deep: bool) -> anyhow::Result<()> {
    let execs: u64 = reports.iter().map(|(_, r)| r.execs).sum();
    let crashes: usize = reports.iter().map(|(_, r)| r.crashes.len()).sum();
    let json = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "seed": args.seed,
        "execs": execs,
        "crashes": crashes,
        "onnx_runtime_loads": deep,
        "targets": reports.iter().map(|(t, r)| serde_json::json!({
            "target": t.name(),
            "execs": r.execs,
            "accepted": r.accepted,
            "refused": r.refused,
            "crashes": r.crashes.iter().map(|c| serde_json::json!({
                "exec": c.exec, "what": c.what, "saved": c.saved,
            })).collect::<Vec<_>>(),
            "reasons": r.reasons,
            "onnx_runtime_loads": r.deep_loads,
            "seconds": r.seconds,
            "execs_per_s": r.execs as f64 / r.seconds.max(1e-9),
        })).collect::<Vec<_>>(),
    });
    std::fs::write(
        args.out.join("fuzz.json"),
        serde_json::to_string_pretty(&json)?,
    )?;
    let mut md = format!(
        "# Border fuzzing\n\n`{}`\n\n{execs} inputs in all, **{crashes} crashes**, seed {}. \
         Structure-aware mutation from valid seeds (no coverage guidance: none runs on stable \
         Rust here); every input goes the way an accepted one goes in the pipeline.\n\n\
         | target | execs | accepted | refused | crashes | execs/s | refusal reasons (most seen) |\n\
         | --- | ---: | ---: | ---: | ---: | ---: | --- |\n",
        json["command"].as_str().unwrap_or(""),
        args.seed
    );
    for (t, r) in reports {
        let mut reasons: Vec<(&String, &u64)> = r.reasons.iter().collect();
        reasons.sort_by(|a, b| b.1.cmp(a.1));
        let top: Vec<String> = reasons
            .iter()
            .take(8)
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        let extra = if t == &Target::OnnxModel {
            format!(" ({} loaded by ONNX Runtime)", r.deep_loads)
        } else {
            String::new()
        };
        md.push_str(&format!(
            "| {}{extra} | {} | {} | {} | {} | {:.0} | {}{} |\n",
            t.name(),
            r.execs,
            r.accepted,
            r.refused,
            r.crashes.len(),
            r.execs as f64 / r.seconds.max(1e-9),
            top.join("; "),
            if reasons.len() > 8 {
                format!("; ... {} reasons in all", reasons.len())
            } else {
                String::new()
            }
        ));
    }
    std::fs::write(args.out.join("fuzz.md"), md)?;
    Ok(())
}
