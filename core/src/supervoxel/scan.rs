//! The block scan of surface tracking: for a chunk of touched blocks at once, in parallel
//! (`par::for_each_chunk`, one output record per block, so the result does not depend on the
//! thread count), which voxels pass the on-surface test's bit-mask part (candidates), which
//! are tracked already, and for those the full per-voxel test: on-surface normal and change
//! kind (`track::classify`); tracked candidates only in blocks due for the drift test
//! (`track.rs`). The tracker then records the changes, in index order. Why: tracking scanned
//! all 512 voxels of every touched block with eight corner reads each, most of the stage's
//! time per frame; then the serial per-voxel test was; then reading the blocks' voxels at all
//! (integration, which ran over every touched block before, has evicted them from the cache):
//! the bit masks now come from the blocks' [`RowMasks`], kept by integration, and the tracked
//! bits from the surface set, so only visited voxels are read.
//!
//! The per-voxel test may run in parallel because during tracking it reads only snapshots of
//! voxels tracked before the frame, and the tracker writes only the snapshots of slots it
//! inserts this frame (no slot is freed during tracking, so none is reused).

use super::surface::SurfaceSet;
use super::track::{classify, normal_turned, ChangeKind};
use super::SupervoxelConfig;
use crate::error::Result;
use crate::map::{Block, RowMasks, VoxelMap, BLOCK_SIDE, VOXELS_PER_BLOCK};
use crate::mem::filled;
use crate::par;
use alloc::vec::Vec;

/// Most blocks scanned per parallel pass; a map of fewer blocks scans at most its capacity
/// per pass ([`chunk_blocks`]), so a small map's output buffer is as small (each record holds
/// 512 possible changes, about 18 KiB).
pub(crate) const CHUNK: usize = 256;

/// Blocks per pass for a map of `map_capacity_blocks` blocks: its capacity, at most [`CHUNK`].
pub(crate) fn chunk_blocks(map_capacity_blocks: usize) -> usize {
    map_capacity_blocks.clamp(1, CHUNK)
}

/// Surface slot of an untracked voxel in [`ScanChange::slot`].
pub(crate) const UNTRACKED: u32 = u32::MAX;

/// A visited voxel with a change to record.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ScanChange {
    /// Local index in the block.
    pub local: u16,
    pub kind: ChangeKind,
    /// Its surface slot, or [`UNTRACKED`].
    pub slot: u32,
    /// Its unit normal when on the surface.
    pub normal: Option<[f32; 3]>,
    /// `Voxel::supervoxel` before this frame.
    pub old_supervoxel: u32,
    /// The voxel's TSDF, colour and label as scanned (a new snapshot takes them).
    pub tsdf: i16,
    pub rgb: [u8; 3],
    pub label: u8,
    /// A geometry change whose normal turned past the threshold (for the report).
    pub normal_moved: bool,
}

/// One block's scan: how many of its voxels are on the surface and, in index order, the
/// visited voxels (candidates or tracked) with a change to record. Only the first `len`
/// entries are written, so a chunk's records stay small in the cache.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BlockScan {
    pub on_surface: u32,
    /// Of the changes, those of untracked voxels (each needs a new slot).
    pub untracked: u32,
    len: u32,
    changes: [ScanChange; VOXELS_PER_BLOCK],
}

impl BlockScan {
    const EMPTY: BlockScan = BlockScan {
        on_surface: 0,
        untracked: 0,
        len: 0,
        changes: [ScanChange {
            local: 0,
            kind: ChangeKind::New,
            slot: UNTRACKED,
            normal: None,
            old_supervoxel: 0,
            tsdf: 0,
            rgb: [0; 3],
            label: 0,
            normal_moved: false,
        }; VOXELS_PER_BLOCK],
    };

    /// The changes to record, in index order.
    pub fn changes(&self) -> &[ScanChange] {
        &self.changes[..self.len as usize]
    }
}

/// The reusable output buffer.
pub(crate) struct BlockScanner {
    out: Vec<BlockScan>,
}

