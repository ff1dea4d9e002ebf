//! What a frame allocates after warm-up, measured rather than assumed.
//!
//! Two counters: a counting global allocator for the Rust side, and glibc's malloc tracer
//! (`mtrace`, from `libc_malloc_debug.so` preloaded into a child run of this test) for
//! everything, ONNX Runtime's C++ included. The claims checked: the inputs are not copied and
//! the outputs are not allocated per frame (no allocation anywhere near a tensor's size: the
//! smallest input array, `map_mask`, is 96 bytes, but the tensors a copy would show are the big
//! ones, `agents` 42 KiB, `map_points` 61 KiB, `predictions` 61 KiB), and the count per frame is
//! the same every frame (nothing accumulates).

mod common;

use inference::{Model, golden_features};
use ipc_types::prelude::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static RUST_ALLOCS: AtomicU64 = AtomicU64::new(0);
static RUST_BYTES: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; only counts on the side.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            RUST_ALLOCS.fetch_add(1, Ordering::Relaxed);
            RUST_BYTES.fetch_add(layout.size() as u64, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

unsafe extern "C" {
    fn mtrace();
    fn muntrace();
    fn malloc(size: usize) -> *mut core::ffi::c_void;
    fn free(ptr: *mut core::ffi::c_void);
}

/// A malloc of this size marks a frame boundary in the trace.
const MARKER_BYTES: u64 = 12_345;

const MALLOC_DEBUG: &str = "/lib/x86_64-linux-gnu/libc_malloc_debug.so.0";
const FRAMES: u64 = 50;
const TEST: &str = "allocations_per_frame_after_warm_up";

/// One traced allocation of the marker size. The pointer goes through `black_box`, or an
/// optimised build drops the malloc/free pair and the trace has no frame boundaries.
fn marker() {
    // SAFETY: a plain malloc/free pair; the pointer is not used in between.
    unsafe { free(std::hint::black_box(malloc(MARKER_BYTES as usize))) };
}

#[test]
fn allocations_per_frame_after_warm_up() {
    let Some(trace) = std::env::var_os("EMOE_ALLOC_TRACE") else {
        // parent: re-run this test alone with glibc's tracer preloaded
        assert!(
            std::path::Path::new(MALLOC_DEBUG).is_file(),
            "{MALLOC_DEBUG} is missing: glibc's malloc tracer is needed to count C++ allocations"
        );
        common::ort_dylib();
        let _ = common::fixtures();
        let trace = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
            .join(format!("malloc-trace-{}", std::process::id()));
        let out = std::process::Command::new(std::env::current_exe().expect("exe"))
            .args(["--exact", TEST, "--nocapture", "--test-threads=1"])
            .env("EMOE_ALLOC_TRACE", &trace)
            .env("MALLOC_TRACE", &trace)
            .env("LD_PRELOAD", MALLOC_DEBUG)
            .output()
            .expect("child run");
        print!("{}", String::from_utf8_lossy(&out.stdout));
        eprint!("{}", String::from_utf8_lossy(&out.stderr));
        let _ = std::fs::remove_file(&trace);
        assert!(out.status.success(), "child run failed");
        return;
    };

    let mut model = Model::load(&common::config(&common::fixture("valid-a.onnx"))).expect("load");
    let features = golden_features();
    let mut out = PlanCandidates::boxed_zeroed();
    for _ in 0..5 {
        model.infer(&features, &mut out).expect("warm-up frame");
    }

    // Rust side, frame by frame
    let mut per_frame = Vec::with_capacity(FRAMES as usize);
    for _ in 0..FRAMES {
        RUST_ALLOCS.store(0, Ordering::Relaxed);
        COUNTING.store(true, Ordering::Relaxed);
        let r = model.infer(&features, &mut out);
        COUNTING.store(false, Ordering::Relaxed);
        r.expect("frame");
        per_frame.push(RUST_ALLOCS.load(Ordering::Relaxed));
    }
    let rust_bytes = RUST_BYTES.load(Ordering::Relaxed);

    // everything, through glibc's tracer, frames separated by marker allocations
    // SAFETY: mtrace/muntrace switch glibc's tracing on and off; the marker is freed at once.
    unsafe { mtrace() };
    for _ in 0..FRAMES {
        marker();
        model.infer(&features, &mut out).expect("frame");
    }
    marker();
    // SAFETY: as above.
    unsafe { muntrace() };
    let log = std::fs::read_to_string(&trace).expect("malloc trace written");
    let mut frames: Vec<Vec<u64>> = Vec::new();
    for l in log.lines() {
        // "@ caller + address size"; stdio's own buffers (the tracer's file) are not ours
        let Some((caller, rest)) = l.split_once(" + ") else {
            continue;
        };
        if caller.contains("_IO_file_doallocate") {
            continue;
        }
        let Some(size) = rest
            .split_whitespace()
            .nth(1)
            .and_then(|s| u64::from_str_radix(s.trim_start_matches("0x"), 16).ok())
        else {
            continue;
        };
        if size == MARKER_BYTES {
            frames.push(Vec::new());
        } else if let Some(f) = frames.last_mut() {
            f.push(size);
        }
    }
    frames.pop(); // after the closing marker
    assert_eq!(
        frames.len() as u64,
        FRAMES,
        "frame markers missing from the trace"
    );
    let counts: Vec<usize> = frames.iter().map(Vec::len).collect();
    let bytes: Vec<u64> = frames.iter().map(|f| f.iter().sum()).collect();
    let largest = frames.iter().flatten().copied().max().unwrap_or(0);

    println!(
        "per frame after warm-up, Rust allocations: {} (min {} max {} over {FRAMES} frames), {} bytes",
        per_frame[0],
        per_frame.iter().min().unwrap_or(&0),
        per_frame.iter().max().unwrap_or(&0),
        rust_bytes / FRAMES
    );
    println!(
        "per frame after warm-up, all allocations (glibc mtrace, ONNX Runtime included): \
         {} calls (min {} max {}), {} bytes (min {} max {}), largest single allocation {largest} bytes",
        counts[0],
        counts.iter().min().unwrap_or(&0),
        counts.iter().max().unwrap_or(&0),
        bytes[0],
        bytes.iter().min().unwrap_or(&0),
        bytes.iter().max().unwrap_or(&0),
    );
    let (min, max) = (
        per_frame.iter().min().copied().unwrap_or(0),
        per_frame.iter().max().copied().unwrap_or(0),
    );
    assert_eq!(
        min, max,
        "the Rust allocation count changes from frame to frame: {per_frame:?}"
    );
    // a copied input or a fresh output would be an allocation of exactly a tensor's size; the
    // float tensors only: the graph casts each u8 mask to a bool tensor of the same byte size
    // (map_points_mask: 1920 bytes), which ONNX Runtime's arena now and then allocates anew
    // (seen once in 50 frames), and that intermediate is no copy of ours
    let tensor_bytes: Vec<u64> = ipc_types::model_inputs()
        .iter()
        .chain(&ipc_types::model_outputs())
        .filter(|t| t.dtype == "float32")
        .map(|t| 4 * t.shape.iter().product::<usize>() as u64)
        .filter(|&b| b >= 1024)
        .collect();
    for (i, f) in frames.iter().enumerate() {
        if let Some(b) = f.iter().find(|b| tensor_bytes.contains(b)) {
            panic!("frame {i} allocates {b} bytes, the size of a model input or output");
        }
    }
    // nothing accumulates: the last ten frames allocate no more than the first ten, by their
    // medians (ONNX Runtime's arena allocates a chunk anew in an odd frame, seen once in about
    // eleven runs as the last frame's count above the first's; a leak moves the median)
    let median = |v: &[u64]| {
        let mut v = v.to_vec();
        v.sort_unstable();
        v[v.len() / 2]
    };
    let counts64: Vec<u64> = counts.iter().map(|&c| c as u64).collect();
    let n = FRAMES as usize;
    assert!(
        median(&counts64[n - 10..]) <= median(&counts64[..10])
            && median(&bytes[n - 10..]) <= median(&bytes[..10]),
        "allocations grow over frames: {counts:?}, bytes {bytes:?}"
    );
}
