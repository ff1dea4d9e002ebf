//! Hot-swap with the real ONNX Runtime: validated models swap in between frames, bad files are
//! refused and the old model keeps serving.

mod common;

use common::{config, fixture};
use inference::{HotSwapConfig, LoadError, ModelSlot, SwapEvent, golden_features};
use ipc_types::prelude::*;
use std::path::Path;
use std::time::{Duration, Instant};

/// A generous guard against a hang, not a timing assertion.
const GIVE_UP: Duration = Duration::from_secs(120);

fn frame_version(slot: &mut ModelSlot, n: u64) -> String {
    let mut f = golden_features();
    f.header.frame_id = n;
    let mut out = PlanCandidates::boxed_zeroed();
    slot.infer(&f, &mut out).expect("frame runs");
    assert_eq!(out.header.frame_id, n);
    out.header.model_version_str().unwrap_or("").to_string()
}

fn on_request_only() -> HotSwapConfig {
    HotSwapConfig {
        poll_interval_ms: None,
    }
}

#[test]
fn a_requested_model_swaps_in_at_the_next_frame_only() {
    let mut slot =
        ModelSlot::start(config(&fixture("valid-a.onnx")), on_request_only()).expect("start");
    assert_eq!(frame_version(&mut slot, 1), "test-a");
    let verdict = slot
        .requester()
        .request(Some(fixture("valid-b.onnx")))
        .expect("loader runs")
        .recv_timeout(GIVE_UP)
        .expect("verdict");
    assert_eq!(verdict, Ok("test-b".to_string()));
    // validated, but no frame has started yet: the old model still serves
    assert_eq!(slot.model().version(), "test-a");
    assert_eq!(frame_version(&mut slot, 2), "test-a");
    assert!(slot.begin_frame(), "a validated model was waiting");
    assert_eq!(frame_version(&mut slot, 3), "test-b");
    assert_eq!(slot.swap_count(), 1);
    let events: Vec<SwapEvent> = slot.drain_events().collect();
    assert_eq!(
        events,
        vec![SwapEvent::Swapped {
            old_version: "test-a".into(),
            new_version: "test-b".into(),
            path: fixture("valid-b.onnx"),
            request: None,
        }]
    );
    // nothing waiting: the next frame start changes nothing
    assert!(!slot.begin_frame());
}

#[test]
fn bad_files_are_refused_and_the_old_model_keeps_serving() {
    let mut slot =
        ModelSlot::start(config(&fixture("valid-a.onnx")), on_request_only()).expect("start");
    let requester = slot.requester();
    type Expect = fn(&LoadError) -> bool;
    let cases: [(&str, Expect); 5] = [
        ("wrong-hash.onnx", |e| {
            matches!(e, LoadError::ContractHash { .. })
        }),
        ("truncated.onnx", |e| {
            matches!(e, LoadError::Truncated { .. })
        }),
        ("not-onnx.onnx", |e| matches!(e, LoadError::NotOnnx { .. })),
        ("nan.onnx", |e| {
            matches!(e, LoadError::NonFiniteOutput { .. })
        }),
        ("wrong-io.onnx", |e| matches!(e, LoadError::WrongIo { .. })),
    ];
    for (n, (name, expected)) in cases.iter().enumerate() {
        let verdict = requester
            .request(Some(fixture(name)))
            .expect("loader runs")
            .recv_timeout(GIVE_UP)
            .expect("verdict");
        let Err(error) = verdict else {
            panic!("{name} was accepted");
        };
        assert!(expected(&error), "{name}: wrong error {error}");
        assert!(!slot.begin_frame(), "{name} swapped in");
        assert_eq!(frame_version(&mut slot, n as u64), "test-a", "{name}");
        let events: Vec<SwapEvent> = slot.drain_events().collect();
        assert!(
            matches!(&events[..], [SwapEvent::Refused { error: e, .. }] if *e == error),
            "{name}: {events:?}"
        );
    }
    assert_eq!(slot.swap_count(), 0);
}

fn install(src: &Path, dst: &Path) {
    // the way a deployment must deliver a model: write beside, then rename atomically
    let tmp = dst.with_extension("onnx.partial");
    std::fs::copy(src, &tmp).expect("copy model");
    std::fs::rename(&tmp, dst).expect("rename model");
}

/// Runs frames until `done` says so; checks that every frame's version is the one serving at
/// its start (a swap never lands inside a frame) and returns the versions seen.
fn frames_until(
    slot: &mut ModelSlot,
    first_id: u64,
    mut done: impl FnMut(&mut ModelSlot) -> bool,
) -> Vec<String> {
    let start = Instant::now();
    let mut seen = Vec::new();
    let mut id = first_id;
    while !done(slot) {
        assert!(start.elapsed() < GIVE_UP, "no swap after {GIVE_UP:?}");
        slot.begin_frame();
        let serving = slot.model().version().to_string();
        let v = frame_version(slot, id);
        assert_eq!(
            v, serving,
            "frame {id} was answered by another model than the one serving"
        );
        seen.push(v);
        id += 1;
        std::thread::sleep(Duration::from_millis(10));
    }
    seen
}

