//! Bad input, through real processes: a malformed scenario file, NaN in a frame, counts over
//! capacity, time going backwards, a bad config, a stage that cannot start. Each ends in a
//! clear error or a rejected frame with its reason, counted and logged; nothing crashes or
//! hangs (every wait is bounded), and nothing is left in /dev/shm.

use std::time::Duration;

use ipc_link::{Ipc, LoopControl, PlannerConfig, run_event_loop};
use ipc_types::{
    FRAME_AGENTS, FeatureTensors, PerceptionFrame, PlanCandidates, SafeTrajectory, Stage, T_H,
    monotonic_ns, plan_status, reason,
};
use perception_adapter::{FrameBuilder, FrameBuilderConfig};
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, real_scenarios, require_model_and_ort,
    shm_leftovers, unique_prefix,
};

#[test]
fn a_malformed_scenario_file_stops_the_pipeline_with_a_clear_error() {
    require_model_and_ort();
    let prefix = unique_prefix("badjson");
    let config = TestConfig::new(&prefix, 36.0, "afap");
    for (name, text, expect) in [
        (
            "broken.json",
            "{ \"format\": \"emoe-scenario\", ",
            "scenario",
        ),
        ("empty.json", "", "scenario"),
    ] {
        let bad = config.dir.join(name);
        std::fs::write(&bad, text).expect("write bad scenario");
        let arg = bad.display().to_string();
        let (status, output) =
            LauncherProcess::start(&config, &["--scenario", &arg]).wait(Duration::from_secs(120));
        assert!(!status.success(), "a malformed scenario must fail the run");
        assert!(
            output.contains("stage perception-adapter died"),
            "the error names the stage:\n{output}"
        );
        assert!(
            output.contains(expect) && output.contains(name),
            "the error names the file:\n{output}"
        );
        assert!(
            shm_leftovers(&prefix).is_empty(),
            "{:?}",
            shm_leftovers(&prefix)
        );
    }
}

#[test]
fn a_bad_config_is_refused_naming_the_key() {
    let prefix = unique_prefix("badcfg");
    let config = TestConfig::new(&prefix, 36.0, "afap");
    let text = std::fs::read_to_string(&config.path).expect("config");
    for (broken, key) in [
        (
            text.replace("deadline_ms = 36", "deadline_ms = -3"),
            "pipeline.deadline_ms",
        ),
        (
            text.replace("start_step = 19", "start_step = 19\nstart_stp = 3"),
            "start_stp",
        ),
        (
            text.replace("provider = \"cpu\"", "provider = \"tpu\""),
            "inference.provider",
        ),
        // the typed subtables of [safety]: a limit out of range, a misspelt field, a bad
        // post-processor name; refused by the launcher before any stage starts
        (
            text.replace("[safety]", "[safety]\nlimits = { max_speed_mps = 300 }"),
            "safety.limits: max_speed_mps must be in (0, 70] m/s",
        ),
        (
            text.replace("[safety]", "[safety.stop]\ndecel_mps = 2"),
            "safety.stop: unknown field `decel_mps`",
        ),
        (
            text.replace("[safety]", "[safety]\npost_processor = \"fancy\""),
            "unknown post-processor",
        ),
        // [tensorizer]: a radius that cannot be, and a misspelt key
        (
            text.replace("[tensorizer]", "[tensorizer]\nmap_radius_m = -5.0"),
            "map_radius_m = -5 must be positive",
        ),
        (
            text.replace("[tensorizer]", "[tensorizer]\nagent_radius = 50.0"),
            "[tensorizer]: unknown field `agent_radius`",
        ),
    ] {
        std::fs::write(&config.path, &broken).expect("write config");
        let (status, output) =
            LauncherProcess::start(&config, &["--external-feed"]).wait(Duration::from_secs(60));
        assert!(!status.success(), "bad config must fail");
        assert!(output.contains(key), "the error names `{key}`:\n{output}");
        assert!(
            !output.contains("stage ") && !output.contains("Stack backtrace"),
            "refused before any stage starts, in one line:\n{output}"
        );
    }
    assert!(shm_leftovers(&prefix).is_empty());
}

