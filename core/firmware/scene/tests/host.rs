//! The firmware example's workload on the host: the same map for 1 and 2 threads, what the
//! frames leave in it, the same map as the firmware built on the emulated Cortex-M4 (when CI
//! names its output), the budget against what `Engine::new` allocates, and no allocation in
//! the frames after warm-up.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicIsize, AtomicUsize, Ordering};
use std::sync::Mutex;
use svseg_core::{Clock, Engine, MemoryBudget};
use svseg_firmware_scene::{config, process_frame, run, Images, FRAMES};

/// While `COUNTING` is set, counts allocation calls of every thread (the frames run on a
/// pool) and live bytes of the counting thread only: a worker of an earlier test's pool frees
/// its buffers whenever it exits. Tests take `SERIAL`: one at a time.
struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static LIVE_BYTES: AtomicIsize = AtomicIsize::new(0);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static SERIAL: Mutex<()> = Mutex::new(());
thread_local! {
    static COUNTING_BYTES_HERE: Cell<bool> = const { Cell::new(false) };
}

fn note(delta: isize, call: bool) {
    if COUNTING.load(Ordering::SeqCst) {
        ALLOCATIONS.fetch_add(usize::from(call), Ordering::SeqCst);
        // `try_with`: the thread-local may already be gone in an exiting thread.
        if COUNTING_BYTES_HERE.try_with(Cell::get).unwrap_or(false) {
            LIVE_BYTES.fetch_add(delta, Ordering::SeqCst);
        }
    }
}

// SAFETY: every call is forwarded to `System` unchanged; the counters touch no memory handed
// out.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note(l.size() as isize, true);
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        note(l.size() as isize, true);
        // SAFETY: the caller's contract is passed on.
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        note(-(l.size() as isize), false);
        // SAFETY: the caller's contract is passed on.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        note(n as isize - l.size() as isize, true);
        // SAFETY: the caller's contract is passed on.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// The firmware's clock.
struct Frozen;
impl Clock for Frozen {
    fn now_us(&self) -> u64 {
        0
    }
}

/// Live bytes `f` leaves behind on this thread, allocation calls it makes on any thread, and
/// its result.
fn counted<T>(f: impl FnOnce() -> T) -> (isize, usize, T) {
    let (bytes, calls) = (
        LIVE_BYTES.load(Ordering::SeqCst),
        ALLOCATIONS.load(Ordering::SeqCst),
    );
    COUNTING_BYTES_HERE.with(|c| c.set(true));
    COUNTING.store(true, Ordering::SeqCst);
    let out = f();
    COUNTING.store(false, Ordering::SeqCst);
    COUNTING_BYTES_HERE.with(|c| c.set(false));
    let bytes = LIVE_BYTES.load(Ordering::SeqCst) - bytes;
    (bytes, ALLOCATIONS.load(Ordering::SeqCst) - calls, out)
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

#[test]
fn one_and_two_threads_build_the_same_labelled_map() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let summaries = [1, 2].map(|threads| {
        pool(threads).install(|| {
            let mut engine = Engine::new(config(), None, Frozen).unwrap();
            run(&mut engine, &mut Images::new()).unwrap()
        })
    });
    assert_eq!(summaries[0], summaries[1]);
    let s = summaries[0];
    println!("{s}");
    // Tens of blocks, all within the capacity; supervoxels formed and labels committed.
    assert!(
        (50..=160).contains(&s.blocks) && s.refused_blocks == 0,
        "{s}"
    );
    assert!(
        s.supervoxels >= 20 && s.labelled_voxels >= s.surface_voxels / 2,
        "{s}"
    );
}

/// CI (`.ci/run`) runs the firmware under QEMU first and names the file holding what it printed.
const FIRMWARE_OUTPUT: &str = "SVSEG_FIRMWARE_OUTPUT";

#[test]
fn the_firmware_built_the_same_map_bit_for_bit() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(path) = std::env::var_os(FIRMWARE_OUTPUT) else {
        println!("skipped: {FIRMWARE_OUTPUT} does not name the firmware's output (README, On a microcontroller)");
        return;
    };
    let printed = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{FIRMWARE_OUTPUT}={}: {e}", path.display()));
    let firmware = printed.lines().find(|l| l.starts_with("map "));
    let host = pool(2).install(|| {
        let mut engine = Engine::new(config(), None, Frozen).unwrap();
        run(&mut engine, &mut Images::new()).unwrap().to_string()
    });
    println!(
        "host     {host}\nfirmware {}",
        firmware.unwrap_or("(no map line)")
    );
    assert_eq!(
        firmware,
        Some(host.as_str()),
        "the Cortex-M4 firmware's map differs from the host's; it printed:\n{printed}"
    );
}

#[test]
fn the_budget_is_what_engine_new_allocates_and_later_frames_allocate_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let budget = MemoryBudget::of(&config(), None).unwrap();
    let (live, _, engine) = counted(|| Engine::new(config(), None, Frozen).unwrap());
    let expected = budget.total_bytes() as f64;
    assert!(
        (live as f64 - expected).abs() <= 0.001 * expected,
        "Engine::new holds {live} bytes, the budget says {expected} ({budget:?})"
    );
    let (mut engine, mut images) = (engine, Images::new());
    pool(2).install(|| {
        // Warm-up: the first keyframe and the one after grow the per-image lists.
        for i in 0..2 {
            process_frame(&mut engine, &mut images, i).unwrap();
        }
        let (_, calls, _) = counted(|| {
            for i in 2..FRAMES {
                process_frame(&mut engine, &mut images, i).unwrap();
            }
        });
        assert_eq!(calls, 0, "frames 2-{} allocated", FRAMES - 1);
    });
}
