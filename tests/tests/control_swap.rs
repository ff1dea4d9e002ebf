//! Hot-swap over the control service, in the running pipeline: while a real scenario is
//! replayed at 20 Hz through the four processes, a client asks the inference stage over its
//! iceoryx2 request-response service to load models, alternating two valid ones, with bad
//! requests mixed in (a truncated file, a file that is not ONNX, a missing path, malformed
//! requests, a load while another is in flight). Every request gets a reply of the expected
//! kind; an accepted load switches the model version of the PlanCandidates exactly after the
//! frame the reply names; a refused one leaves the old version serving; frames the stage did
//! not run the model on carry `INFERENCE_SKIPPED`; no frame is dropped. No timing assertions.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use ipc_link::{
    ControlClient, Ipc, IpcSettings, LoopControl, PendingReply, PlannerConfig, read_run_file,
    run_event_loop,
};
use ipc_types::{
    CONTROL_PATH_CAP, ControlErrorKind, ControlRequest, ControlResponse, ControlStatus,
    PlanCandidates, control_kind, flags, monotonic_ns,
};
use process_tests::{
    LauncherProcess, TestConfig, assert_domain_clean, real_scenario, replayed_steps, two_models,
    unique_prefix,
};

type Client = ControlClient<ControlRequest, ControlResponse>;

/// What a step of the script sends and what its reply must say.
#[derive(Debug, Clone)]
struct Step {
    what: &'static str,
    request: ControlRequest,
    status: ControlStatus,
    error: ControlErrorKind,
    /// Accepted loads: the version that serves afterwards.
    new_version: Option<String>,
    /// Sent together with the next step, before either reply (the next one is then Busy).
    overlap_next: bool,
}

fn load(path: &Path) -> ControlRequest {
    ControlRequest::load_model(path.to_str().expect("utf-8 path")).expect("valid request")
}

fn ok_load(what: &'static str, path: &Path, version: &str) -> Step {
    Step {
        what,
        request: load(path),
        status: ControlStatus::Ok,
        error: ControlErrorKind::None,
        new_version: Some(version.to_string()),
        overlap_next: false,
    }
}

fn bad(
    what: &'static str,
    request: ControlRequest,
    status: ControlStatus,
    error: ControlErrorKind,
) -> Step {
    Step {
        what,
        request,
        status,
        error,
        new_version: None,
        overlap_next: false,
    }
}

/// One observed PlanCandidates header.
#[derive(Debug, Clone)]
struct Seen {
    frame_id: u64,
    version: String,
    flags: u32,
    candidate_count: u32,
}

/// The reply to one step.
#[derive(Debug)]
struct Answer {
    step: usize,
    reply: ControlResponse,
}

/// What the driver saw: every PlanCandidates header, the replies, the steps whose request was
/// still in flight when the stage stopped (only at the end of the replay), the final status.
struct Driven {
    seen: Vec<Seen>,
    answers: Vec<Answer>,
    unanswered: Vec<usize>,
    final_status: Option<ControlResponse>,
}