impl BlockScanner {
    /// The buffer for passes over a map of `map_capacity_blocks` blocks ([`chunk_blocks`]).
    pub fn new(map_capacity_blocks: usize) -> Result<Self> {
        Ok(BlockScanner {
            out: filled(chunk_blocks(map_capacity_blocks), BlockScan::EMPTY)?,
        })
    }

    /// Blocks one pass scans at most.
    pub fn chunk_len(&self) -> usize {
        self.out.len()
    }

    /// Scans `blocks` (at most [`Self::chunk_len`]; indices beyond the map give empty
    /// records), testing the tracked voxels of block `i` for drift when `drift_test[i]`.
    pub fn scan_blocks(
        &mut self,
        map: &VoxelMap,
        surface: &SurfaceSet,
        blocks: &[u32],
        drift_test: &[bool; CHUNK],
        config: &SupervoxelConfig,
    ) -> &[BlockScan] {
        let n = blocks.len().min(self.out.len());
        par::for_each_chunk(&mut self.out[..n], 1, 8, &|i, scan: &mut [BlockScan]| {
            scan_block(map, surface, blocks[i], drift_test[i], config, &mut scan[0]);
        });
        &self.out[..n]
    }
}

/// The block itself and its neighbours at +{0,1}³ (index dx + 2 dy + 4 dz; 0 is the block).
type Corners<'a> = [Option<&'a Block>; 8];

/// Scans block `b` into `scan`; its tracked voxels still on the surface are visited only
/// when `drift_test` (`track.rs`'s staggered drift test), else counted on the surface.
fn scan_block(
    map: &VoxelMap,
    surface: &SurfaceSet,
    b: u32,
    drift_test: bool,
    config: &SupervoxelConfig,
    scan: &mut BlockScan,
) {
    scan.on_surface = 0;
    scan.untracked = 0;
    scan.len = 0;
    if b as usize >= map.block_count() {
        return;
    }
    let indices = map.cube_blocks(b, 1);
    let masks = indices.map(|c| c.map_or(RowMasks::EMPTY, |i| map.row_masks(i)));
    let corners: Corners = indices.map(|c| c.map(|i| map.block(i)));
    let rows = candidate_rows(&masks);
    let tracked = surface.tracked_rows(b);
    if drift_test {
        surface.prefetch_snapshots(b, &tracked);
    }
    let voxels = &map.block(b).voxels;
    for (row, (&candidate, &tracked)) in rows.iter().zip(&tracked).enumerate() {
        let held = if drift_test { 0 } else { candidate & tracked };
        scan.on_surface += held.count_ones();
        let mut visit = (candidate | tracked) & !held;
        while visit != 0 {
            let x = visit.trailing_zeros() as usize;
            visit &= visit - 1;
            let local = row * BLOCK_SIDE + x;
            let normal = (candidate >> x & 1 != 0)
                .then(|| cube_normal(&corners, local))
                .flatten();
            let slot = match tracked >> x & 1 {
                0 => UNTRACKED,
                _ => surface.slot_at(b, local).unwrap_or(UNTRACKED),
            };
            scan.on_surface += u32::from(normal.is_some());
            let voxel = &voxels[local];
            let (kind, normal_moved) = match (normal, slot) {
                (None, UNTRACKED) => (None, false),
                (Some(_), UNTRACKED) => (Some(ChangeKind::New), false),
                (None, _) => (Some(ChangeKind::Removed), false),
                (Some(n), s) => {
                    let snap = surface.snapshot(s);
                    let turned = normal_turned(n, snap, config);
                    let kind = classify(voxel, turned, snap, config);
                    (kind, turned && kind == Some(ChangeKind::Geometry))
                }
            };
            if let Some(kind) = kind {
                scan.changes[scan.len as usize] = ScanChange {
                    local: local as u16,
                    kind,
                    slot,
                    normal,
                    old_supervoxel: voxel.supervoxel,
                    tsdf: voxel.tsdf,
                    rgb: voxel.rgb,
                    label: voxel.label,
                    normal_moved,
                };
                scan.len += 1;
                scan.untracked += u32::from(slot == UNTRACKED);
            }
        }
    }
}