#[test]
fn an_atomically_renamed_file_is_picked_up_by_polling() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("hot-swap-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("model.onnx");
    install(&fixture("valid-a.onnx"), &path);
    let mut slot = ModelSlot::start(
        config(&path),
        HotSwapConfig {
            poll_interval_ms: Some(20),
        },
    )
    .expect("start");
    assert_eq!(slot.model().version(), "test-a");

    install(&fixture("valid-b.onnx"), &path);
    let seen = frames_until(&mut slot, 0, |s| s.model().version() == "test-b");
    // the versions switch once, from a to b, never back
    let switches = seen.windows(2).filter(|w| w[0] != w[1]).count();
    assert!(switches <= 1, "{seen:?}");
    assert!(seen.iter().all(|v| v == "test-a" || v == "test-b"));
    assert_eq!(frame_version(&mut slot, 10_000), "test-b");

    // a truncated file renamed over the path: refused, b keeps serving
    install(&fixture("truncated.onnx"), &path);
    let mut refused = None;
    frames_until(&mut slot, 20_000, |s| {
        for e in s.drain_events() {
            if let SwapEvent::Refused { error, .. } = e {
                refused = Some(error);
            }
        }
        refused.is_some()
    });
    assert!(
        matches!(refused, Some(LoadError::Truncated { .. })),
        "{refused:?}"
    );
    assert_eq!(frame_version(&mut slot, 30_000), "test-b");
    drop(slot);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The swap mechanics at the scale, on small real ONNX models (constant outputs, full
/// validation) so the 60 loads take seconds; the tests above use the real network.
#[test]
fn fifty_swaps_with_bad_files_slipped_in_during_a_20_hz_replay() {
    let mut slot =
        ModelSlot::start(config(&fixture("small-a.onnx")), on_request_only()).expect("start");
    let requester = slot.requester();
    // the control side: 50 valid swaps alternating b / a, a bad file after every fifth
    let control = std::thread::spawn(move || {
        let bad = [
            "wrong-hash.onnx",
            "truncated.onnx",
            "not-onnx.onnx",
            "nan.onnx",
            "wrong-io.onnx",
        ];
        let (mut accepted, mut refused) = (0, 0);
        for i in 0..50 {
            let name = if i % 2 == 0 {
                "small-b.onnx"
            } else {
                "small-a.onnx"
            };
            let verdict = requester
                .request(Some(fixture(name)))
                .expect("loader runs")
                .recv_timeout(GIVE_UP)
                .expect("verdict");
            assert!(verdict.is_ok(), "{name}: {verdict:?}");
            accepted += 1;
            if i % 5 == 4 {
                let name = bad[(i / 5) % bad.len()];
                let verdict = requester
                    .request(Some(fixture(name)))
                    .expect("loader runs")
                    .recv_timeout(GIVE_UP)
                    .expect("verdict");
                assert!(verdict.is_err(), "{name} was accepted");
                refused += 1;
            }
            // let a few frames run on each model
            std::thread::sleep(Duration::from_millis(120));
        }
        (accepted, refused)
    });

    let start = Instant::now();
    let mut versions = Vec::new();
    let mut id = 0u64;
    while !control.is_finished() || slot.begin_frame() {
        assert!(start.elapsed() < 5 * GIVE_UP, "replay did not finish");
        slot.begin_frame();
        let serving = slot.model().version().to_string();
        let v = frame_version(&mut slot, id);
        assert_eq!(
            v, serving,
            "frame {id} answered by another model than the one serving"
        );
        versions.push(v);
        id += 1;
        std::thread::sleep(Duration::from_millis(50)); // 20 Hz
    }
    let (accepted, refused) = control.join().expect("control thread");
    slot.begin_frame();
    assert_eq!((accepted, refused), (50, 10));
    assert_eq!(
        slot.swap_count(),
        50,
        "every validated model swapped in exactly once"
    );
    let events: Vec<SwapEvent> = slot.drain_events().collect();
    let refusals = events
        .iter()
        .filter(|e| matches!(e, SwapEvent::Refused { .. }))
        .count();
    assert_eq!(refusals, 10);
    // the last request was small-a (i = 49)
    assert_eq!(slot.model().version(), "small-a");
    assert!(versions.iter().all(|v| v == "small-a" || v == "small-b"));
    let switches = versions.windows(2).filter(|w| w[0] != w[1]).count();
    println!(
        "{} frames answered, {} version switches seen between frames, {} swaps, {} refusals",
        versions.len(),
        switches,
        slot.swap_count(),
        refusals
    );
    assert!(switches <= 50);
}
