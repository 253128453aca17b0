//! A counting global allocator for the allocation tests.
//! It counts the allocations of the threads taking part in a test: the one holding [`serial`]
//! and the rayon workers of the global pool and of pools from [`counted_pool`]. Why not every
//! thread: the test harness's own thread allocates too (its "has been running for over 60
//! seconds" notice about a test waiting for the lock), which made long tests fail at random.
//! The tests of a binary that uses it take [`serial`] so they run one at a time.
//! Pools are returned only once every worker has started, a worker stops counting when it
//! exits and a test's thread when it releases the lock: a pool's workers starting up or
//! winding down (a dropped pool's threads are not joined), or the harness reporting a finished
//! test, must not land in another measurement's window, which once made an exact count of 65
//! read 66 in CI. A measured section that calls parallel code must run on a pool's worker
//! (`install`): called from outside, each parallel call is injected into the pool's shared
//! queue, whose storage (crossbeam's `Injector`) allocates a block every 63 injections, so a
//! test passed or failed by how many injections the tests before it made. Left: an idle
//! counted worker may, rarely, allocate for its epoch-based garbage collection (crossbeam)
//! while another test measures.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};

/// Counts every allocation, zeroed allocation and reallocation of the counted threads.
pub struct CountingAlloc;

/// Allocations so far.
pub static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

/// Serialises the tests of one binary (they share the counter).
pub static SERIAL: Mutex<()> = Mutex::new(());

thread_local! {
    /// Whether this thread's allocations count (const-initialised: reading it never allocates).
    static COUNTED: Cell<bool> = const { Cell::new(false) };
    /// This thread's counted allocations, for checks that no other thread can disturb.
    static THREAD_ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// Counts the allocations of the calling thread from now on.
pub fn count_this_thread() {
    COUNTED.with(|c| c.set(true));
}

/// Stops counting the calling thread (a pool worker on its way out, a test releasing the lock).
fn stop_counting_this_thread() {
    COUNTED.with(|c| c.set(false));
}

fn note() {
    if COUNTED.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        THREAD_ALLOCATIONS.with(|n| n.set(n.get() + 1));
    }
}

unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations counted so far.
pub fn allocations() -> usize {
    ALLOCATIONS.load(Ordering::SeqCst)
}

/// Allocations counted so far on the calling thread.
pub fn allocations_of_this_thread() -> usize {
    THREAD_ALLOCATIONS.with(Cell::get)
}

/// The serialisation lock of one test: while held, the holding thread is counted; dropping it
/// stops the count before it unlocks (the harness goes on allocating on the test's thread,
/// to report the result, while the next test may already measure).
pub struct Serial {
    _lock: MutexGuard<'static, ()>,
}

impl Drop for Serial {
    fn drop(&mut self) {
        stop_counting_this_thread();
    }
}

/// Takes the serialisation lock (a panicking test does not poison the others) and counts the
/// calling thread and the global rayon pool's workers (the first call builds that pool).
pub fn serial() -> Serial {
    let guard = Serial {
        _lock: SERIAL.lock().unwrap_or_else(|e| e.into_inner()),
    };
    count_this_thread();
    // Fails harmlessly once the pool exists (built by an earlier call).
    let _ = rayon::ThreadPoolBuilder::new()
        .start_handler(|_| count_this_thread())
        .exit_handler(|_| stop_counting_this_thread())
        .build_global();
    // Every worker has started (and made its first-job allocations) before anyone measures.
    rayon::broadcast(|_| ());
    guard
}

/// A rayon pool of `threads` workers whose allocations count.
pub fn counted_pool(threads: usize) -> rayon::ThreadPool {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .start_handler(|_| count_this_thread())
        .exit_handler(|_| stop_counting_this_thread())
        .build()
        .unwrap();
    pool.broadcast(|_| ());
    pool
}
