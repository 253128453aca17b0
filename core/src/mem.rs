//! Fallible allocation of the buffers every stage sizes from its configuration, and their byte
//! counts for the memory budget (`budget.rs`): a capacity the allocator cannot give is
//! `OutOfMemory`, never an abort, and each stage states what it will hold before it holds it.

use crate::error::{Error, Result};
use alloc::vec::Vec;

/// `len` copies of `value`.
pub(crate) fn filled<T: Clone>(len: usize, value: T) -> Result<Vec<T>> {
    let mut v = reserved(len)?;
    v.resize(len, value);
    Ok(v)
}

/// An empty buffer with room for `capacity` elements, for stages that push up to a bound.
pub(crate) fn reserved<T>(capacity: usize) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(capacity)
        .map_err(|_| Error::OutOfMemory)?;
    Ok(v)
}

/// Bytes of `len` elements of `T` (saturating: an impossible size stays impossible).
pub(crate) const fn bytes<T>(len: usize) -> usize {
    len.saturating_mul(core::mem::size_of::<T>())
}