#[test]
fn a_stage_that_cannot_start_is_named_and_the_rest_are_stopped() {
    let prefix = unique_prefix("death");
    let config = TestConfig::new(&prefix, 36.0, "afap");
    let scenario = real_scenarios()[0].display().to_string();
    let (status, output) = LauncherProcess::start(
        &config,
        &[
            "--scenario",
            &scenario,
            "--model",
            "/nonexistent/model.onnx",
        ],
    )
    .wait(Duration::from_secs(120));
    assert!(!status.success());
    assert!(
        output.contains("stage inference died"),
        "the launcher names the stage:\n{output}"
    );
    assert!(output.contains("/nonexistent/model.onnx"), "{output}");
    assert_domain_clean(&config.settings);
}

/// How the test corrupts frame `id` (1-based) before publishing it.
fn corrupt(id: u64, frame: &mut PerceptionFrame, previous_time_us: i64) -> Option<&'static str> {
    match id {
        3 => {
            frame.ego.history[T_H - 1].x = f64::NAN;
            Some("NaN or infinite")
        }
        5 => {
            frame.agent_count = FRAME_AGENTS as u32 + 1;
            Some("exceeds capacity")
        }
        7 => {
            frame.header.scenario_time_us = previous_time_us - 100_000;
            Some("does not move forward")
        }
        _ => None,
    }
}

/// This test's feed node on an `--external-feed` pipeline: frames out, plans in, once the
/// three stages have attached. Drop them (and any other port of the node) before
/// [`stop_external_feed`].
fn feed_ports(
    config: &TestConfig,
    names: &ipc_link::ServiceNames,
) -> (
    Ipc,
    ipc_link::LinkPublisher<PerceptionFrame>,
    ipc_link::LinkSubscriber<SafeTrajectory>,
) {
    let ipc = Ipc::open(&config.settings, "feed").expect("feed node");
    let frames = ipc
        .publisher::<PerceptionFrame>(&names.perception_frame)
        .expect("frames");
    let plans = ipc
        .subscriber::<SafeTrajectory>(&names.safe_trajectory)
        .expect("plans");
    wait_for_chain(&ipc, names, &plans);
    (ipc, frames, plans)
}

/// SIGTERM to the launcher of an `--external-feed` pipeline: it must stop cleanly and leave
/// nothing in the domain. Returns its output.
fn stop_external_feed(launcher: LauncherProcess, config: &TestConfig) -> String {
    launcher.signal(libc::SIGTERM);
    let (status, output) = launcher.wait(Duration::from_secs(60));
    assert!(status.success(), "launcher:\n{output}");
    assert_domain_clean(&config.settings);
    output
}

/// Waits (bounded) until the three stages of an `--external-feed` pipeline have attached.
fn wait_for_chain(
    ipc: &Ipc,
    names: &ipc_link::ServiceNames,
    plans: &ipc_link::LinkSubscriber<SafeTrajectory>,
) {
    let give_up_ns = monotonic_ns() + 120_000_000_000;
    let ready = || {
        ipc.subscriber_count::<PerceptionFrame>(&names.perception_frame) >= 2
            && ipc.subscriber_count::<FeatureTensors>(&names.feature_tensors) >= 1
            && ipc.subscriber_count::<PlanCandidates>(&names.plan_candidates) >= 1
            && plans.publisher_count() >= 1
    };
    run_event_loop(
        &[plans],
        || Some((monotonic_ns() + 20_000_000).min(give_up_ns)),
        |_| {
            Ok(if ready() || monotonic_ns() >= give_up_ns {
                LoopControl::Stop
            } else {
                LoopControl::Continue
            })
        },
    )
    .expect("wait for the stages");
    assert!(ready(), "the stages did not come up");
    plans.connect().expect("connect");
}

/// Waits (bounded) until `answers` holds `n` plans.
fn wait_for_answers(
    plans: &ipc_link::LinkSubscriber<SafeTrajectory>,
    answers: &mut Vec<SafeTrajectory>,
    n: usize,
) {
    let give_up_ns = monotonic_ns() + 120_000_000_000;
    run_event_loop(
        &[plans],
        || Some(give_up_ns),
        |wake| {
            plans.drain(|p| {
                answers.push(*p);
                Ok(())
            })?;
            Ok(if answers.len() >= n || wake.deadline_passed {
                LoopControl::Stop
            } else {
                LoopControl::Continue
            })
        },
    )
    .expect("wait for the answer");
    assert_eq!(answers.len(), n, "frame {n} was not answered");
}

