//! Block hash: open addressing (linear probing) keyed by block coordinates with the VoxelHashing
//! primes (Teschner et al. via Nießner et al. 2013). Its table is sized once at construction to a
//! power of two at least twice the arena capacity, so probes stay short and it can never fill
//! before the arena does. The table is allocated fallibly and zeroed (an all-zero entry is
//! empty), so like the arena beside it a large capacity is an `OutOfMemory` error, not an
//! abort, and only the slots in use are backed by memory.

use super::{BlockCoord, Zeroable, ZeroedArray};
use crate::error::Error;

/// One table slot; all zero is empty.
#[derive(Debug, Clone, Copy)]
struct Entry {
    coord: BlockCoord,
    /// Arena index + 1; 0 marks an empty slot.
    block_plus_one: u32,
}

// SAFETY: every field is an integer or an array of them; all zero is the empty slot.
unsafe impl Zeroable for Entry {}

/// Fixed-capacity map from block coordinates to arena indices.
pub struct BlockHash {
    entries: ZeroedArray<Entry>,
    mask: usize,
}

impl core::fmt::Debug for BlockHash {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("BlockHash")
            .field("slots", &self.entries.len)
            .finish()
    }
}

/// The VoxelHashing spatial hash of a block coordinate (unsigned wrap-around arithmetic).
#[inline]
pub fn spatial_hash(c: BlockCoord) -> u32 {
    (c[0] as u32).wrapping_mul(73_856_093)
        ^ (c[1] as u32).wrapping_mul(19_349_669)
        ^ (c[2] as u32).wrapping_mul(83_492_791)
}

impl BlockHash {
    /// A table for up to `capacity` blocks (below 2^31); `OutOfMemory` when the allocator
    /// cannot provide it.
    pub fn new(capacity: u32) -> Result<Self, Error> {
        let slots = Self::slots(capacity);
        Ok(BlockHash {
            entries: ZeroedArray::new(slots)?,
            mask: slots - 1,
        })
    }

    /// Table slots for `capacity` blocks: a power of two at least twice the capacity, so
    /// probes stay short at full load.
    fn slots(capacity: u32) -> usize {
        (2 * capacity as usize).next_power_of_two().max(16)
    }

    /// Bytes [`BlockHash::new`] allocates.
    pub fn memory_bytes(capacity: u32) -> usize {
        crate::mem::bytes::<Entry>(Self::slots(capacity))
    }

    /// Arena index of the block at `coord`, if present.
    #[inline]
    pub fn find(&self, coord: BlockCoord) -> Option<u32> {
        let mut i = spatial_hash(coord) as usize & self.mask;
        loop {
            let e = &self.entries.as_slice()[i];
            if e.block_plus_one == 0 {
                return None;
            }
            if e.coord == coord {
                return Some(e.block_plus_one - 1);
            }
            i = (i + 1) & self.mask;
        }
    }

    /// Arena index of `coord`, or `Err(slot)` naming the free slot where it would go.
    #[inline]
    pub(crate) fn find_or_slot(&self, coord: BlockCoord) -> Result<u32, usize> {
        let mut i = spatial_hash(coord) as usize & self.mask;
        loop {
            let e = &self.entries.as_slice()[i];
            if e.block_plus_one == 0 {
                return Err(i);
            }
            if e.coord == coord {
                return Ok(e.block_plus_one - 1);
            }
            i = (i + 1) & self.mask;
        }
    }

    /// Fills a free slot returned by [`Self::find_or_slot`].
    #[inline]
    pub(crate) fn fill_slot(&mut self, slot: usize, coord: BlockCoord, block: u32) {
        let entry = &mut self.entries.as_mut_slice()[slot];
        debug_assert_eq!(entry.block_plus_one, 0);
        *entry = Entry {
            coord,
            block_plus_one: block + 1,
        };
    }

    /// Empties the slot of `coord`, if present, by backward-shift deletion: linear probing
    /// keeps no tombstones, so the entries after it in its probe run move up and `find` stays
    /// exact and short.
    pub(crate) fn remove(&mut self, coord: BlockCoord) {
        let mask = self.mask;
        let entries = self.entries.as_mut_slice();
        let mut hole = spatial_hash(coord) as usize & mask;
        loop {
            let e = &entries[hole];
            if e.block_plus_one == 0 {
                return;
            }
            if e.coord == coord {
                break;
            }
            hole = (hole + 1) & mask;
        }
        let mut j = hole;
        loop {
            j = (j + 1) & mask;
            let e = entries[j];
            if e.block_plus_one == 0 {
                break;
            }
            // The entry at j stays when its home slot lies cyclically in (hole, j]: moving it
            // before its home would hide it from `find`.
            let home = spatial_hash(e.coord) as usize & mask;
            let stays = if hole <= j {
                hole < home && home <= j
            } else {
                hole < home || home <= j
            };
            if !stays {
                entries[hole] = e;
                hole = j;
            }
        }
        entries[hole] = Entry {
            coord: [0; 3],
            block_plus_one: 0,
        };
    }

    /// Number of table slots (a power of two).
    pub fn slot_count(&self) -> usize {
        self.entries.len
    }
}