/// A block's row masks as 8 words, one per z slab: byte y of word z is row `y + 8 z` (bit x).
type Slabs = [u64; BLOCK_SIDE];

/// Bit x of every byte (row) of a slab.
const COLUMN_0: u64 = 0x0101_0101_0101_0101;

/// One mask of a block (`RowMasks::observed` or `negative`) as [`Slabs`].
fn slabs(rows: &[u8; crate::map::ROWS_PER_BLOCK]) -> Slabs {
    core::array::from_fn(|z| {
        let mut word = [0u8; 8];
        word.copy_from_slice(&rows[BLOCK_SIDE * z..BLOCK_SIDE * (z + 1)]);
        u64::from_le_bytes(word)
    })
}

/// Slab `w` seen one voxel along +x: bit x of each row from bit x + 1, bit 7 from bit 0 of
/// the +x block's slab `px`.
#[inline]
fn along_x(w: u64, px: u64) -> u64 {
    ((w >> 1) & !(COLUMN_0 << 7)) | ((px & COLUMN_0) << 7)
}

/// Slab `w` seen one voxel along +y: row y from row y + 1, row 7 from row 0 of the +y
/// block's slab `py`.
#[inline]
fn along_y(w: u64, py: u64) -> u64 {
    (w >> 8) | (py << 56)
}

/// `f` folded over the 8 corners of every cube of a block, on the slabs of the block and its
/// +x/+y/+z neighbours (`m`, index dx + 2 dy + 4 dz): bit x of byte y of word z combines the
/// corners (x..=x+1, y..=y+1, z..=z+1). Folds x, then y, then z, so each step reads one
/// neighbour slab per side.
#[inline]
fn fold_corners(m: &[Slabs; 8], f: impl Fn(u64, u64) -> u64) -> Slabs {
    // Along x: the block and its +y neighbour in every slab, +z and +yz in slab 0.
    let x = |b: usize, z: usize| f(m[b][z], along_x(m[b][z], m[b + 1][z]));
    // Along y, for slab z of the block, or slab 0 of its +z neighbour when z = 8.
    let xy = |z: usize| {
        let (b, z) = if z == BLOCK_SIDE { (4, 0) } else { (0, z) };
        let w = x(b, z);
        f(w, along_y(w, x(b + 2, z)))
    };
    let mut slab = [0u64; BLOCK_SIDE + 1];
    slab.iter_mut().enumerate().for_each(|(z, s)| *s = xy(z));
    core::array::from_fn(|z| f(slab[z], slab[z + 1]))
}

/// The on-surface test of `surface_cube` without the normal, for a whole block at once on
/// bit masks of the block and its +x/+y/+z neighbours (`masks`, index dx + 2 dy + 4 dz): a
/// cube at (x, y, z) is a candidate when its 8 corners are observed and neither all negative
/// nor all not. Returns one byte per (y, z) row of the block, bit x. Why: it reads 128 bytes
/// per block instead of every voxel eight times, and 64 bits of a block at once.
pub(crate) fn candidate_rows(masks: &[RowMasks; 8]) -> [u8; 64] {
    let observed = masks.map(|m| slabs(&m.observed));
    let negative = masks.map(|m| slabs(&m.negative));
    let all_observed = fold_corners(&observed, |a, b| a & b);
    let any_negative = fold_corners(&negative, |a, b| a | b);
    let all_negative = fold_corners(&negative, |a, b| a & b);
    let mut rows = [0u8; 64];
    for (z, out) in rows.chunks_exact_mut(BLOCK_SIDE).enumerate() {
        let both = all_observed[z] & any_negative[z] & !all_negative[z];
        out.copy_from_slice(&both.to_le_bytes());
    }
    rows
}

/// The normal of `surface_cube` for candidate `local` (all 8 corners observed and a zero
/// crossing, as [`candidate_rows`] found): the same arithmetic on the same values, so the same
/// bits, with the corner blocks already looked up.
#[inline]
fn cube_normal(corners: &Corners, local: usize) -> Option<[f32; 3]> {
    let mut tsdf = [0i16; 8];
    for (k, t) in tsdf.iter_mut().enumerate() {
        let (kb, l) = cube_corner(local, k);
        *t = corners[kb]?.voxels[l].tsdf;
    }
    gradient_normal(&tsdf)
}

