//! The R-cells the clustered voxels occupy, counted as voxels join and leave supervoxels, so
//! a progressive call knows the map's current GridSample count without a full clustering.
//!
//! Why: the nominal supervoxel size s_nom = N / K was fixed by the first frame's full
//! clustering. One view is a poor sample of the surface (partial cells at its rim, few
//! voxels): on 64-frame scene0000 walks its s_nom was 78 and 152 voxels where a full
//! re-clustering of the final map gives 110 and 127, so progressive maps ended with 1.40×
//! and 0.90× the supervoxels of a full re-clustering. With the count kept current, s_nom
//! follows the map as it grows (`cluster.rs`).
//!
//! A fixed-capacity open-addressing table (linear probing) from cell key to voxel count; cells
//! are those of `count.rs`'s GridSample (floor of position / R per axis, the same key). Policy
//! when the table is full: voxels of cells not yet in it are not counted (`lost` counts each
//! such join, and `ClusterReport::uncounted_voxels` the frame's: a voxel that joins again is
//! counted again, one that leaves is not taken off), so the estimate reads a smaller map;
//! nothing else depends on it. A cell that empties keeps
//! its entry, so a full table stays full; at the default sizes (cells for a sixteenth of the
//! surface capacity, a cell counting from min_points voxels on) the surface set fills first.

use crate::error::Result;
use crate::mem::{bytes, filled};
use alloc::vec::Vec;

const EMPTY: u64 = u64::MAX;

/// Voxel counts per occupied R-cell.
pub(crate) struct CellCounts {
    keys: Vec<u64>,
    counts: Vec<u32>,
    used: usize,
    /// 1 / R, the voxel size (m) and VCCS's min_points of the current grid.
    inv_r: f32,
    voxel_m: f32,
    min_points: u32,
    /// Cells holding at least `min_points` voxels.
    counted: usize,
    /// Voxels counted in the table.
    voxels: usize,
    /// Voxels not counted because the table was full.
    pub lost: u32,
}

/// GridSample key of a position (21 bits per axis), as `count.rs` builds it.
#[inline]
pub(crate) fn cell_key(p_m: [f32; 3], inv_r: f32) -> u64 {
    p_m.iter().fold(0u64, |k, &x| {
        let c = (crate::num::floor_i32(x * inv_r) as i64 + (1 << 20)) as u64 & ((1 << 21) - 1);
        (k << 21) | c
    })
}

impl CellCounts {
    /// Room for about `cells` occupied cells (the table holds twice that, a power of two).
    pub fn new(cells: usize) -> Result<Self> {
        let n = Self::slots(cells);
        Ok(CellCounts {
            keys: filled(n, EMPTY)?,
            counts: filled(n, 0)?,
            used: 0,
            inv_r: 1.0,
            voxel_m: 1.0,
            min_points: 1,
            counted: 0,
            voxels: 0,
            lost: 0,
        })
    }

    /// Bytes [`CellCounts::new`] allocates.
    pub fn memory_bytes(cells: usize) -> usize {
        let n = Self::slots(cells);
        bytes::<u64>(n) + bytes::<u32>(n)
    }

    /// Hash slots for `cells` cells: a power of two at least twice as many.
    fn slots(cells: usize) -> usize {
        (2 * cells.max(16)).next_power_of_two()
    }

    /// Sets the grid: cells of `r_m`, voxels of `voxel_m`, a cell counted from `min_points`
    /// voxels on. Every call of one stage passes the same values (its config and map).
    pub fn set_grid(&mut self, r_m: f32, voxel_m: f32, min_points: usize) {
        (self.inv_r, self.voxel_m, self.min_points) = (1.0 / r_m, voxel_m, min_points as u32);
    }

    /// Counts world voxel `index` in (`add`) or out of its cell.
    #[inline]
    pub fn count_voxel(&mut self, index: [i32; 3], add: bool) {
        let key = cell_key(index.map(|c| c as f32 * self.voxel_m), self.inv_r);
        self.count(key, add);
    }

    /// Cells holding at least `min_points` voxels.
    pub fn counted(&self) -> usize {
        self.counted
    }

    /// Voxels counted.
    pub fn voxels(&self) -> usize {
        self.voxels
    }

    /// Adds (`add`) or removes one voxel of cell `key`.
    fn count(&mut self, key: u64, add: bool) {
        let mask = self.keys.len() - 1;
        let mut i = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32) as usize & mask;
        while self.keys[i] != key {
            if self.keys[i] == EMPTY {
                // A removal finds its key unless its voxel went uncounted; a new cell needs room
                // (load ≤ 3/4).
                if !add || 4 * (self.used + 1) > 3 * self.keys.len() {
                    self.lost = self.lost.wrapping_add(u32::from(add));
                    return;
                }
                self.keys[i] = key;
                self.used += 1;
                break;
            }
            i = (i + 1) & mask;
        }
        let threshold = self.min_points.max(1);
        let c = &mut self.counts[i];
        if add {
            *c += 1;
            self.voxels += 1;
            self.counted += usize::from(*c == threshold);
        } else if *c > 0 {
            self.counted -= usize::from(*c == threshold);
            *c -= 1;
            self.voxels -= 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_cells_over_the_threshold_as_voxels_come_and_go() {
        let mut t = CellCounts::new(4).unwrap();
        // 0.25 m cells of 2 cm voxels: x = 5 and 12 share cell 0, x = 13 is in cell 1.
        t.set_grid(0.25, 0.02, 3);
        for x in [5, 12, 5] {
            t.count_voxel([x, 1, -1], true);
        }
        t.count_voxel([13, 1, -1], true);
        assert_eq!((t.counted(), t.voxels()), (1, 4));
        t.count_voxel([12, 1, -1], false);
        assert_eq!((t.counted(), t.voxels()), (0, 3));
        t.count_voxel([0, 2, -12], true);
        t.count_voxel([13, 1, -1], false);
        // Its cell is empty now: a second removal changes nothing.
        t.count_voxel([13, 1, -1], false);
        assert_eq!((t.counted(), t.voxels(), t.lost), (1, 3, 0));
    }

    #[test]
    fn a_full_table_loses_new_cells_and_keeps_the_old_ones() {
        let mut t = CellCounts::new(1).unwrap();
        t.set_grid(1.0, 1.0, 1);
        for x in 0..40 {
            t.count_voxel([x, 0, 0], true);
        }
        // 32 entries, at most 24 used.
        assert_eq!((t.counted(), t.voxels(), t.lost), (24, 24, 16));
        for x in 0..40 {
            t.count_voxel([x, 0, 0], false);
        }
        assert_eq!((t.counted(), t.voxels()), (0, 0));
    }
}