fn drive(
    settings: &IpcSettings,
    service: &str,
    plans_name: &str,
    script: &[Step],
    stop: &AtomicBool,
) -> Driven {
    let ipc = Ipc::open(settings, "control_driver").expect("driver node");
    let plans = ipc
        .subscriber::<PlanCandidates>(plans_name)
        .expect("observer of PlanCandidates");
    let mut d = Driven {
        seen: Vec::new(),
        answers: Vec::new(),
        unanswered: Vec::new(),
        final_status: None,
    };
    let observe = |p: &PlanCandidates, seen: &mut Vec<Seen>| {
        seen.push(Seen {
            frame_id: p.header.frame_id,
            version: p.header.model_version_str().unwrap_or("?").to_string(),
            flags: p.header.flags,
            candidate_count: p.candidate_count,
        });
    };
    // First only observe, until frames flow: the inference stage's server is up then, and the
    // client is made after it, the way a tool connects to a running stage.
    run_event_loop(
        &[&plans],
        || Some(monotonic_ns() + 50_000_000),
        |_| {
            plans.drain(|p| {
                observe(p, &mut d.seen);
                Ok(())
            })?;
            Ok(if d.seen.len() >= 3 || stop.load(Ordering::Relaxed) {
                LoopControl::Stop
            } else {
                LoopControl::Continue
            })
        },
    )
    .expect("observer loop");
    let client: Client = ipc.control_client(service).expect("control client");
    let mut next = 0usize;
    let mut in_flight: Vec<(usize, PendingReply<ControlRequest, ControlResponse>)> = Vec::new();
    let mut status_pending: Option<PendingReply<ControlRequest, ControlResponse>> = None;
    let give_up_ns = monotonic_ns() + 600_000_000_000;
    // never blocks on the stage: the stage may be waiting for this observer to read
    run_event_loop(
        &[&plans, &client],
        || Some(monotonic_ns() + 50_000_000),
        |_| {
            plans.drain(|p| {
                observe(p, &mut d.seen);
                Ok(())
            })?;
            client.consume_events()?;
            let mut i = 0;
            while i < in_flight.len() {
                if let Some(reply) = in_flight[i].1.try_take()? {
                    d.answers.push(Answer {
                        step: in_flight[i].0,
                        reply,
                    });
                    in_flight.remove(i);
                } else if !in_flight[i].1.server_connected() {
                    // the stage stopped (end of the replay) before this load's verdict
                    d.unanswered.push(in_flight.remove(i).0);
                } else {
                    i += 1;
                }
            }
            if let Some(p) = &status_pending
                && let Some(reply) = p.try_take()?
            {
                d.final_status = Some(reply);
                status_pending = None;
            }
            let stopping = stop.load(Ordering::Relaxed) || monotonic_ns() > give_up_ns;
            if stopping {
                d.unanswered.extend(in_flight.drain(..).map(|(i, _)| i));
                return Ok(LoopControl::Stop);
            }
            // start once frames flow and the server is up, so the swaps fall inside the replay
            if in_flight.is_empty() && d.seen.len() >= 3 && client.server_count() == 1 {
                if next < script.len() {
                    loop {
                        let request = script[next].request;
                        in_flight.push((next, client.send(|r| *r = request)?));
                        next += 1;
                        if !script[next - 1].overlap_next || next >= script.len() {
                            break;
                        }
                    }
                } else if d.final_status.is_none() && status_pending.is_none() {
                    status_pending = Some(client.send(|r| *r = ControlRequest::status())?);
                }
            }
            Ok(LoopControl::Continue)
        },
    )
    .expect("driver loop");
    d
}

