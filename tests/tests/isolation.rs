//! Isolation and shutdown: pipelines with their own prefixes run side by side without seeing
//! each other, Ctrl-C stops every stage cleanly, and nothing is left in /dev/shm.

use std::time::Duration;

use ipc_link::{Ipc, LoopControl, PlannerConfig, read_run_file, run_event_loop};
use ipc_types::{PerceptionFrame, SafeTrajectory, monotonic_ns};
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, bin_dir, real_scenarios,
    require_model_and_ort, unique_prefix,
};

#[test]
fn two_pipelines_with_their_own_prefixes_run_in_parallel() {
    require_model_and_ort();
    let _ = bin_dir();
    let scenarios = real_scenarios();
    let runs: Vec<_> = (0..2)
        .map(|i| {
            let scenario = scenarios[i % scenarios.len()].display().to_string();
            std::thread::spawn(move || {
                let prefix = unique_prefix("iso");
                let config = TestConfig::new(&prefix, 60_000.0, "afap");
                let run_file = config.dir.join("run.jsonl");
                let run_arg = run_file.display().to_string();
                let (status, output) = LauncherProcess::start(
                    &config,
                    &[
                        "--scenario",
                        &scenario,
                        "--max-frames",
                        "12",
                        "--run-file",
                        &run_arg,
                    ],
                )
                .wait(Duration::from_secs(300));
                (config, run_file, status, output)
            })
        })
        .collect();
    for r in runs {
        let (config, run_file, status, output) = r.join().expect("pipeline thread");
        assert!(status.success(), "{output}");
        let records = read_run_file(&run_file).expect("run file");
        // answers only: a `late` line is candidates that came after their frame's deadline
        // answer (kept for the timing figures), not a second answer
        let ids: Vec<u64> = records
            .iter()
            .filter(|r| !r.late)
            .map(|r| r.frame_id)
            .collect();
        assert_eq!(
            ids,
            (1..=12).collect::<Vec<_>>(),
            "its own 12 frames, none of the other's (all lines: {:?})",
            records
                .iter()
                .map(|r| (r.frame_id, r.status.as_str(), r.late))
                .collect::<Vec<_>>()
        );
        assert_domain_clean(&config.settings);
    }
}

#[test]
fn sigint_to_the_launcher_stops_every_stage_cleanly() {
    require_model_and_ort();
    let prefix = unique_prefix("sigint");
    let config = TestConfig::new(&prefix, 60_000.0, "realtime");
    let planner = PlannerConfig::load(&config.path).expect("config");
    let scenario = real_scenarios()[0].display().to_string();
    let launcher_process = {
        let ipc = Ipc::open(&config.settings, "observer").expect("observer");
        let plans = ipc
            .subscriber::<SafeTrajectory>(&planner.services.safe_trajectory)
            .expect("plans");
        // --extra-subscribers 1 makes the adapter wait for this observer on both ends
        let frames = ipc
            .subscriber::<PerceptionFrame>(&planner.services.perception_frame)
            .expect("frames");
        let launcher_process = LauncherProcess::start(
            &config,
            &["--scenario", &scenario, "--extra-subscribers", "1"],
        );
        // stop the pipeline mid-replay, once it has answered a few frames
        let mut seen = 0;
        let give_up_ns = monotonic_ns() + 120_000_000_000;
        run_event_loop(
            &[&plans, &frames],
            || Some(give_up_ns),
            |wake| {
                frames.drain(|_| Ok(()))?;
                plans.drain(|_| {
                    seen += 1;
                    Ok(())
                })?;
                Ok(if seen >= 3 || wake.deadline_passed {
                    LoopControl::Stop
                } else {
                    LoopControl::Continue
                })
            },
        )
        .expect("observer loop");
        assert!(seen >= 3, "the pipeline answered frames before the stop");
        launcher_process.signal(libc::SIGINT);
        launcher_process
    };
    let (status, output) = launcher_process.wait(Duration::from_secs(60));
    assert!(status.success(), "a Ctrl-C stop is a clean stop:\n{output}");
    for stage in ["perception-adapter", "tensorizer", "inference", "safety"] {
        assert!(
            output.contains(&format!(
                "stage exited stage=\"{stage}\" status=exit status: 0"
            )),
            "{stage} exited cleanly:\n{output}"
        );
    }
    assert_domain_clean(&config.settings);
}
