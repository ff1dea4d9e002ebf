//! The control logic with the real ONNX Runtime, without iceoryx2: requests become replies or
//! loads, a load's verdict comes back through the slot's swap events with the frame it swapped
//! after, bad requests are answered and counted, a skipped frame is flagged.

mod common;

use common::{config, fixture};
use inference::{
    Control, ControlError, ControlOutcome, ControlReply, FrameMark, HotSwapConfig, ModelSlot,
    mark_skipped,
};
use ipc_types::prelude::*;
use std::time::{Duration, Instant};

const GIVE_UP: Duration = Duration::from_secs(120);

fn slot() -> ModelSlot {
    ModelSlot::start(
        config(&fixture("small-a.onnx")),
        HotSwapConfig {
            poll_interval_ms: None,
        },
    )
    .expect("start")
}

fn load(path: &str) -> ControlRequest {
    ControlRequest::load_model(path).expect("a valid request")
}

/// Frame starts until the pending load's reply comes (what the stage does between frames).
fn until_reply(control: &mut Control, slot: &mut ModelSlot, mark: FrameMark) -> ControlReply {
    let start = Instant::now();
    loop {
        assert!(start.elapsed() < GIVE_UP, "no verdict after {GIVE_UP:?}");
        slot.begin_frame();
        let events: Vec<_> = slot.drain_events().collect();
        for e in &events {
            if let Some(reply) = control.on_event(e, mark) {
                return reply;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn written(
    control: &Control,
    reply: &ControlReply,
    slot: &ModelSlot,
    mark: FrameMark,
) -> ControlResponse {
    let mut out = ControlResponse::boxed_zeroed();
    control.write(reply, slot, mark, &mut out);
    validate_control_response(&out).expect("a well-formed reply");
    *out
}

#[test]
fn status_is_answered_at_once_with_the_serving_model_and_counters() {
    let mut slot = slot();
    let mut control = Control::new();
    let reply = control
        .on_request(&ControlRequest::status(), &mut slot)
        .expect("answered at once");
    assert_eq!(reply.result, Ok(ControlOutcome::Status));
    let mark = FrameMark {
        last_frame_id: 7,
        frames: 5,
    };
    let out = written(&control, &reply, &slot, mark);
    assert_eq!(out.status_kind(), Some(ControlStatus::Ok));
    assert_eq!(out.model_version_str(), Some("small-a"));
    assert_eq!(out.provider_flags, flags::PROVIDER_CPU);
    assert_eq!(
        (out.last_frame_id, out.frames, out.swaps, out.refusals),
        (7, 5, 0, 0)
    );
    assert!(!control.load_in_flight());
}

#[test]
fn bad_requests_get_an_error_reply_and_are_counted() {
    let mut slot = slot();
    let mut control = Control::new();
    let missing = fixture("no-such-model.onnx");
    let mut not_utf8 = load("/x");
    not_utf8.path[1] = 0xff;
    let mut too_long = load("/x");
    too_long.path_len = CONTROL_PATH_CAP as u32 + 7;
    let mut unknown = ControlRequest::status();
    unknown.kind = 9;
    let mut empty = load("/x");
    empty.path = [0; CONTROL_PATH_CAP];
    empty.path_len = 0;
    let cases = [
        (empty, ControlErrorKind::EmptyPath),
        (not_utf8, ControlErrorKind::PathNotUtf8),
        (too_long, ControlErrorKind::PathTooLong),
        (unknown, ControlErrorKind::UnknownKind),
        (
            load(missing.to_str().expect("utf-8")),
            ControlErrorKind::NotFound,
        ),
    ];
    for (n, (request, kind)) in cases.iter().enumerate() {
        let reply = control
            .on_request(request, &mut slot)
            .expect("a bad request is answered at once");
        let Err(e) = &reply.result else {
            panic!("case {n} accepted");
        };
        assert_eq!(e.kind(), *kind, "case {n}: {e}");
        let out = written(&control, &reply, &slot, FrameMark::default());
        assert_eq!(out.status_kind(), Some(ControlStatus::BadRequest));
        assert_eq!(out.error_kind(), Some(*kind));
        assert_eq!(out.bad_requests, n as u64 + 1);
        assert_eq!(out.kind, request.kind, "the kind is echoed");
        assert!(!out.message_str().is_empty());
        assert!(!control.load_in_flight(), "nothing was loaded");
    }
    assert_eq!(slot.model().version(), "small-a");
}

#[test]
fn a_load_is_answered_with_the_frame_it_swapped_after_and_a_second_one_meanwhile_is_busy() {
    let mut slot = slot();
    let mut control = Control::new();
    let b = fixture("small-b.onnx");
    let b_text = b.to_str().expect("utf-8");
    assert!(
        control.on_request(&load(b_text), &mut slot).is_none(),
        "a load starts"
    );
    assert!(control.load_in_flight());
    let busy = control
        .on_request(&load(b_text), &mut slot)
        .expect("answered at once");
    assert!(
        matches!(busy.result, Err(ControlError::Busy { .. })),
        "{busy:?}"
    );
    let mark = FrameMark {
        last_frame_id: 41,
        frames: 41,
    };
    let reply = until_reply(&mut control, &mut slot, mark);
    assert_eq!(
        reply.result,
        Ok(ControlOutcome::Swapped {
            old_version: "small-a".into(),
            new_version: "small-b".into(),
            path: b.clone(),
            last_old_frame_id: 41,
        })
    );
    assert_eq!(slot.model().version(), "small-b");
    let out = written(&control, &reply, &slot, mark);
    assert_eq!(out.status_kind(), Some(ControlStatus::Ok));
    assert_eq!(out.model_version_str(), Some("small-b"));
    assert_eq!((out.last_frame_id, out.swaps, out.bad_requests), (41, 1, 1));
    assert!(!control.load_in_flight());
}

#[test]
fn a_refused_file_is_answered_with_the_same_kind_as_a_rename_and_the_old_model_serves() {
    let mut slot = slot();
    let mut control = Control::new();
    for (name, kind) in [
        ("truncated.onnx", ControlErrorKind::ModelTruncated),
        ("not-onnx.onnx", ControlErrorKind::ModelNotOnnx),
        ("wrong-hash.onnx", ControlErrorKind::ModelContractHash),
        ("wrong-io.onnx", ControlErrorKind::ModelWrongIo),
        ("nan.onnx", ControlErrorKind::ModelNonFiniteOutput),
    ] {
        let path = fixture(name);
        assert!(
            control
                .on_request(&load(path.to_str().expect("utf-8")), &mut slot)
                .is_none()
        );
        let reply = until_reply(&mut control, &mut slot, FrameMark::default());
        let Err(ControlError::Refused(e)) = &reply.result else {
            panic!("{name}: {reply:?}");
        };
        assert_eq!(e.kind(), kind, "{name}: {e}");
        let out = written(&control, &reply, &slot, FrameMark::default());
        assert_eq!(out.status_kind(), Some(ControlStatus::Refused));
        assert_eq!(out.error_kind(), Some(kind));
        assert_eq!(
            out.model_version_str(),
            Some("small-a"),
            "{name}: the old model serves"
        );
    }
    assert_eq!((slot.swap_count(), slot.refusal_count()), (0, 5));
    assert_eq!(
        control.bad_requests(),
        0,
        "a refused model is not a bad request"
    );
}

#[test]
fn a_skipped_frame_is_flagged_and_has_no_candidates() {
    let mut features = inference::golden_features();
    features.header.frame_id = 12;
    features.header.flags = flags::TRUNCATED;
    let mut out = PlanCandidates::boxed_zeroed();
    mark_skipped(&mut out, &features.header);
    assert_eq!(out.header.frame_id, 12);
    assert_eq!(
        out.header.flags,
        flags::TRUNCATED | flags::INFERENCE_SKIPPED
    );
    assert_eq!(out.candidate_count, 0);
    assert_eq!(validate_plan_candidates(&out, None), Ok(()));
    // the contract refuses a skipped set that has candidates
    out.candidate_count = 1;
    assert!(matches!(
        validate_plan_candidates(&out, None),
        Err(ValidationError::FlagConflict { .. })
    ));
}
