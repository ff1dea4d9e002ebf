//! Faults: `kill -9` of a stage in the middle of a real-time replay (real processes, real
//! iceoryx2, real ONNX Runtime). The launcher restarts it; meanwhile the safety stage answers
//! every frame at its deadline with its fallback. An outside controller (this test, subscribed
//! to `SafeTrajectory` before the replay starts) sees every frame the feed published answered
//! exactly once and in order, the answers of the outage flagged `FALLBACK`, and answers built
//! from the model's candidates again once the stage is back. The run file holds the restart.
//!
//! Timings (the worst gap between two answers, how long after its restart the stage served
//! again) are printed and, with `EMOE_FAULTS_OUT=<file>`, appended to that file as one JSON
//! line per run for `scripts/faults.sh`, which writes `docs/results/faults.md`; they are not
//! asserted.

use std::io::Write as _;
use std::time::Duration;

use ipc_link::{Ipc, LoopControl, PlannerConfig, read_run_events, read_run_file, run_event_loop};
use ipc_types::{PerceptionFrame, SafeTrajectory, Stage, flags, monotonic_ns, plan_status};
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, bin_dir, real_scenario, replayed_steps,
    require_model_and_ort, stage_pid, unique_prefix,
};

/// One answer as the controller saw it.
#[derive(Debug, Clone)]
struct Answer {
    frame_id: u64,
    received_ns: u64,
    flags: u32,
    status: u8,
    /// Built from the model's candidates: the inference stage stamped it.
    from_model: bool,
}

