//! Hot-swap in the running pipeline: while a real scenario is replayed at 20 Hz through the four
//! processes, the serving model file is replaced again and again by atomic rename, alternating
//! two valid models and slipping in bad files (truncated, not ONNX). No frame is dropped, every
//! frame is answered by its deadline (counted, at a deadline this machine meets), every answer
//! names a valid model's version (never a refused file's), and both models served. The latency
//! distribution is printed, not asserted.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use ipc_link::{PlannerConfig, read_run_file};
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, real_scenario, replayed_steps, two_models,
    unique_prefix,
};

/// Writes `bytes` next to `target` and renames it over `target` (what a deployment does).
fn rename_into(dir: &Path, target: &Path, n: usize, bytes: &[u8]) {
    let staging = dir.join(format!("staging-{n}.onnx"));
    std::fs::write(&staging, bytes).expect("write staging model");
    std::fs::rename(&staging, target).expect("atomic rename over the serving model");
}

#[test]
fn models_swap_between_frames_during_a_20hz_replay_and_bad_files_are_refused() {
    let ((model_a, version_a), (model_b, version_b)) = two_models();
    let bytes_a = std::fs::read(&model_a).expect("model a");
    let bytes_b = std::fs::read(&model_b).expect("model b");

    let prefix = unique_prefix("swap");
    let config = TestConfig::new(&prefix, 5_000.0, "2x");
    // look at the model file often, so many swaps fit into one replay
    let text = std::fs::read_to_string(&config.path).expect("config");
    std::fs::write(
        &config.path,
        text.replace("[inference]\n", "[inference]\nmodel_poll_ms = 40\n"),
    )
    .expect("config");
    let planner = PlannerConfig::load(&config.path).expect("config loads");
    let serving: PathBuf = config.dir.join("serving.onnx");
    std::fs::write(&serving, &bytes_a).expect("serving model");

    let scenario_path = real_scenario("3bffdcff");
    let scenario = scenario::Scenario::load(&scenario_path).expect("scenario");
    let expected = replayed_steps(&scenario, planner.adapter.start_step).len();
    let run_file = config.dir.join("swap.jsonl");
    let _ = std::fs::remove_file(&run_file);

    let stop = Arc::new(AtomicBool::new(false));
    let renames = Arc::new(AtomicUsize::new(0));
    let bad_files = Arc::new(AtomicUsize::new(0));
    let swapper = {
        let (stop, renames, bad_files) = (stop.clone(), renames.clone(), bad_files.clone());
        let (dir, serving) = (config.dir.clone(), serving.clone());
        let run_file = run_file.clone();
        std::thread::spawn(move || {
            // start deploying once frames flow (the first answers are in the run file), so the
            // swaps fall inside the replay whatever the machine's speed
            while !stop.load(Ordering::Relaxed)
                && std::fs::read_to_string(&run_file).map_or(0, |t| t.lines().count()) < 5
            {
                std::thread::sleep(Duration::from_millis(20));
            }
            let mut n = 0usize;
            while !stop.load(Ordering::Relaxed) && n < 50 {
                // b, truncated, a, not ONNX, b, ...: valid models alternate, a bad one between
                let (bytes, bad): (Vec<u8>, bool) = match n % 4 {
                    0 => (bytes_b.clone(), false),
                    1 => (bytes_a[..bytes_a.len() / 2].to_vec(), true),
                    2 => (bytes_a.clone(), false),
                    _ => (b"this is not an ONNX model".to_vec(), true),
                };
                if bad {
                    bad_files.fetch_add(1, Ordering::Relaxed);
                }
                rename_into(&dir, &serving, n, &bytes);
                renames.fetch_add(1, Ordering::Relaxed);
                n += 1;
                // a bad file stays longer: the loader may still be validating the model before
                // it (a pause in the test driver only, not in the code under test)
                std::thread::sleep(Duration::from_millis(if bad { 600 } else { 300 }));
            }
        })
    };

    let args = [
        "--scenario".to_string(),
        scenario_path.display().to_string(),
        "--model".to_string(),
        serving.display().to_string(),
        "--run-file".to_string(),
        run_file.display().to_string(),
    ];
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let (status, output) = LauncherProcess::start(&config, &argv).wait(Duration::from_secs(600));
    stop.store(true, Ordering::Relaxed);
    swapper.join().expect("swapper thread");
    assert!(status.success(), "the run failed:\n{output}");

    let run = read_run_file(&run_file).expect("run file");
    assert_eq!(run.len(), expected, "no frame dropped");
    for pair in run.windows(2) {
        assert_eq!(pair[1].frame_id, pair[0].frame_id + 1, "in order");
    }
    let misses = run
        .iter()
        .filter(|r| r.stamps_ns[3][1] > r.deadline_ns)
        .count();
    assert_eq!(misses, 0, "frames answered after their deadline");
    let mut served_a = 0;
    let mut served_b = 0;
    for r in &run {
        match r.model_version.as_str() {
            v if v == version_a => served_a += 1,
            v if v == version_b => served_b += 1,
            // a frame inference did not run (superseded by a newer one) carries no version
            "" => assert_eq!(r.candidate_index, -1),
            other => panic!(
                "frame {} names an unknown model version {other:?}",
                r.frame_id
            ),
        }
    }
    assert!(
        served_a > 0 && served_b > 0,
        "both models served ({served_a} / {served_b} frames): swaps happened"
    );
    let swaps_logged = output.matches("model swapped between frames").count();
    let refusals_logged = output
        .matches("refused; the old model keeps serving")
        .count();
    assert!(swaps_logged >= 1, "the stage logs its swaps:\n{output}");
    assert!(
        refusals_logged >= 1,
        "bad files are refused with a logged reason:\n{output}"
    );
    let mut e2e_ms: Vec<f64> = run
        .iter()
        .map(|r| (r.stamps_ns[3][1].saturating_sub(r.stamps_ns[0][1])) as f64 / 1e6)
        .collect();
    e2e_ms.sort_by(f64::total_cmp);
    let pct = |q: f64| e2e_ms[((e2e_ms.len() - 1) as f64 * q).round() as usize];
    println!(
        "hot swap: {} frames, {} renames ({} bad), {swaps_logged} swaps and {refusals_logged} refusals logged, \
         frames by model a/b/none {served_a}/{served_b}/{}; end to end ms p50 {:.1} p99 {:.1} max {:.1}",
        run.len(),
        renames.load(Ordering::Relaxed),
        bad_files.load(Ordering::Relaxed),
        run.len() - served_a - served_b,
        pct(0.5),
        pct(0.99),
        pct(1.0)
    );
    assert_domain_clean(&config.settings);
}
