//! What the live feed allocates per input and per frame once it is built: nothing, measured
//! with a counting global allocator over every step of every real scenario played as inputs
//! (histories, track churn, frames). Its own test binary, so no other test allocates meanwhile.

use ipc_types::prelude::*;
use perception_adapter::{
    CycleOutcome, FrameBuilderConfig, LiveConfig, LiveFeed, LiveMap, LiveTrigger, ReplayInputs,
};
use scenario::Scenario;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; only counts on the side.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

#[test]
fn the_live_feed_allocates_nothing_per_input_or_frame() {
    // the counter counts
    COUNTING.store(true, Ordering::Relaxed);
    drop(std::hint::black_box(vec![1u8; 10]));
    COUNTING.store(false, Ordering::Relaxed);
    assert_eq!(ALLOCS.load(Ordering::Relaxed), 1);
    for path in test_support::real_scenarios() {
        let s = Scenario::load(&path).expect("loads");
        let config = FrameBuilderConfig::default();
        let mut inputs = ReplayInputs::new(&s, config).expect("valid");
        let map = LiveMap::from_scenario(s.clone(), config).expect("valid");
        let mut feed = LiveFeed::new(
            map,
            LiveConfig {
                trigger: LiveTrigger::EgoStatus,
                ..LiveConfig::default()
            },
        );
        let mut frame = PerceptionFrame::boxed_zeroed();
        let mut ego = EgoStatus::default();
        let mut objects = ObjectList::boxed_zeroed();
        let mut frames = 0;
        ALLOCS.store(0, Ordering::Relaxed);
        for t in 0..s.num_steps {
            inputs.fill(t, &mut ego, &mut objects).expect("inputs");
            COUNTING.store(true, Ordering::Relaxed);
            let accepted =
                feed.on_object_list(&objects).is_ok() && feed.on_ego_status(&ego).is_ok();
            let outcome = feed.cycle(&mut frame);
            COUNTING.store(false, Ordering::Relaxed);
            assert!(accepted);
            if let Ok(CycleOutcome::Frame { .. }) = outcome {
                frames += 1;
            }
        }
        assert!(frames > 0);
        assert_eq!(
            ALLOCS.load(Ordering::Relaxed),
            0,
            "{}: allocations in {} steps ({frames} frames)",
            path.display(),
            s.num_steps
        );
    }
}