/// Corner `k` (offsets k&1, k>>1&1, k>>2&1) of the cube at local voxel `local`: which of the
/// block's `+{0,1}³` neighbours holds it (index dx + 2 dy + 4 dz) and its local index there.
#[inline]
fn cube_corner(local: usize, k: usize) -> (usize, usize) {
    let [x, y, z] = Block::local_coords(local);
    let (cx, cy, cz) = (x + (k & 1), y + ((k >> 1) & 1), z + ((k >> 2) & 1));
    let side = BLOCK_SIDE;
    let kb = (cx / side) + 2 * (cy / side) + 4 * (cz / side);
    (kb, Block::local_index(cx % side, cy % side, cz % side))
}

/// The on-surface test for local voxel `local` of the block whose `+{0,1}³` neighbours are
/// `blocks` (index k = dx + 2 dy + 4 dz); returns the unit normal when on the surface. The
/// per-voxel reference for [`candidate_rows`] and [`cube_normal`].
#[cfg(test)]
fn surface_cube(map: &VoxelMap, blocks: &[Option<u32>; 8], local: usize) -> Option<[f32; 3]> {
    let mut tsdf = [0i16; 8];
    let mut index = 0u8;
    for (k, t) in tsdf.iter_mut().enumerate() {
        let (kb, l) = cube_corner(local, k);
        let v = &map.block(blocks[kb]?).voxels[l];
        if v.weight == 0 {
            return None;
        }
        *t = v.tsdf;
        if v.tsdf < 0 {
            index |= 1 << k;
        }
    }
    if index == 0 || index == 255 {
        return None;
    }
    gradient_normal(&tsdf)
}