#[test]
fn models_swap_over_the_control_service_between_frames_and_bad_requests_are_answered() {
    let ((model_a, version_a), (model_b, version_b)) = two_models();

    let prefix = unique_prefix("ctlswap");
    let config = TestConfig::new(&prefix, 5_000.0, "2x");
    let planner = PlannerConfig::load(&config.path).expect("config loads");
    let bytes_a = std::fs::read(&model_a).expect("model a");
    let truncated: PathBuf = config.dir.join("truncated.onnx");
    std::fs::write(&truncated, &bytes_a[..bytes_a.len() / 2]).expect("truncated model");
    let not_onnx: PathBuf = config.dir.join("not-onnx.onnx");
    std::fs::write(&not_onnx, b"this is not an ONNX model").expect("not-onnx file");
    let missing = config.dir.join("no-such-model.onnx");
    let _ = std::fs::remove_file(&missing);

    let mut not_utf8 = load(&model_b);
    not_utf8.path[1] = 0xff;
    let mut len_out_of_range = load(&model_b);
    len_out_of_range.path_len = u32::MAX;
    let mut too_long = load(&model_b);
    too_long.path_len = CONTROL_PATH_CAP as u32 + 1;
    let mut unknown_kind = ControlRequest::status();
    unknown_kind.kind = 0x7f;
    let mut empty = ControlRequest::status();
    empty.kind = control_kind::LOAD_MODEL;
    let mut busy_first = ok_load("b while busy", &model_b, &version_b);
    busy_first.overlap_next = true;
    let script = vec![
        ok_load("b", &model_b, &version_b),
        bad(
            "truncated",
            load(&truncated),
            ControlStatus::Refused,
            ControlErrorKind::ModelTruncated,
        ),
        ok_load("a", &model_a, &version_a),
        bad(
            "not onnx",
            load(&not_onnx),
            ControlStatus::Refused,
            ControlErrorKind::ModelNotOnnx,
        ),
        bad(
            "missing",
            load(&missing),
            ControlStatus::BadRequest,
            ControlErrorKind::NotFound,
        ),
        bad(
            "not utf-8",
            not_utf8,
            ControlStatus::BadRequest,
            ControlErrorKind::PathNotUtf8,
        ),
        bad(
            "empty path",
            empty,
            ControlStatus::BadRequest,
            ControlErrorKind::EmptyPath,
        ),
        busy_first,
        bad(
            "a while b loads",
            load(&model_a),
            ControlStatus::BadRequest,
            ControlErrorKind::Busy,
        ),
        bad(
            "path_len u32::MAX",
            len_out_of_range,
            ControlStatus::BadRequest,
            ControlErrorKind::PathTooLong,
        ),
        bad(
            "path_len over capacity",
            too_long,
            ControlStatus::BadRequest,
            ControlErrorKind::PathTooLong,
        ),
        bad(
            "unknown kind",
            unknown_kind,
            ControlStatus::BadRequest,
            ControlErrorKind::UnknownKind,
        ),
        ok_load("a again", &model_a, &version_a),
        bad(
            "truncated again",
            load(&truncated),
            ControlStatus::Refused,
            ControlErrorKind::ModelTruncated,
        ),
        ok_load("b again", &model_b, &version_b),
    ];

    let scenario_path = real_scenario("3bffdcff");
    let scenario = scenario::Scenario::load(&scenario_path).expect("scenario");
    let expected = replayed_steps(&scenario, planner.adapter.start_step).len();
    let run_file = config.dir.join("control.jsonl");
    let _ = std::fs::remove_file(&run_file);

    let stop = Arc::new(AtomicBool::new(false));
    // the driver opens its observer before the pipeline starts, so it sees every frame
    let driver = {
        let stop = stop.clone();
        let settings = config.settings.clone();
        let service = planner.services.inference_control.clone();
        let plans_name = planner.services.plan_candidates.clone();
        let script = script.clone();
        std::thread::spawn(move || drive(&settings, &service, &plans_name, &script, &stop))
    };
    // a bounded wait in the harness: the driver's observer is up before the first frame
    std::thread::sleep(Duration::from_millis(500));
    let args = [
        "--scenario".to_string(),
        scenario_path.display().to_string(),
        "--model".to_string(),
        model_a.display().to_string(),
        "--run-file".to_string(),
        run_file.display().to_string(),
    ];
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let launcher = LauncherProcess::start(&config, &argv);
    let (status, output) = launcher.wait(Duration::from_secs(600));
    stop.store(true, Ordering::Relaxed);
    let Driven {
        seen,
        answers,
        unanswered,
        final_status,
    } = driver.join().expect("driver thread");
    assert!(status.success(), "the run failed:\n{output}");

    // no frame dropped, in order
    let run = read_run_file(&run_file).expect("run file");
    let answered: Vec<_> = run.iter().filter(|r| !r.late).collect();
    assert_eq!(answered.len(), expected, "no frame dropped");
    for pair in answered.windows(2) {
        assert_eq!(pair[1].frame_id, pair[0].frame_id + 1, "in order");
    }
    assert_eq!(
        seen.len(),
        expected,
        "the observer saw every PlanCandidates"
    );

    // every request sent got the reply its step expects
    let mut swaps: Vec<(u64, String)> = Vec::new();
    let mut serving = version_a.clone();
    let mut answers = answers;
    // replies arrive in the order the stage answers them (a Busy one before the load it waited on)
    answers.sort_by_key(|a| a.step);
    for a in &answers {
        let step = &script[a.step];
        let r = &a.reply;
        ipc_types::validate_control_response(r).expect("well-formed reply");
        assert_eq!(
            (r.status_kind(), r.error_kind()),
            (Some(step.status), Some(step.error)),
            "step {} ({}): {}",
            a.step,
            step.what,
            r.message_str()
        );
        assert_eq!(r.kind, step.request.kind, "{}: kind echoed", step.what);
        if let Some(v) = &step.new_version {
            assert_eq!(r.model_version_str(), Some(v.as_str()), "{}", step.what);
            swaps.push((r.last_frame_id, v.clone()));
            serving = v.clone();
        } else if step.status == ControlStatus::Refused {
            // the stage's status in the reply: the old model keeps serving
            assert_eq!(
                r.model_version_str(),
                Some(serving.as_str()),
                "{}",
                step.what
            );
        }
    }
    let sent = answers.len();
    // only a load still being validated when the replay ended may be without a reply
    assert!(unanswered.len() <= 2, "unanswered steps {unanswered:?}");
    if let (Some(first_unanswered), Some(last)) = (unanswered.iter().min(), answers.last()) {
        assert!(
            *first_unanswered > last.step || script[last.step].error == ControlErrorKind::Busy,
            "a request in the middle of the script got no reply: {unanswered:?}"
        );
    }
    assert!(
        swaps.len() >= 2,
        "at least one swap each way fit into the replay ({sent} of {} steps answered)",
        script.len()
    );
    for w in swaps.windows(2) {
        assert!(w[1].0 >= w[0].0, "swaps in frame order: {swaps:?}");
    }

    // the version of every PlanCandidates is the one the replies say served at that frame
    for pair in seen.windows(2) {
        assert_eq!(pair[1].frame_id, pair[0].frame_id + 1, "observed in order");
    }
    let mut skipped = 0;
    for s in &seen {
        let skip = s.flags & flags::INFERENCE_SKIPPED != 0;
        if skip {
            skipped += 1;
            assert_eq!(
                s.candidate_count, 0,
                "frame {}: skipped with candidates",
                s.frame_id
            );
            assert_eq!(
                s.version, "",
                "frame {}: skipped, yet a model version",
                s.frame_id
            );
            continue;
        }
        let expected_version = swaps
            .iter()
            .rev()
            .find(|(after, _)| s.frame_id > *after)
            .map_or(version_a.as_str(), |(_, v)| v.as_str());
        assert_eq!(
            s.version, expected_version,
            "frame {}: answered by another model than the replies say (swaps after frames {swaps:?})",
            s.frame_id
        );
    }
    // a skipped frame reaches the safety stage as its own reason
    for r in &answered {
        if r.flags & flags::INFERENCE_SKIPPED != 0 {
            assert!(
                r.reasons.iter().any(|x| x == "inference_skipped"),
                "frame {}: skipped without the reason: {:?}",
                r.frame_id,
                r.reasons
            );
            assert_eq!(r.candidate_index, -1);
        }
    }

    // the counters the stage reports agree with the replies
    let refused = answers
        .iter()
        .filter(|a| a.reply.status_kind() == Some(ControlStatus::Refused))
        .count() as u64;
    let bad_requests = answers
        .iter()
        .filter(|a| a.reply.status_kind() == Some(ControlStatus::BadRequest))
        .count() as u64;
    // the driver asks for a last status once the replay is over: its counters must be there
    let st = final_status
        .as_ref()
        .expect("the control service answered the final status request");
    assert_eq!(st.status_kind(), Some(ControlStatus::Ok));
    assert_eq!(
        (st.swaps, st.refusals, st.bad_requests),
        (swaps.len() as u64, refused, bad_requests),
        "status counters"
    );
    assert_eq!(st.model_version_str(), Some(serving.as_str()));
    assert!(
        output.matches("control request refused").count() as u64 >= bad_requests,
        "bad requests are logged:\n{output}"
    );
    println!(
        "control swap: {} frames ({skipped} skipped), {sent}/{} requests answered, {} swaps \
         (after frames {:?}), {refused} refused, {bad_requests} bad requests, final status {}",
        seen.len(),
        script.len(),
        swaps.len(),
        swaps.iter().map(|s| s.0).collect::<Vec<_>>(),
        final_status
            .as_ref()
            .map_or("not asked".into(), inference::describe_reply)
    );
    assert_domain_clean(&config.settings);
}
