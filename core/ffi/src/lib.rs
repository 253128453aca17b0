//! svseg-ffi: the C ABI over svseg-core. The header `include/svseg.h` is generated from this
//! crate by cbindgen (`tests/header.rs` checks it is current); the doc comments here are its
//! comments.
//!
//! One opaque handle ([`SvsegEngine`]) per map. Every function returns an [`SvsegStatus`]
//! (`SVSEG_OK` = 0) and writes its results through out-pointers; [`svseg_error_message`] names
//! a code. Null pointers and buffer lengths that disagree with the image size are codes, never
//! undefined behaviour. With the `std` feature (default) every entry point catches panics
//! (`SVSEG_ERR_PANIC`, after which the handle refuses further work); without it this crate's
//! code has no panicking operation (no indexing, unwrap or unchecked integer arithmetic: the
//! lints below deny them).
//!
//! Threads (`std`): each handle owns a rayon pool of `SvsegConfig::threads` workers and one of
//! them runs every call on the handle, so the per-frame loop allocates nothing after warm-up
//! (a call from outside a pool would be queued through rayon's injector, which allocates a
//! block every 63 calls). A handle may be used from any thread, one call at a time.

#![cfg_attr(not(feature = "std"), no_std)]
#![warn(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]
// Panic-free by construction: no indexing, unwrap, expect, panic or overflowing integer ops.
#![deny(
    clippy::indexing_slicing,
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::arithmetic_side_effects
)]
// Frame names such as `T_W_C` carry the coordinate frame in capitals on purpose.
#![allow(non_snake_case)]

extern crate alloc;

mod config;
#[cfg(feature = "std")]
mod driver;
mod engine;
mod frame;
mod status;
mod surface;

pub use config::{svseg_config_default, SvsegConfig, SvsegMode};
pub use engine::{svseg_engine_create, svseg_engine_destroy, SvsegEngine};
pub use frame::{
    svseg_engine_pose, svseg_engine_process, svseg_engine_process_f32, SvsegFrame,
    SvsegFrameReport, SvsegIntrinsics,
};
pub use status::{svseg_error_message, SvsegStatus};
pub use surface::{svseg_label_at, svseg_surface_count, svseg_surface_export, svseg_voxel_label};

/// Without std this crate is the Rust part of C firmware (a Rust firmware uses svseg-core
/// directly), so the static library brings what a no_std final artifact needs: a panic
/// handler that halts (this crate's code does not panic; the core returns errors for bad
/// input) and a global allocator over the C library's `aligned_alloc` and `free`.
#[cfg(not(feature = "std"))]
mod firmware {
    use core::alloc::{GlobalAlloc, Layout};

    #[panic_handler]
    fn halt(_: &core::panic::PanicInfo<'_>) -> ! {
        loop {
            core::hint::spin_loop();
        }
    }

    extern "C" {
        fn aligned_alloc(alignment: usize, size: usize) -> *mut u8;
        fn free(ptr: *mut u8);
    }

    /// The C heap.
    struct CHeap;

    // SAFETY: `aligned_alloc` returns NULL or a block of at least `size` bytes at the
    // alignment asked for; `free` takes back what it returned.
    unsafe impl GlobalAlloc for CHeap {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            // C11: the size must be a multiple of the alignment (a power of two).
            let align = layout.align();
            match layout.size().checked_next_multiple_of(align) {
                // SAFETY: a power-of-two alignment and a size that is a multiple of it.
                Some(size) => unsafe { aligned_alloc(align, size.max(align)) },
                None => core::ptr::null_mut(),
            }
        }

        unsafe fn dealloc(&self, ptr: *mut u8, _: Layout) {
            // SAFETY: `ptr` came from `alloc` above.
            unsafe { free(ptr) }
        }
    }

    #[global_allocator]
    static HEAP: CHeap = CHeap;
}
