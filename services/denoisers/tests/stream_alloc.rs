//! The streaming step allocates nothing once its state exists (counted by
//! a global allocator wrapper in this test binary, on the test's own thread
//! only: the harness's other threads may allocate at any time).

// A test helper that cannot go on should stop the test.
#![allow(clippy::expect_used, clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use denoisers::proposed::{ProposedConfig, ProposedWeights, StreamNet};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Whether this thread's allocations are counted.
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if COUNTED.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator unchanged; only counts calls.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract is passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: the caller's contract is passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn a_streaming_step_allocates_nothing_after_warm_up() {
    COUNTED.with(|c| c.set(true));
    for (hidden, same_step_feature) in [(64, true), (256, false)] {
        let config = ProposedConfig {
            hidden,
            decoder_hidden: hidden,
            same_step_feature,
            pose_encoding: Default::default(),
            target: Default::default(),
            range_step: same_step_feature,
            uncertainty: false,
            calibration_input: false,
        };
        let stream = StreamNet::new(&ProposedWeights::seeded(&config, 2), &config);
        let mut state = stream.state(12);
        let d: Vec<f32> = (0..12).map(|s| 4.0 + s as f32).collect();
        let mut mask = [1.0f32; 12];
        let mut out = [0.0f32; 12];
        stream.step(&mut state, [0.0, 0.0], &d, &mask, &mut out);
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        for t in 0..200 {
            mask[t % 12] = if t % 5 == 0 { 0.0 } else { 1.0 };
            stream.step(&mut state, [0.1 * t as f32, 1.0], &d, &mask, &mut out);
            if t % 50 == 0 {
                stream.reset_slot(&mut state, t % 12);
            }
        }
        let after = ALLOCATIONS.load(Ordering::Relaxed);
        assert_eq!(after - before, 0, "H={hidden}: {} allocations in 200 steps", after - before);
        assert!(out.iter().all(|v| v.is_finite() && *v >= 0.0));
    }
}