/// Frame `id` of the scenario, stamped and sent with a long deadline; `corrupt` may change it.
fn send_frame(
    frames: &ipc_link::LinkPublisher<PerceptionFrame>,
    builder: &mut FrameBuilder<'_>,
    id: u64,
    corrupt: impl FnOnce(&mut PerceptionFrame),
) -> i64 {
    send_frame_at(frames, builder, 19 + id as usize, id, corrupt)
}

/// As [`send_frame`], the frame of scenario step `step`.
fn send_frame_at(
    frames: &ipc_link::LinkPublisher<PerceptionFrame>,
    builder: &mut FrameBuilder<'_>,
    step: usize,
    id: u64,
    corrupt: impl FnOnce(&mut PerceptionFrame),
) -> i64 {
    let mut frame = frames.loan_for_overwrite().expect("loan");
    builder
        .build_logged(step, id, &mut frame)
        .expect("build frame");
    corrupt(&mut frame);
    let time_us = frame.header.scenario_time_us;
    let now = monotonic_ns();
    frame.header.stamp_mut(Stage::Adapter).published_ns = now;
    frame.header.deadline_ns = now + 60_000_000_000;
    frame.send().expect("send");
    time_us
}

#[test]
fn bad_frames_are_rejected_with_their_reason_counted_and_still_answered() {
    require_model_and_ort();
    const FRAMES: u64 = 9;
    let prefix = unique_prefix("badframe");
    let config = TestConfig::new(&prefix, 60_000.0, "afap");
    let planner = PlannerConfig::load(&config.path).expect("config");
    let names = &planner.services;
    let scenario = scenario::Scenario::load(&real_scenarios()[0]).expect("scenario");
    let mut builder =
        FrameBuilder::new(&scenario, FrameBuilderConfig::default()).expect("frame builder");

    let launcher_process = LauncherProcess::start(&config, &["--external-feed"]);
    let mut answers: Vec<SafeTrajectory> = Vec::new();
    let mut expected_reject_texts = Vec::new();
    {
        let (_ipc, frames, plans) = feed_ports(&config, names);
        let mut previous_time_us = 0;
        for id in 1..=FRAMES {
            previous_time_us = send_frame(&frames, &mut builder, id, |frame| {
                if let Some(text) = corrupt(id, frame, previous_time_us) {
                    expected_reject_texts.push((id, text));
                }
            });
            // back-pressure: wait (bounded) for this frame's answer
            wait_for_answers(&plans, &mut answers, id as usize);
        }
    }
    let output = stop_external_feed(launcher_process, &config);

    let ids: Vec<u64> = answers.iter().map(|a| a.header.frame_id).collect();
    assert_eq!(
        ids,
        (1..=FRAMES).collect::<Vec<_>>(),
        "each frame answered once, in order"
    );
    for a in &answers {
        let id = a.header.frame_id;
        let rejected = expected_reject_texts.iter().any(|(i, _)| *i == id);
        assert_eq!(
            a.reasons & reason::INVALID_MESSAGE != 0,
            rejected,
            "frame {id}: reasons {:#x}",
            a.reasons
        );
        if rejected {
            assert_ne!(a.status, plan_status::CANDIDATE, "frame {id}");
            assert_eq!(a.candidate_index, -1, "frame {id}");
        }
    }
    for (id, text) in &expected_reject_texts {
        assert!(
            output.contains(text),
            "frame {id}: the reason ({text}) is logged:\n{output}"
        );
    }
    // counted: both stages that read PerceptionFrames refused the same three
    let rejected_3 = output
        .lines()
        .filter(|l| l.contains(&format!("received {FRAMES}")) && l.contains("rejected 3"))
        .count();
    assert_eq!(
        rejected_3, 2,
        "tensorizer and safety count 3 rejections:\n{output}"
    );
}

