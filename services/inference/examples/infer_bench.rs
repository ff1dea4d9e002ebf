//! Latency of `Model::infer` on the golden frame, in-process (no IPC): the ONNX Runtime call and
//! the whole call (input views + run + output conversion).
//!
//! `cargo run --release -p inference --example infer_bench -- MODEL [FRAMES] [THREADS] [cpu|cuda]`
//! with `ORT_DYLIB_PATH` set (`source scripts/env.sh`).

use inference::{InferenceConfig, Model, ProviderChoice, golden_features, runtime_info};
use ipc_types::prelude::*;

/// Nearest rank (`ipc_types::latency`), 0 for no samples.
fn percentile(sorted: &[u32], p: f64) -> u32 {
    ipc_types::latency::nearest_rank(sorted, p).unwrap_or(0)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(model_path) = args.first() else {
        return Err("usage: infer_bench MODEL [FRAMES] [THREADS] [cpu|cuda]".into());
    };
    let frames: usize = args.get(1).map_or(Ok(200), |s| s.parse())?;
    let threads: usize = args.get(2).map_or(Ok(0), |s| s.parse())?;
    let mut config = InferenceConfig::new(model_path);
    config.intra_threads = threads;
    if args.get(3).is_some_and(|s| s == "cuda") {
        config.provider = ProviderChoice::Cuda { device_id: 0 };
    }
    let mut model = Model::load(&config)?;
    if let Some(info) = runtime_info() {
        println!(
            "runtime {} (CUDA provider compiled in: {})",
            info.dylib_path.display(),
            info.cuda_compiled_in
        );
    }
    println!(
        "model {} on {}{}",
        model.version(),
        model.provider(),
        model
            .provider_note()
            .map(|n| format!(" ({n})"))
            .unwrap_or_default()
    );
    let features = golden_features();
    let mut out = PlanCandidates::boxed_zeroed();
    let (mut ort_us, mut total_us) = (Vec::with_capacity(frames), Vec::with_capacity(frames));
    for _ in 0..frames {
        let s = model.infer(&features, &mut out)?;
        ort_us.push(s.ort_us);
        total_us.push(s.total_us);
    }
    let mut outside: Vec<u32> = total_us
        .iter()
        .zip(&ort_us)
        .map(|(t, o)| t.saturating_sub(*o))
        .collect();
    outside.sort_unstable();
    ort_us.sort_unstable();
    total_us.sort_unstable();
    for (name, v) in [("ort run", &ort_us), ("infer total", &total_us)] {
        println!(
            "{name:>12}: p50 {} us  p95 {} us  p99 {} us  max {} us  ({frames} frames, intra threads {})",
            percentile(v, 0.5),
            percentile(v, 0.95),
            percentile(v, 0.99),
            v.last().copied().unwrap_or(0),
            if threads == 0 {
                "default".to_string()
            } else {
                threads.to_string()
            }
        );
    }
    println!(
        "outside ORT (per frame, total - run): p50 {} us  p99 {} us",
        percentile(&outside, 0.5),
        percentile(&outside, 0.99)
    );
    Ok(())
}
