//! svseg-core on a Cortex-M4: QEMU's `mps2-an386` board runs the engine on the synthetic
//! frames of `svseg-firmware-scene` (a 160-block map at 2 cm, five 80×60 frames with 2D labels,
//! label fusion, supervoxels, supervoxel Bayes fusion and the CRF of the `psf` mode), then prints
//! over semihosting the map summary (with its checksum), the engine's memory budget, and the
//! heap's and the stack's peak use, and exits with status 0 (1 on an error or a panic).
//!
//! ```sh
//! cd core/firmware/mps2-an386 && cargo run --release
//! ```
//!
//! The heap is a static of [`HEAP_BYTES`] in the board's PSRAM (`memory.x`); the stack and the
//! statics live in SSRAM2/3. README.md ("On a microcontroller") states the figures.
#![no_std]
#![no_main]
// Every unsafe operation sits in its own block with a `// SAFETY:` note saying why it holds.
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]

extern crate alloc;

use core::alloc::{GlobalAlloc, Layout};
use core::mem::MaybeUninit;
use core::panic::PanicInfo;
use core::sync::atomic::{AtomicUsize, Ordering};
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use embedded_alloc::LlffHeap;
use svseg_core::{Clock, Engine, Error, MemoryBudget};
use svseg_firmware_scene::{config, run, BudgetLine, Images};

/// Heap size, bytes: the engine's budget for `svseg_firmware_scene::config()` (6.67 MiB, 2.8 MiB
/// of it surface tracking's block-scan buffer) plus the frame images and the per-image lists
/// the first frames grow (0.25 MiB at 80×60), with 3 MiB to spare.
const HEAP_BYTES: usize = 10 << 20;

#[link_section = ".heap"]
static mut HEAP_MEMORY: [MaybeUninit<u8>; HEAP_BYTES] = [MaybeUninit::uninit(); HEAP_BYTES];

#[global_allocator]
static HEAP: PeakHeap = PeakHeap {
    heap: LlffHeap::empty(),
    live_bytes: AtomicUsize::new(0),
    peak_bytes: AtomicUsize::new(0),
};

/// The free-list heap, counting the bytes requested from it and their peak.
struct PeakHeap {
    heap: LlffHeap,
    live_bytes: AtomicUsize,
    peak_bytes: AtomicUsize,
}

// SAFETY: every call is forwarded to `LlffHeap` with the caller's arguments; the counters do
// not touch the memory handed out.
unsafe impl GlobalAlloc for PeakHeap {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract for `alloc` is passed on unchanged.
        let p = unsafe { self.heap.alloc(layout) };
        if !p.is_null() {
            let live = self.live_bytes.fetch_add(layout.size(), Ordering::Relaxed);
            self.peak_bytes
                .fetch_max(live + layout.size(), Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract for `dealloc` is passed on unchanged.
        unsafe { self.heap.dealloc(p, layout) };
        self.live_bytes.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

/// The engine's clock: QEMU's time is not the board's, so stage times are reported as 0.
struct NoClock;

impl Clock for NoClock {
    fn now_us(&self) -> u64 {
        0
    }
}

/// Fills the unused stack below the caller's frame with a pattern; [`stack_peak_bytes`] later
/// finds how deep the stack went.
const STACK_PAINT: u32 = 0xA5A5_A5A5;

extern "C" {
    /// cortex-m-rt: the initial stack pointer (the stack grows down from it).
    static _stack_start: u32;
    /// cortex-m-rt (set in memory.x): the end of .bss and .uninit in RAM, the stack's limit.
    static _stack_end: u32;
}

/// The stack's bottom and top addresses.
fn stack_bounds() -> (usize, usize) {
    (
        core::ptr::addr_of!(_stack_end) as usize,
        core::ptr::addr_of!(_stack_start) as usize,
    )
}

fn paint_stack() {
    let (bottom, _) = stack_bounds();
    // Leave the words just below the current frame alone (this function's own frame).
    let below_sp = cortex_m::register::msp::read() as usize - 256;
    let mut p = bottom;
    while p < below_sp {
        // SAFETY: [bottom, below_sp) is RAM between the statics and the live stack: nothing
        // is stored there yet, and the heap is elsewhere (PSRAM).
        unsafe { core::ptr::write_volatile(p as *mut u32, STACK_PAINT) };
        p += 4;
    }
}

/// Bytes between the stack's top and the lowest word that lost its paint.
fn stack_peak_bytes() -> usize {
    let (bottom, top) = stack_bounds();
    let mut p = bottom;
    // SAFETY: reads of RAM words within the stack region, which is always mapped.
    while p < top && unsafe { core::ptr::read_volatile(p as *const u32) } == STACK_PAINT {
        p += 4;
    }
    top - p
}

#[entry]
fn main() -> ! {
    paint_stack();
    // SAFETY: the heap memory is handed to the allocator once, before any allocation.
    unsafe {
        HEAP.heap
            .init(core::ptr::addr_of_mut!(HEAP_MEMORY) as usize, HEAP_BYTES)
    };
    let status = match firmware() {
        Ok(()) => debug::EXIT_SUCCESS,
        Err(e) => {
            hprintln!("error: {}", e);
            debug::EXIT_FAILURE
        }
    };
    debug::exit(status);
    // Reached only without a semihosting host to end the run.
    loop {
        cortex_m::asm::wfi();
    }
}

fn firmware() -> Result<(), Error> {
    let budget = MemoryBudget::of(&config(), None)?;
    let mut engine = Engine::new(config(), None, NoClock)?;
    let engine_bytes = HEAP.live_bytes.load(Ordering::Relaxed);
    let summary = run(&mut engine, &mut Images::new())?;
    hprintln!("{}", summary);
    hprintln!("{}", BudgetLine(budget));
    hprintln!(
        "heap size={} peak={} after_engine_new={} after_frames={}",
        HEAP_BYTES,
        HEAP.peak_bytes.load(Ordering::Relaxed),
        engine_bytes,
        HEAP.live_bytes.load(Ordering::Relaxed)
    );
    hprintln!("stack peak={}", stack_peak_bytes());
    Ok(())
}

#[panic_handler]
fn panic(info: &PanicInfo) -> ! {
    hprintln!("panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