/// Kills `stage` with SIGKILL once the controller has `kill_after` answers, and watches the
/// rest of the replay. `expect_fallbacks`: the outage is long enough that frames must be
/// answered without the model (the inference stage reloads its model); a restarted tensorizer
/// or safety stage may be back before any deadline passes (the frames in flight reach it
/// through the PerceptionFrame link's history).
fn kill_during_replay(stage: &str, kill_after: usize, expect_fallbacks: bool) {
    require_model_and_ort();
    let _ = bin_dir();
    let deadline_ms: f64 = std::env::var("EMOE_FAULTS_DEADLINE_MS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(250.0);
    let prefix = unique_prefix(&format!("fault_{}", stage.replace('-', "_")));
    let config = TestConfig::new(&prefix, deadline_ms, "realtime");
    let planner = PlannerConfig::load(&config.path).expect("config");
    // the shortest real scenario: 91 frames, 9 s at 10 Hz
    let scenario_path = real_scenario("0a1e6f0a");
    let scenario = scenario::Scenario::load(&scenario_path).expect("scenario loads");
    let expected = replayed_steps(&scenario, planner.adapter.start_step).len() as u64;
    assert!(
        expected as usize > kill_after + 30,
        "{expected} frames: too few to see the restart"
    );
    let run_file = config.dir.join("run.jsonl");

    let mut answers: Vec<Answer> = Vec::new();
    let mut published: Vec<u64> = Vec::new();
    let mut killed: Option<(i32, u64)> = None;
    let launcher;
    {
        let ipc = Ipc::open(&config.settings, "controller").expect("controller node");
        // what the feed published (the adapter waits for this observer too)
        let frames = ipc
            .subscriber::<PerceptionFrame>(&planner.services.perception_frame)
            .expect("frames");
        let plans = ipc
            .subscriber::<SafeTrajectory>(&planner.services.safe_trajectory)
            .expect("plans");
        let scenario_arg = scenario_path.display().to_string();
        let run_arg = run_file.display().to_string();
        launcher = LauncherProcess::start(
            &config,
            &[
                "--scenario",
                &scenario_arg,
                "--extra-subscribers",
                "1",
                "--run-file",
                &run_arg,
            ],
        );
        let give_up_ns = monotonic_ns() + 300_000_000_000;
        let exit = run_event_loop(
            &[&frames, &plans],
            || Some(give_up_ns),
            |wake| {
                if wake.deadline_passed {
                    return Ok(LoopControl::Stop);
                }
                frames.drain(|frame| {
                    published.push(frame.header.frame_id);
                    Ok(())
                })?;
                plans.drain(|plan| {
                    answers.push(Answer {
                        frame_id: plan.header.frame_id,
                        received_ns: monotonic_ns(),
                        flags: plan.header.flags,
                        status: plan.status,
                        from_model: plan.header.stamp(Stage::Inference).published_ns != 0,
                    });
                    Ok(())
                })?;
                if killed.is_none() && answers.len() >= kill_after {
                    let Some(pid) = stage_pid(stage, &prefix) else {
                        return Err(ipc_link::LinkError::handler(format!(
                            "no {stage} process of prefix {prefix} to kill"
                        )));
                    };
                    // SAFETY: kill(2) on a pid just read from /proc, a stage of this test's
                    // own pipeline (its command line names this test's unique prefix).
                    unsafe {
                        libc::kill(pid, libc::SIGKILL);
                    }
                    killed = Some((pid, monotonic_ns()));
                }
                Ok(if answers.len() as u64 >= expected {
                    LoopControl::Stop
                } else {
                    LoopControl::Continue
                })
            },
        );
        let exit = exit.unwrap_or_else(|e| panic!("controller loop: {e}"));
        assert_eq!(
            exit,
            ipc_link::LoopExit::Stopped,
            "the controller gave up after {} answers",
            answers.len()
        );
    }
    let (status, output) = launcher.wait(Duration::from_secs(120));
    assert!(status.success(), "launcher failed:\n{output}");
    assert_domain_clean(&config.settings);
    let (killed_pid, killed_ns) = killed.expect("the stage was killed");

    // every frame the feed published: answered once, in order
    let ids: Vec<u64> = answers.iter().map(|a| a.frame_id).collect();
    assert_eq!(
        published,
        (1..=expected).collect::<Vec<_>>(),
        "PerceptionFrames: each once, in order"
    );
    assert_eq!(
        ids, published,
        "SafeTrajectories: each frame once, in order"
    );
    // the launcher restarted the stage once, and says so in the run file
    let events = read_run_events(&run_file).expect("run file events");
    assert_eq!(events.len(), 1, "restart events: {events:?}\n{output}");
    let restart = &events[0];
    assert_eq!(
        (
            restart.event.as_str(),
            restart.stage.as_str(),
            restart.attempt
        ),
        ("restart", stage, 1)
    );
    assert!(restart.exit.contains("9"), "{}", restart.exit);
    assert!(output.contains("stage died: restarting it"), "{output}");
    assert_ne!(stage_pid(stage, &prefix), Some(killed_pid));
    // the safety stage's run file: every frame answered once, the restart line apart
    let records: Vec<u64> = read_run_file(&run_file)
        .expect("run file")
        .into_iter()
        .filter(|r| !r.late)
        .map(|r| r.frame_id)
        .collect();
    assert_eq!(records, (1..=expected).collect::<Vec<_>>());

    // an answer without the model is always a flagged fallback
    for a in &answers {
        if !a.from_model {
            assert_ne!(
                a.flags & flags::FALLBACK,
                0,
                "frame {} answered without the model is not flagged as a fallback",
                a.frame_id
            );
            assert_ne!(a.status, plan_status::CANDIDATE, "frame {}", a.frame_id);
        }
    }
    // the outage: after the kill (and the few frames answered before it died, still on their
    // way), the answers without the model until it serves again
    let after_kill = answers.iter().position(|a| a.received_ns >= killed_ns);
    let after_kill = after_kill.expect("answers after the kill");
    let first_fallback = answers[after_kill..]
        .iter()
        .position(|a| !a.from_model)
        .map(|i| after_kill + i);
    if expect_fallbacks {
        let first = first_fallback
            .unwrap_or_else(|| panic!("no answer without the model after the kill: {answers:?}"));
        assert!(
            first - after_kill < planner.ipc.subscriber_buffer,
            "{} answers from the model after the kill: more than were in flight",
            first - after_kill
        );
    }
    let outage_from = first_fallback.unwrap_or(after_kill);
    let back = answers[outage_from..]
        .iter()
        .position(|a| a.from_model)
        .map(|i| outage_from + i);
    let outage = &answers[outage_from..back.unwrap_or(answers.len())];
    // ... and the model serves again after the restart
    let back = back.unwrap_or_else(|| {
        panic!(
            "no answer from the model after the restart of {stage} ({} fallbacks since the kill)",
            outage.len()
        )
    });

    // the figures (printed; appended for scripts/faults.sh)
    let worst_gap_ms = answers
        .windows(2)
        .map(|w| (w[1].received_ns - w[0].received_ns) as f64 / 1e6)
        .fold(0.0, f64::max);
    let gap_before_ms = answers[..after_kill]
        .windows(2)
        .map(|w| (w[1].received_ns - w[0].received_ns) as f64 / 1e6)
        .fold(0.0, f64::max);
    // the first answer from the model received after the new process was started
    let restarted_ns = restart.died_ns + restart.backoff_ms * 1_000_000;
    let served = answers[back..]
        .iter()
        .find(|a| a.from_model && a.received_ns >= restarted_ns)
        .map_or(answers[back].received_ns, |a| a.received_ns);
    let served_after_restart_ms = (served as f64 - restarted_ns as f64).max(0.0) / 1e6;
    let outage_ms = (served - killed_ns) as f64 / 1e6;
    let line = format!(
        "{{\"stage\": \"{stage}\", \"fault\": \"SIGKILL\", \"frames\": {expected}, \
         \"killed_after_answers\": {kill_after}, \"fallback_answers\": {}, \
         \"deadline_ms\": {deadline_ms}, \"worst_gap_ms\": {worst_gap_ms:.1}, \
         \"worst_gap_before_kill_ms\": {gap_before_ms:.1}, \"outage_ms\": {outage_ms:.1}, \
         \"model_back_after_restart_ms\": {served_after_restart_ms:.1}, \
         \"backoff_ms\": {}, \"answered_once_in_order\": true}}",
        outage.len(),
        restart.backoff_ms
    );
    println!("{line}");
    if let Some(path) = std::env::var_os("EMOE_FAULTS_OUT") {
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .expect("EMOE_FAULTS_OUT");
        writeln!(f, "{line}").expect("EMOE_FAULTS_OUT");
    }
}

#[test]
fn inference_killed_mid_replay_is_restarted_and_every_frame_answered() {
    kill_during_replay("inference", 20, true);
}

#[test]
fn tensorizer_killed_mid_replay_is_restarted_and_every_frame_answered() {
    kill_during_replay("tensorizer", 20, false);
}

#[test]
fn safety_killed_mid_replay_is_restarted_and_every_frame_answered() {
    // the frames in flight when it died reach the new process through the PerceptionFrame
    // link's history; it goes on after the last answer of the run file
    kill_during_replay("safety", 20, false);
}
