//! A feed faster than the model: frames are still answered exactly once and in order (the
//! adapter checks that and fails the run otherwise); the inference stage runs the newest
//! waiting frame and answers the older ones empty (flag `INFERENCE_SKIPPED`), so the safety
//! stage falls back for them (reason `inference_skipped`) instead of the queue growing.

use std::time::Duration;

use ipc_link::read_run_file;
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, bin_dir, real_scenarios,
    require_model_and_ort, unique_prefix,
};

#[test]
fn a_feed_faster_than_the_model_is_still_answered_frame_by_frame() {
    require_model_and_ort();
    let _ = bin_dir();
    let prefix = unique_prefix("overload");
    // 20 x real time: a frame every 5 ms, far faster than the network runs on a CPU
    let config = TestConfig::new(&prefix, 60_000.0, "20x");
    let run_file = config.dir.join("run.jsonl");
    let scenario = real_scenarios()[0].display().to_string();
    let run_arg = run_file.display().to_string();
    let (status, output) = LauncherProcess::start(
        &config,
        &[
            "--scenario",
            &scenario,
            "--max-frames",
            "30",
            "--run-file",
            &run_arg,
        ],
    )
    .wait(Duration::from_secs(300));
    assert!(status.success(), "{output}");
    let answers: Vec<_> = read_run_file(&run_file)
        .expect("run file")
        .into_iter()
        .filter(|r| !r.late)
        .collect();
    let ids: Vec<u64> = answers.iter().map(|r| r.frame_id).collect();
    assert_eq!(ids, (1..=30).collect::<Vec<_>>());
    let superseded = answers
        .iter()
        .filter(|r| r.reasons.iter().any(|x| x == "no_candidates"))
        .count();
    let ran = answers.iter().filter(|r| r.ort_us.is_some()).count();
    // a frame answered without the model says so: the inference stage's flag, the safety
    // stage's reason; a frame that ran has neither
    for r in &answers {
        let flagged = r.flags & ipc_types::flags::INFERENCE_SKIPPED != 0;
        let reason = r.reasons.iter().any(|x| x == "inference_skipped");
        assert_eq!(
            flagged, reason,
            "frame {}: flag and reason disagree",
            r.frame_id
        );
        assert_eq!(
            flagged,
            r.ort_us.is_none(),
            "frame {}: skipped exactly when the model did not run",
            r.frame_id
        );
    }
    println!("overload: {ran} frames ran the model, {superseded} were answered without it");
    assert!(ran >= 1, "the newest frame is always run");
    assert_domain_clean(&config.settings);
}
