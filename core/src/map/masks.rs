//! Per-block bit masks of which voxels are observed and which negative, kept by integration.
//!
//! Why: surface tracking's on-surface test needs, for every touched block and its +x/+y/+z
//! neighbours, only those two bits per voxel. Read from the voxels they cost the block's 8 KB
//! (which integration, running over every touched block first, has long evicted from the
//! cache); kept in a dense side table they cost 128 bytes per block, and the table of a
//! frame's blocks stays in L2. Kept outside [`super::Block`] so that integration, which
//! skips the rows of a block no depth pixel reaches, touches no extra cache line of the block.

use super::voxel::{Voxel, BLOCK_SIDE, VOXELS_PER_BLOCK};

/// Rows of a block: one per (y, z), index `y + 8 z`.
pub const ROWS_PER_BLOCK: usize = BLOCK_SIDE * BLOCK_SIDE;

/// Per row of a block (index `y + 8 z`), bit x: which voxels are observed (`weight != 0`) and
/// which negative (`tsdf < 0`). All zero (a new block) is consistent with all-zero voxels.
/// Aligned to a cache line, so a block's masks are two lines, not three.
#[repr(C, align(64))]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RowMasks {
    /// Bit x of row `y + 8 z`: voxel (x, y, z) has `weight != 0`.
    pub observed: [u8; ROWS_PER_BLOCK],
    /// Bit x of row `y + 8 z`: voxel (x, y, z) has `tsdf < 0`.
    pub negative: [u8; ROWS_PER_BLOCK],
}

impl RowMasks {
    /// Nothing observed: the masks of a missing block.
    pub const EMPTY: RowMasks = RowMasks {
        observed: [0; ROWS_PER_BLOCK],
        negative: [0; ROWS_PER_BLOCK],
    };

    /// The masks of `voxels`, from scratch.
    pub fn of(voxels: &[Voxel; VOXELS_PER_BLOCK]) -> RowMasks {
        let mut masks = RowMasks::EMPTY;
        let rows = voxels.chunks_exact(BLOCK_SIDE);
        for ((o, n), row) in masks.observed.iter_mut().zip(&mut masks.negative).zip(rows) {
            for (x, v) in row.iter().enumerate() {
                *o |= u8::from(v.weight != 0) << x;
                *n |= u8::from(v.tsdf < 0) << x;
            }
        }
        masks
    }

    /// Brings row `row` up to date after the voxels of bit mask `updated` were written by an
    /// integration update (which leaves every voxel it writes observed); `negative` holds their
    /// new signs.
    #[inline]
    pub(crate) fn note_row(&mut self, row: usize, updated: u8, negative: u8) {
        self.observed[row] |= updated;
        let n = &mut self.negative[row];
        *n = (*n & !updated) | (negative & updated);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_updates_match_the_masks_from_scratch() {
        let mut voxels = [Voxel::default(); VOXELS_PER_BLOCK];
        voxels[3].weight = 2;
        voxels[3].tsdf = -5;
        voxels[8 * 9 + 7].weight = 1;
        let mut masks = RowMasks::of(&voxels);
        assert_eq!(masks.observed[0], 0b1000);
        assert_eq!(masks.negative[0], 0b1000);
        assert_eq!(masks.observed[9], 0b1000_0000);
        // Row 0: voxel 3 turns positive, voxel 5 is observed for the first time, negative.
        voxels[3].tsdf = 7;
        voxels[5].weight = 1;
        voxels[5].tsdf = -1;
        masks.note_row(0, 0b10_1000, 0b10_0000);
        assert_eq!(masks, RowMasks::of(&voxels));
        assert_eq!(
            (masks.observed[0], masks.negative[0]),
            (0b10_1000, 0b10_0000)
        );
    }
}
