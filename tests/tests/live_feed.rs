//! Replay through the live feed: every real scenario played by the replay publisher as the
//! vehicle's EgoStatus and ObjectList into `launcher run --live` (the adapter step-synchronous,
//! `--live-trigger ego_status`), four real processes, real iceoryx2, real ONNX Runtime. Every
//! frame is answered once and in order, and each SafeTrajectory is byte-identical (stamps
//! aside) to replaying the scenario: the replay frame builder's frames run through the library
//! path, which `loopback.rs` holds equal to replay mode through the processes.

use std::path::Path;
use std::time::Duration;

use ipc_link::PlannerConfig;
use ipc_types::{PerceptionFrame, SafeTrajectory, Zeroable};
use launcher::{InProcessChain, ReplayFeedOptions, run_replay_feed};
use perception_adapter::{FrameBuilder, FrameBuilderConfig};
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, bin_dir, comparable_bytes, real_scenarios,
    replayed_steps, require_model_and_ort, unique_prefix,
};

fn live_equals_replay(scenario_path: &Path) {
    let prefix = unique_prefix("live");
    // a deadline this machine always meets: the comparison is about content
    let config = TestConfig::new(&prefix, 60_000.0, "afap");
    let planner = PlannerConfig::load(&config.path).expect("config");
    let scenario = scenario::Scenario::load(scenario_path).expect("scenario loads");
    let steps = replayed_steps(&scenario, planner.adapter.start_step);
    assert!(!steps.is_empty());

    let map_arg = scenario_path.display().to_string();
    let launcher_process = LauncherProcess::start(
        &config,
        &["--live", "--map", &map_arg, "--live-trigger", "ego_status"],
    );
    let mut live_ids = Vec::new();
    let mut live_bytes = Vec::new();
    let report = run_replay_feed(
        &planner,
        &config.settings,
        &scenario,
        ReplayFeedOptions::default(),
        |plan| {
            live_ids.push(plan.header.frame_id);
            live_bytes.push(comparable_bytes(plan));
        },
    )
    .unwrap_or_else(|e| panic!("{}: replay feed: {e:#}", scenario_path.display()));
    launcher_process.signal(libc::SIGINT);
    let (status, output) = launcher_process.wait(Duration::from_secs(120));
    assert!(status.success(), "launcher failed:\n{output}");
    assert_domain_clean(&config.settings);
    assert_eq!(report.frames_expected, steps.len() as u64);

    // replay: the replay frame builder's frames through the library path
    let mut reference = InProcessChain::new(&planner).expect("in-process chain");
    let mut builder =
        FrameBuilder::new(&scenario, FrameBuilderConfig::default()).expect("valid scenario");
    let mut frame = PerceptionFrame::boxed_zeroed();
    let mut plan = SafeTrajectory::boxed_zeroed();
    let mut replay_bytes = Vec::new();
    for (k, &t) in steps.iter().enumerate() {
        builder
            .build_logged(t, k as u64 + 1, &mut frame)
            .expect("replay frame");
        reference
            .run(&frame, &mut plan)
            .unwrap_or_else(|e| panic!("in-process path, step {t}: {e:#}"));
        replay_bytes.push(comparable_bytes(&plan));
    }

    let expected: Vec<u64> = (1..=steps.len() as u64).collect();
    assert_eq!(live_ids, expected, "SafeTrajectories: each once, in order");
    let differing: Vec<u64> = live_bytes
        .iter()
        .zip(&replay_bytes)
        .zip(&expected)
        .filter(|((a, b), _)| a != b)
        .map(|(_, id)| *id)
        .collect();
    assert!(
        differing.is_empty(),
        "{}: SafeTrajectory through the live feed differs from replay for frames {differing:?}",
        scenario_path.display()
    );
    println!(
        "{}: {} steps sent, {} plans identical to replay",
        scenario_path.display(),
        report.steps,
        live_bytes.len()
    );
}

#[test]
fn every_real_scenario_through_the_live_feed_plans_as_replay() {
    require_model_and_ort();
    let _ = bin_dir();
    for s in real_scenarios() {
        live_equals_replay(&s);
    }
}