/// Unit TSDF gradient at a cube's centre from its corners' stored TSDF values, `None` when
/// flat. Each axis sums its 4 parallel edge differences in integers (|sum| < 2^18, so exact in
/// i32 and in f32); the scale, ¼ per edge and 1 / [`crate::map::TSDF_SCALE`], cancels in the
/// normalisation. Why: converting each corner and dividing it by the scale first cost 8
/// divisions a visit.
#[inline]
fn gradient_normal(tsdf: &[i16; 8]) -> Option<[f32; 3]> {
    // Corner k has offsets (k&1, k>>1&1, k>>2&1).
    let t = tsdf.map(i32::from);
    let g = [
        t[1] - t[0] + t[3] - t[2] + t[5] - t[4] + t[7] - t[6],
        t[2] - t[0] + t[3] - t[1] + t[6] - t[4] + t[7] - t[5],
        t[4] - t[0] + t[5] - t[1] + t[6] - t[2] + t[7] - t[3],
    ]
    .map(|c| c as f32);
    if g == [0.0; 3] {
        return None;
    }
    let len = libm::sqrtf(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
    Some([g[0] / len, g[1] / len, g[2] / len])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MapConfig;
    use crate::map::VOXELS_PER_BLOCK;
    use alloc::vec::Vec;

    #[test]
    fn block_candidates_match_the_per_voxel_cube_test() {
        // Block (0,0,0) with four of its +x/+y/+z neighbours (three missing), then with all
        // seven.
        let all: Vec<[i32; 3]> = (0..8).map(|k| [k & 1, k >> 1 & 1, k >> 2 & 1]).collect();
        let some = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]];
        let edge_hits = check_block_candidates(&some);
        assert_eq!(
            edge_hits, 0,
            "an edge cube needs a missing +xy, +xz or +yz block"
        );
        assert!(
            check_block_candidates(&all) > 0,
            "edge cubes reach those blocks"
        );
    }

    /// Checks [`candidate_rows`] and [`cube_normal`] against the per-voxel test on block
    /// (0,0,0) of a map holding the blocks `coords`; returns the candidates on the block's
    /// +x/+y/+z edges (two coordinates 7), whose cubes reach into the +xy, +xz, +yz or +xyz
    /// neighbour.
    fn check_block_candidates(coords: &[[i32; 3]]) -> usize {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 8,
        })
        .unwrap();
        // Pseudo-random weights (one in eight unobserved) and SDF signs.
        for &c in coords {
            map.find_or_allocate(c);
            let b = map.find_block(c).unwrap();
            for (i, v) in map.block_mut(b).voxels.iter_mut().enumerate() {
                let h = (i as u32 ^ (c[0] * 7 + c[1] * 3 + c[2]) as u32).wrapping_mul(2654435761);
                v.weight = u8::from(h >> 29 != 0);
                v.tsdf = if h & 0x100 != 0 { 500 } else { -500 };
            }
        }
        let mut blocks = [None; 8];
        for (k, b) in blocks.iter_mut().enumerate() {
            *b = map.find_block([(k & 1) as i32, (k >> 1 & 1) as i32, (k >> 2 & 1) as i32]);
        }
        // Written through `block_mut`, so the masks come from the voxels (integration's
        // upkeep of them is tested in integrate/).
        let corner_blocks: Corners = blocks.map(|b| b.map(|b| map.block(b)));
        let rows = candidate_rows(&blocks.map(|c| c.map_or(RowMasks::EMPTY, |i| map.row_masks(i))));
        let (mut hits, mut edge_hits) = (0, 0);
        for local in 0..VOXELS_PER_BLOCK {
            let bit = rows[local / BLOCK_SIDE] >> (local % BLOCK_SIDE) & 1 != 0;
            // Brute force: the 8 corners through the world index; a normal implies the bit.
            let [x, y, z] = Block::local_coords(local).map(|c| c as i32);
            let corners: Vec<_> = (0..8)
                .map(|k| map.voxel([x + (k & 1), y + (k >> 1 & 1), z + (k >> 2 & 1)]))
                .collect();
            let observed = corners.iter().all(|c| c.is_some_and(|v| v.weight != 0));
            let negative = corners
                .iter()
                .filter(|c| c.is_some_and(|v| v.tsdf < 0))
                .count();
            assert_eq!(bit, observed && negative % 8 != 0, "{local}");
            let reference = surface_cube(&map, &blocks, local);
            assert!(bit || reference.is_none());
            if bit {
                assert_eq!(cube_normal(&corner_blocks, local), reference, "{local}");
            }
            hits += usize::from(bit);
            let edge = [x, y, z].iter().filter(|&&c| c == 7).count() >= 2;
            edge_hits += usize::from(bit && edge);
        }
        assert!(hits > 20 && hits < 400, "{hits} candidates");
        edge_hits
    }

    #[test]
    fn the_integer_gradient_gives_the_plane_normal_at_any_slope_and_at_the_extremes() {
        // Corners of t = 1000 dx + 2000 dy − 500 dz − 700 (a plane, so every edge difference
        // of an axis is its slope): the normal is the slope vector over its length.
        let plane = |k: usize| {
            1000 * (k & 1) as i32 + 2000 * (k >> 1 & 1) as i32 - 500 * (k >> 2) as i32 - 700
        };
        let tsdf: [i16; 8] = core::array::from_fn(|k| plane(k) as i16);
        let n = gradient_normal(&tsdf).unwrap();
        let len = libm::sqrt(1000.0f64 * 1000.0 + 2000.0 * 2000.0 + 500.0 * 500.0);
        let expected = [1000.0 / len, 2000.0 / len, -500.0 / len];
        for (a, e) in n.iter().zip(expected) {
            assert!((*a as f64 - e).abs() < 1e-6, "{n:?} vs {expected:?}");
        }
        // The largest sums an i16 allows, and a cube with a crossing but no gradient.
        let extreme: [i16; 8] =
            core::array::from_fn(|k| if k & 1 == 0 { i16::MIN } else { i16::MAX });
        assert_eq!(gradient_normal(&extreme), Some([1.0, 0.0, 0.0]));
        let saddle: [i16; 8] = core::array::from_fn(|k| {
            if (k ^ k >> 1 ^ k >> 2) & 1 == 0 {
                5
            } else {
                -5
            }
        });
        assert_eq!(gradient_normal(&saddle), None);
    }
}
