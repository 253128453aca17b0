//! Block hash: open addressing (linear probing) keyed by block coordinates with the VoxelHashing
//! primes (Teschner et al. via Nießner et al. 2013). Its table is sized once at construction to a
//! power of two at least twice the arena capacity, so probes stay short and it can never fill
//! before the arena does.

use super::BlockCoord;
use alloc::vec;
use alloc::vec::Vec;

const EMPTY: u32 = u32::MAX;

#[derive(Debug, Clone, Copy)]
struct Entry {
    coord: BlockCoord,
    block: u32,
}

/// Fixed-capacity map from block coordinates to arena indices.
#[derive(Debug, Clone)]
pub struct BlockHash {
    entries: Vec<Entry>,
    mask: usize,
}

/// The VoxelHashing spatial hash of a block coordinate (unsigned wrap-around arithmetic).
#[inline]
pub fn spatial_hash(c: BlockCoord) -> u32 {
    (c[0] as u32).wrapping_mul(73_856_093)
        ^ (c[1] as u32).wrapping_mul(19_349_669)
        ^ (c[2] as u32).wrapping_mul(83_492_791)
}

impl BlockHash {
    /// A table for up to `capacity` blocks.
    pub fn new(capacity: u32) -> Self {
        let slots = (2 * capacity as usize).next_power_of_two().max(16);
        BlockHash {
            entries: vec![
                Entry {
                    coord: [0; 3],
                    block: EMPTY
                };
                slots
            ],
            mask: slots - 1,
        }
    }

    /// Arena index of the block at `coord`, if present.
    #[inline]
    pub fn find(&self, coord: BlockCoord) -> Option<u32> {
        let mut i = spatial_hash(coord) as usize & self.mask;
        loop {
            let e = &self.entries[i];
            if e.block == EMPTY {
                return None;
            }
            if e.coord == coord {
                return Some(e.block);
            }
            i = (i + 1) & self.mask;
        }
    }

    /// Arena index of `coord`, or `Err(slot)` naming the free slot where it would go.
    #[inline]
    pub(crate) fn find_or_slot(&self, coord: BlockCoord) -> Result<u32, usize> {
        let mut i = spatial_hash(coord) as usize & self.mask;
        loop {
            let e = &self.entries[i];
            if e.block == EMPTY {
                return Err(i);
            }
            if e.coord == coord {
                return Ok(e.block);
            }
            i = (i + 1) & self.mask;
        }
    }

    /// Fills a free slot returned by [`Self::find_or_slot`].
    #[inline]
    pub(crate) fn fill_slot(&mut self, slot: usize, coord: BlockCoord, block: u32) {
        debug_assert_eq!(self.entries[slot].block, EMPTY);
        self.entries[slot] = Entry { coord, block };
    }

    /// Number of table slots (a power of two).
    pub fn slot_count(&self) -> usize {
        self.entries.len()
    }
}