/// The vehicle's ego feed goes silent: the adapter (timer trigger) keeps publishing, holding
/// the last state, and after more than `stale_after_cycles` cycles flags the frames
/// STALE_INPUT; the flag crosses the tensorizer and inference, and the safety stage answers
/// with its flagged fallback. No timing is asserted: the test waits (bounded) for the flag.
#[test]
fn a_silent_ego_feed_gets_flagged_fallbacks_through_the_processes() {
    require_model_and_ort();
    let _ = bin_dir();
    let prefix = unique_prefix("stale");
    let config = TestConfig::new(&prefix, 60_000.0, "afap");
    // no warm-up: the first cycle after the first EgoStatus makes a frame
    let text = std::fs::read_to_string(&config.path).expect("test config");
    std::fs::write(
        &config.path,
        text.replace("start_step = 19", "start_step = 0"),
    )
    .expect("test config");
    let planner = PlannerConfig::load(&config.path).expect("config");
    assert_eq!(planner.adapter.start_step, 0);
    let scenario_path = process_tests::real_scenario("3bffdcff");
    let scenario = scenario::Scenario::load(&scenario_path).expect("scenario loads");
    let map_arg = scenario_path.display().to_string();
    let launcher_process = LauncherProcess::start(
        &config,
        &["--live", "--map", &map_arg, "--live-trigger", "timer"],
    );
    // one step of inputs, then silence
    let mut first_flags = Vec::new();
    run_replay_feed(
        &planner,
        &config.settings,
        &scenario,
        ReplayFeedOptions {
            max_steps: Some(1),
            ..ReplayFeedOptions::default()
        },
        |plan| first_flags.push(plan.header.flags),
    )
    .unwrap_or_else(|e| panic!("replay feed: {e:#}"));
    assert_eq!(first_flags.len(), 1);
    assert_eq!(
        first_flags[0] & ipc_types::flags::STALE_INPUT,
        0,
        "the frame of a fresh EgoStatus is not stale"
    );

    let mut stale: Option<Box<SafeTrajectory>> = None;
    {
        let ipc = ipc_link::Ipc::open(&config.settings, "observer").expect("observer node");
        let plans = ipc
            .subscriber::<SafeTrajectory>(&planner.services.safe_trajectory)
            .expect("plans");
        let give_up_ns = ipc_types::monotonic_ns() + 120_000_000_000;
        let exit = ipc_link::run_event_loop(
            &[&plans],
            || Some(give_up_ns),
            |wake| {
                if wake.deadline_passed {
                    return Ok(ipc_link::LoopControl::Stop);
                }
                plans.drain(|plan| {
                    if stale.is_none() && plan.header.flags & ipc_types::flags::STALE_INPUT != 0 {
                        let mut copy = SafeTrajectory::boxed_zeroed();
                        *copy = *plan;
                        stale = Some(copy);
                    }
                    Ok(())
                })?;
                Ok(if stale.is_some() {
                    ipc_link::LoopControl::Stop
                } else {
                    ipc_link::LoopControl::Continue
                })
            },
        )
        .expect("observer loop");
        assert_eq!(exit, ipc_link::LoopExit::Stopped);
    }
    launcher_process.signal(libc::SIGINT);
    let (status, output) = launcher_process.wait(Duration::from_secs(120));
    assert!(status.success(), "launcher failed:\n{output}");
    assert_domain_clean(&config.settings);

    let plan = stale.unwrap_or_else(|| {
        panic!("no SafeTrajectory flagged STALE_INPUT within 120 s of the ego feed going silent:\n{output}")
    });
    assert_ne!(plan.header.flags & ipc_types::flags::FALLBACK, 0);
    assert_ne!(plan.reasons & ipc_types::reason::STALE_INPUT, 0);
    assert_eq!(plan.candidate_index, -1);
    assert!(
        output.contains("stale_input"),
        "the run's summary names the reason:\n{output}"
    );
}

/// The Python live-feed publisher (`services/safety/python/live_publisher.py`) plays a real
/// scenario into `launcher run --live --live-trigger ego_status`: every step past the warm-up
/// gets its plan, in order, and the adapter refused and lost nothing.
#[test]
fn the_python_live_publisher_gets_a_plan_for_every_frame() {
    use std::process::Command;
    require_model_and_ort();
    let _ = bin_dir();
    let python = process_tests::venv_python();
    let prefix = unique_prefix("pylive");
    let config = TestConfig::new(&prefix, 60_000.0, "afap");
    let planner = PlannerConfig::load(&config.path).expect("config");
    let scenario_path = process_tests::real_scenario("0a1e6f0a");
    let scenario = scenario::Scenario::load(&scenario_path).expect("scenario loads");
    let frames = replayed_steps(&scenario, planner.adapter.start_step).len();
    let map_arg = scenario_path.display().to_string();
    let launcher_process = LauncherProcess::start(
        &config,
        &["--live", "--map", &map_arg, "--live-trigger", "ego_status"],
    );
    let out = Command::new(&python)
        .arg(process_tests::repo_root().join("services/safety/python/live_publisher.py"))
        .arg("--config")
        .arg(&config.path)
        .arg("--prefix")
        .arg(&prefix)
        .arg("--scenario")
        .arg(&scenario_path)
        .output()
        .expect("run the Python live publisher");
    launcher_process.signal(libc::SIGINT);
    let (status, output) = launcher_process.wait(Duration::from_secs(120));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "live_publisher.py failed:\n{stdout}{}\nlauncher:\n{output}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(status.success(), "launcher failed:\n{output}");
    assert_domain_clean(&config.settings);
    let ids: Vec<u64> = stdout
        .lines()
        .filter_map(|l| l.strip_prefix("frame "))
        .filter_map(|r| r.split(' ').next()?.parse().ok())
        .collect();
    assert_eq!(ids, (1..=frames as u64).collect::<Vec<_>>(), "{stdout}");
    assert!(
        output.contains("ego_refused=0") && output.contains("ego_lost=0"),
        "the adapter refused or lost inputs:\n{output}"
    );
}