/// Candidates nobody's frame asked for, published into the chain by a second publisher (a
/// misbehaving neighbour): one under another contract, one for a frame id far beyond any the
/// feed sent. The safety stage refuses both, counted and logged, and publishes neither: every
/// frame is still answered exactly once, in order, by the model (found by fuzzing the safety
/// stage's logic: such candidates used to go out under their own header, and an id far ahead
/// made every later frame look answered already).
#[test]
fn candidates_for_no_frame_of_the_run_are_refused_and_the_chain_goes_on() {
    require_model_and_ort();
    const FRAMES: u64 = 6;
    let prefix = unique_prefix("badcand");
    let config = TestConfig::new(&prefix, 60_000.0, "afap");
    let planner = PlannerConfig::load(&config.path).expect("config");
    let names = &planner.services;
    let scenario = scenario::Scenario::load(&real_scenarios()[0]).expect("scenario");
    let mut builder =
        FrameBuilder::new(&scenario, FrameBuilderConfig::default()).expect("frame builder");

    let launcher_process = LauncherProcess::start(&config, &["--external-feed"]);
    let mut answers: Vec<SafeTrajectory> = Vec::new();
    {
        let (ipc, frames, plans) = feed_ports(&config, names);
        let rogue = ipc
            .publisher::<PlanCandidates>(&names.plan_candidates)
            .expect("a second publisher of candidates");
        for id in 1..=FRAMES {
            if id == 3 {
                // after frame 2 is answered, before frame 3 exists
                let template = answers[1].header;
                let mut c = rogue.loan_zeroed().expect("loan");
                c.header = template;
                c.header.frame_id = 1_000_000;
                c.candidate_count = 0;
                c.send().expect("send");
                let mut c = rogue.loan_zeroed().expect("loan");
                c.header = template;
                c.header.frame_id = 3;
                c.header.contract_hash ^= 1;
                c.send().expect("send");
            }
            send_frame(&frames, &mut builder, id, |_| {});
            wait_for_answers(&plans, &mut answers, id as usize);
        }
    }
    let output = stop_external_feed(launcher_process, &config);
    let ids: Vec<u64> = answers.iter().map(|a| a.header.frame_id).collect();
    assert_eq!(
        ids,
        (1..=FRAMES).collect::<Vec<_>>(),
        "each frame answered once, in order, none of the rogue candidates"
    );
    for a in &answers {
        assert_eq!(
            a.header.contract_hash,
            ipc_types::contract_hash(),
            "frame {}: answered under this build's contract",
            a.header.frame_id
        );
    }
    for a in &answers {
        assert_eq!(
            a.reasons & (reason::INVALID_MESSAGE | reason::FRAME_MISMATCH),
            0,
            "frame {}: refused because of the rogue messages (reasons {:#x})",
            a.header.frame_id,
            a.reasons
        );
    }
    assert!(
        output.contains("beyond the newest frame taken"),
        "the far-ahead candidates are refused with their reason:\n{output}"
    );
    assert!(
        output.contains("contract hash"),
        "the foreign-contract candidates are refused with their reason:\n{output}"
    );
}

/// Candidates published for `frame` by a second publisher right after the frame: they reach
/// the safety stage long before the model's own (the tensorizer and ONNX Runtime take
/// milliseconds), so the frame is answered from these. Every mode leaves with the ego's speed
/// and accelerates at `accel`; `curvature` bends it (a circle of radius 1 / curvature, 0:
/// straight).
fn rogue_candidates(
    rogue: &ipc_link::LinkPublisher<PlanCandidates>,
    frame: &ipc_types::Header,
    ego: &ipc_types::MapState,
    accel: f32,
    curvature: f32,
) {
    let mut c = rogue.loan_zeroed().expect("loan");
    c.header = *frame;
    c.map_from_ego = [ego.x, ego.y, ego.heading];
    c.candidate_count = ipc_types::K_A as u32;
    let v0 = ego.vx.hypot(ego.vy) as f32;
    for traj in c.trajectories.iter_mut() {
        for (i, p) in traj.iter_mut().enumerate() {
            let t = 0.1 * (i + 1) as f32;
            let v = v0 + accel * t;
            let s = v0 * t + 0.5 * accel * t * t;
            let h = curvature * s;
            let (x, y) = if curvature.abs() < 1e-6 {
                (s, 0.0)
            } else {
                (h.sin() / curvature, (1.0 - h.cos()) / curvature)
            };
            *p = [x, y, h, v];
        }
    }
    c.probabilities = [1.0 / ipc_types::K_A as f32; ipc_types::K_A];
    c.scene_probabilities = [1.0 / ipc_types::N_SCENE as f32; ipc_types::N_SCENE];
    c.send().expect("send");
}

