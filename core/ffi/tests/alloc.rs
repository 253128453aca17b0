//! No heap allocation per frame after warm-up through the C ABI, in every mode without a
//! network and for 1 and 2 threads. A global allocator counts the allocations of every thread
//! (the handle's pool threads included), so this binary holds this one test.

mod common;

use common::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use svseg_ffi::SvsegMode::*;
use svseg_ffi::SvsegStatus::*;
use svseg_ffi::*;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator, counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: the caller's layout, passed on.
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        // SAFETY: as above.
        unsafe { System.realloc(p, l, n) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn frames_after_warm_up_allocate_nothing() {
    let frames: Vec<Images> = (0..12).map(images).collect();
    let metres: Vec<Vec<f32>> = frames
        .iter()
        .map(|f| f.depth_mm.iter().map(|&d| d as f32 * 0.001).collect())
        .collect();
    let mut failures = Vec::new();
    for mode in [SVSEG_MODE_MAXPOOL, SVSEG_MODE_SF, SVSEG_MODE_PSF] {
        for threads in [1, 2] {
            let engine = create(&config(mode, threads));
            let mut step = |i: usize| {
                let f = frame(&frames[i]);
                let mut report = SvsegFrameReport::default();
                // Even frames u16 millimetres, odd ones f32 metres.
                // SAFETY: buffers with their stated lengths, a live handle.
                let code = unsafe {
                    match i % 2 {
                        0 => {
                            let d = &frames[i].depth_mm;
                            svseg_engine_process(
                                engine,
                                d.as_ptr(),
                                d.len(),
                                0.001,
                                &f,
                                &mut report,
                            )
                        }
                        _ => {
                            let d = &metres[i];
                            svseg_engine_process_f32(engine, d.as_ptr(), d.len(), &f, &mut report)
                        }
                    }
                };
                assert_eq!(code, SVSEG_OK);
            };
            (0..4).for_each(&mut step);
            let before = ALLOCATIONS.load(Ordering::SeqCst);
            (4..12).for_each(&mut step);
            let n = ALLOCATIONS.load(Ordering::SeqCst) - before;
            if n != 0 {
                failures.push(format!(
                    "{mode:?}, {threads} threads: {n} allocations in 8 frames"
                ));
            }
            // SAFETY: a live handle, destroyed once.
            unsafe { svseg_engine_destroy(engine) };
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}
