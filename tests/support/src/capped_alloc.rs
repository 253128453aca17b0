//! A capped global allocator for the fuzz binary: it records the largest single request of
//! each thread and refuses (returns null for) any request above [`ALLOC_CAP`], so a parser that
//! trusts a size field fails the test instead of taking the machine's memory.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::Write;

/// Largest single allocation any input may ask for: 256 MiB, above the biggest legitimate
/// buffer (a frame at `MAX_IMAGE_PIXELS` is 128 MiB of depth or 192 MiB of colour).
pub const ALLOC_CAP: usize = 256 << 20;

thread_local! {
    /// Largest request of this thread since [`reset_this_thread`] (const: reading never allocates).
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

/// Forgets this thread's largest request.
pub fn reset_this_thread() {
    LARGEST.with(|l| l.set(0));
}

/// This thread's largest request since the last reset.
pub fn largest_request_of_this_thread() -> usize {
    LARGEST.with(Cell::get)
}

/// Records `size`; false (refuse) above the cap, with a note on stderr because an infallible
/// allocation then aborts the process before the test can report.
fn admit(size: usize) -> bool {
    let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
    if size <= ALLOC_CAP {
        return true;
    }
    let mut digits = [0u8; 20];
    let mut n = size;
    let mut i = digits.len();
    while n > 0 || i == digits.len() {
        i -= 1;
        digits[i] = b'0' + (n % 10) as u8;
        n /= 10;
    }
    let mut err = std::io::stderr();
    let _ = err.write_all(b"fuzz: refused an allocation of ");
    let _ = err.write_all(&digits[i..]);
    let _ = err.write_all(b" bytes\n");
    false
}

/// The capped allocator.
pub struct CappedAlloc;

unsafe impl GlobalAlloc for CappedAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if !admit(layout.size()) {
            return std::ptr::null_mut();
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if !admit(layout.size()) {
            return std::ptr::null_mut();
        }
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if !admit(new_size) {
            return std::ptr::null_mut();
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}