/// The default post-processor (`basic`) in the running pipeline: candidates that drive into a
/// vehicle standing in the ego's path are refused with `collision_risk`, candidates that leave
/// the road with `off_road`, and the frame gets a fallback stop instead; a frame with clean
/// candidates is answered by them.
#[test]
fn candidates_through_a_stopped_vehicle_or_off_the_road_are_refused_with_their_reason() {
    require_model_and_ort();
    let prefix = unique_prefix("refuse");
    let config = TestConfig::new(&prefix, 60_000.0, "afap");
    let planner = PlannerConfig::load(&config.path).expect("config");
    let names = &planner.services;
    let scenario = scenario::Scenario::load(&real_scenarios()[0]).expect("scenario");
    let mut builder =
        FrameBuilder::new(&scenario, FrameBuilderConfig::default()).expect("frame builder");

    let launcher_process = LauncherProcess::start(&config, &["--external-feed"]);
    let mut answers: Vec<SafeTrajectory> = Vec::new();
    {
        let (ipc, frames, plans) = feed_ports(&config, names);
        let rogue = ipc
            .publisher::<PlanCandidates>(&names.plan_candidates)
            .expect("a second publisher of candidates");
        // 1: a vehicle standing where the modes are at 2.5 s; 2: modes bending off the road
        // (a 15 m circle at the ego's speed, about 6 m/s: 2.4 m/s^2 sideways, a quarter turn in
        // 4 s); 3: the next frame, straight modes, nothing in the way
        for (id, accel, curvature) in [(1u64, 1.0f32, 0.0f32), (2, 0.0, 1.0 / 15.0), (3, 1.0, 0.0)]
        {
            let mut header = None;
            let mut ego = None;
            send_frame(&frames, &mut builder, id, |frame| {
                let e = frame.ego.history[T_H - 1];
                if id == 1 {
                    let v0 = e.vx.hypot(e.vy);
                    let d = v0 * 2.5 + 0.5 * 2.5 * 2.5;
                    let n = frame.agent_count as usize;
                    let a = &mut frame.agents[n];
                    frame.agent_count += 1;
                    a.track_id = 999_999;
                    a.history_valid = [1; T_H];
                    a.history = [ipc_types::MapState {
                        x: e.x + d * e.heading.cos(),
                        y: e.y + d * e.heading.sin(),
                        heading: e.heading,
                        vx: 0.0,
                        vy: 0.0,
                    }; T_H];
                    a.agent_type = ipc_types::agent_type::VEHICLE;
                    a.length_m = 4.5;
                    a.width_m = 2.0;
                }
                ego = Some(e);
                header = Some(frame.header);
            });
            let (header, ego) = (header.expect("header"), ego.expect("ego"));
            // sent at once, long before the model's own (tensorizer + ONNX Runtime, > 10 ms
            // here): the candidates overtake their frame in the safety stage, which must take
            // the frame from its queue first and check them against its map and agents (this
            // test found that race: they were checked without the frame)
            rogue_candidates(&rogue, &header, &ego, accel, curvature);
            wait_for_answers(&plans, &mut answers, id as usize);
        }
    }
    stop_external_feed(launcher_process, &config);
    let ids: Vec<u64> = answers.iter().map(|a| a.header.frame_id).collect();
    assert_eq!(ids, vec![1, 2, 3], "each frame answered once, in order");
    let (through, off, clean) = (&answers[0], &answers[1], &answers[2]);
    assert_ne!(through.status, plan_status::CANDIDATE, "{through:?}");
    assert_ne!(
        through.reasons & reason::COLLISION_RISK,
        0,
        "reasons {:#x}",
        through.reasons
    );
    assert_ne!(off.status, plan_status::CANDIDATE, "{off:?}");
    assert_ne!(
        off.reasons & reason::OFF_ROAD,
        0,
        "reasons {:#x}",
        off.reasons
    );
    assert_eq!(
        (
            clean.status,
            clean.reasons & (reason::COLLISION_RISK | reason::OFF_ROAD)
        ),
        (plan_status::CANDIDATE, 0),
        "clean candidates are published (reasons {:#x})",
        clean.reasons
    );
}
