//! The safety stage allocates nothing per frame after warm-up: a counting global allocator
//! (this test binary only) counts the allocations this thread makes inside
//! `ScoringPostProcessor::process` and inside `Supervisor::on_candidates` with "scoring" and with
//! the default "basic" (the stage's per-frame call, checks, validation and fallbacks included)
//! over 100 frames of a real scenario, after one warm-up frame. The frames and candidates are built between the counted calls (see
//! `common`), with counting off.

mod common;

use common::{RealFrames, load, real_scenarios};
use ipc_types::prelude::*;
use safety::{
    KinematicLimits, PostProcessor, SafetyConfig, ScoringConfig, ScoringPostProcessor, Supervisor,
};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
    static BYTES: Cell<u64> = const { Cell::new(0) };
}

fn record(size: usize) {
    if COUNTING.with(Cell::get) {
        COUNT.with(|c| c.set(c.get() + 1));
        BYTES.with(|c| c.set(c.get() + size as u64));
    }
}

// SAFETY: forwards to the system allocator; the bookkeeping touches only const thread-locals.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        record(layout.size());
        // SAFETY: same contract as the caller's
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        record(layout.size());
        // SAFETY: same contract as the caller's
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        record(new_size);
        // SAFETY: same contract as the caller's
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Runs `f` with this thread's allocations counted: (allocations, bytes).
fn counted<R>(f: impl FnOnce() -> R) -> (R, u64, u64) {
    COUNT.with(|c| c.set(0));
    BYTES.with(|c| c.set(0));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, COUNT.with(Cell::get), BYTES.with(Cell::get))
}

const FRAMES: usize = 100;

/// The scenario with the most steps (the frames are its steps, one warm-up then FRAMES).
fn longest_real_scenario() -> scenario::Scenario {
    real_scenarios()
        .iter()
        .map(|p| load(p))
        .max_by_key(|s| s.num_steps)
        .expect("real scenarios in ../shared/data/real")
}

#[test]
fn the_counter_sees_an_allocation() {
    // `black_box`: an optimised build may otherwise drop an allocation nobody reads
    let (v, n, bytes) = counted(|| std::hint::black_box(Vec::<u8>::with_capacity(16)));
    assert_eq!((n, bytes), (1, 16));
    drop(v);
}

#[test]
fn scoring_allocates_nothing_per_frame_after_warm_up() {
    scoring_allocates_nothing(ScoringConfig::default());
}

/// On two threads: the calling thread's allocations are counted (the hand-over to the helper
/// and the merge of its results); the helper works in buffers sized at start-up, as the caller
/// does.
#[test]
fn scoring_on_two_threads_allocates_nothing_per_frame_after_warm_up() {
    scoring_allocates_nothing(ScoringConfig {
        threads: 2,
        ..ScoringConfig::default()
    });
}

/// With the tracker compensation (one more rollout of the published plan per frame).
#[test]
fn scoring_with_the_tracker_compensation_allocates_nothing_per_frame_after_warm_up() {
    scoring_allocates_nothing(ScoringConfig {
        compensation_rounds: 1,
        ..ScoringConfig::default()
    });
}

fn scoring_allocates_nothing(config: ScoringConfig) {
    let scn = longest_real_scenario();
    let mut frames = RealFrames::new(&scn);
    let steps = frames.steps();
    assert!(steps.len() > FRAMES, "{} steps", steps.len());
    let mut post = ScoringPostProcessor::new(KinematicLimits::default(), config);
    let mut out = SafeTrajectory::boxed_zeroed();
    let (mut total, mut bytes, mut chosen, mut frames_done) = (0, 0, 0, 0);
    let mut per_frame = Vec::with_capacity(FRAMES + 1);
    for t in steps.take(FRAMES + 1) {
        assert!(frames.build(t), "no ego at step {t}");
        validate_plan_candidates(&frames.candidates, None).expect("valid candidates");
        let (r, n, b) = counted(|| post.process(&frames.candidates, Some(&frames.frame), &mut out));
        per_frame.push(n);
        if frames_done > 0 {
            // the first frame is the warm-up
            total += n;
            bytes += b;
            chosen += usize::from(r.is_ok_and(|c| c.status == plan_status::CANDIDATE));
        }
        frames_done += 1;
    }
    println!(
        "scoring on {} thread(s): {total} allocations ({bytes} bytes) in {FRAMES} frames after \
         warm-up; warm-up frame {}; {chosen} frames chose a candidate",
        config.threads, per_frame[0]
    );
    // the frames exercised the whole path: candidates were simulated and chosen
    assert!(
        chosen > FRAMES / 2,
        "only {chosen} of {FRAMES} frames chose a candidate"
    );
    assert_eq!(total, 0, "allocations per frame: {per_frame:?}");
}

#[test]
fn the_supervisor_with_scoring_allocates_nothing_per_frame_after_warm_up() {
    supervisor_allocates_nothing_per_frame_after_warm_up("scoring");
}

#[test]
fn the_supervisor_with_the_default_checks_allocates_nothing_per_frame_after_warm_up() {
    // "basic": kinematic limits, collisions with predictions / tracks / statics, the lanes
    assert_eq!(SafetyConfig::default().post_processor, "basic");
    supervisor_allocates_nothing_per_frame_after_warm_up("basic");
}

fn supervisor_allocates_nothing_per_frame_after_warm_up(post_processor: &str) {
    let scn = longest_real_scenario();
    let mut frames = RealFrames::new(&scn);
    let config = SafetyConfig {
        post_processor: post_processor.into(),
        ..Default::default()
    };
    let mut supervisor = Supervisor::new(config).expect("scoring exists");
    let mut out = SafeTrajectory::boxed_zeroed();
    let mut per_frame = Vec::with_capacity(FRAMES + 1);
    let mut statuses = [0usize; 8];
    for t in frames.steps().take(FRAMES + 1) {
        assert!(frames.build(t), "no ego at step {t}");
        // every fourth frame is answered by the deadline path instead (a fallback), so the
        // fallbacks are counted too
        let (o, n, _) = if t % 4 == 3 {
            let header = frames.frame.header;
            counted(|| supervisor.on_deadline(&header, Some(&frames.frame), 0, &mut out))
        } else {
            counted(|| {
                supervisor.on_candidates(&frames.candidates, Some(&frames.frame), 0, &mut out)
            })
        };
        per_frame.push(n);
        statuses[usize::from(o.status).min(7)] += 1;
    }
    println!(
        "supervisor ({post_processor}): allocations per frame {per_frame:?}; statuses {statuses:?}"
    );
    assert!(statuses[usize::from(plan_status::CANDIDATE)] > FRAMES / 2);
    assert_eq!(
        per_frame[1..].iter().sum::<u64>(),
        0,
        "allocations per frame after warm-up: {per_frame:?}"
    );
}
