//! The process boundary as a plug-in point: the example external post-processor (Python, the
//! iceoryx2 PyPI package, `services/safety/python/`) takes the safety stage's place in a real
//! pipeline replaying a real scenario. Every frame the adapter sends is answered exactly once,
//! in order, by that process (its run file), with a plan that is finite and starts at the ego;
//! nothing is left in /dev/shm.

use std::time::Duration;

use ipc_link::{PlannerConfig, read_run_file};
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, real_scenarios, replayed_steps, repo_root,
    require_model_and_ort, shm_leftovers, unique_prefix, venv_python,
};

#[test]
fn the_python_post_processor_replaces_the_safety_stage() {
    require_model_and_ort();
    let python = venv_python();
    let script = repo_root().join("services/safety/python/external_postprocessor.py");
    assert!(script.is_file(), "{}", script.display());
    let prefix = unique_prefix("extpp");
    // a deadline this machine meets, so candidates (not deadline fallbacks) reach the script
    let config = TestConfig::new(&prefix, 60_000.0, "afap");
    let planner = PlannerConfig::load(&config.path).expect("config");
    let scenario_path = real_scenarios()
        .into_iter()
        .find(|p| p.to_string_lossy().contains("motion-forecasting"))
        .expect("the real motion-forecasting scenario");
    let scenario = scenario::Scenario::load(&scenario_path).expect("scenario loads");
    let max_frames = 25usize;
    let expected = replayed_steps(&scenario, planner.adapter.start_step)
        .len()
        .min(max_frames);
    let run_file = config.dir.join("external.jsonl");
    let _ = std::fs::remove_file(&run_file);
    let cmd = format!("{} {}", python.display(), script.display());
    let args = [
        "--scenario",
        &scenario_path.display().to_string(),
        "--max-frames",
        &max_frames.to_string(),
        "--run-file",
        &run_file.display().to_string(),
        "--safety-cmd",
        &cmd,
    ]
    .map(|s| s.to_string());
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let (status, output) = LauncherProcess::start(&config, &argv).wait(Duration::from_secs(600));
    assert!(status.success(), "the run failed:\n{output}");
    assert!(
        output.contains("external-postprocessor: answered"),
        "the external process ran and stopped cleanly:\n{output}"
    );

    let run = read_run_file(&run_file).expect("the external post-processor wrote its run file");
    assert_eq!(run.len(), expected, "every frame answered once:\n{output}");
    for pair in run.windows(2) {
        assert!(
            pair[1].frame_id == pair[0].frame_id + 1,
            "frames in order, none missing"
        );
    }
    let ego = scenario.ego();
    for (r, step) in run
        .iter()
        .zip(replayed_steps(&scenario, planner.adapter.start_step))
    {
        assert!(
            matches!(r.status.as_str(), "candidate" | "stop"),
            "{}",
            r.status
        );
        assert!(r.stamps_ns[3][0] > 0 && r.stamps_ns[3][1] >= r.stamps_ns[3][0]);
        assert!(r.end_x_m.is_finite() && r.end_y_m.is_finite());
        // the plan ends within 8 s of driving from where the ego was (<= 40 m/s)
        let (x, y) = (ego.x[step], ego.y[step]);
        let d = ((r.end_x_m - x).powi(2) + (r.end_y_m - y).powi(2)).sqrt();
        assert!(
            d < 320.0,
            "frame {}: plan end {d:.1} m from the ego",
            r.frame_id
        );
    }
    assert!(
        shm_leftovers(&prefix).is_empty(),
        "{:?}",
        shm_leftovers(&prefix)
    );
    assert_domain_clean(&config.settings);
}
