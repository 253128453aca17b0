//! The voxel map: a fixed-capacity arena of 8³ blocks addressed through a block hash.
//!
//! Capacity policy: the arena holds `MapConfig::max_blocks` blocks, fixed at construction. When
//! it is full, requests for new blocks are refused (the caller counts them in its report) and
//! everything already in the map stays as it is, unless eviction (`crate::evict`) frees blocks
//! far from the camera first. A freed arena index keeps its last coordinates and all-zero
//! voxels until a new block reuses it, so loops over the arena see it as an empty block.
//! Nothing here panics on input data.

mod hash;
mod masks;
mod voxel;

pub use hash::{spatial_hash, BlockHash};
pub use masks::{RowMasks, ROWS_PER_BLOCK};
pub use voxel::{Block, Voxel, BLOCK_SIDE, FLAG_LABEL_VOTED, TSDF_SCALE, VOXELS_PER_BLOCK};

use crate::config::MapConfig;
use crate::error::{Error, Result};
use crate::par::Disjoint;
use alloc::alloc::{alloc_zeroed, dealloc, Layout};
use alloc::vec::Vec;
use core::ptr::NonNull;

/// Integer coordinates of a block: it holds voxel indices `8 * coord .. 8 * coord + 7`.
pub type BlockCoord = [i32; 3];

/// Integer world index of a voxel; it samples the TSDF at `index * voxel_size_m`.
pub type VoxelIndex = [i32; 3];

/// Outcome of asking the map for a block that may not exist yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BlockSlot {
    /// The block was already in the map.
    Existing(u32),
    /// The block was allocated now (all voxels unobserved).
    Allocated(u32),
    /// The arena is full; the block was refused.
    Refused,
}

/// Hashed voxel-block map with a fixed-capacity, zero-initialised block arena.
pub struct VoxelMap {
    voxel_size_m: f32,
    hash: BlockHash,
    arena: ZeroedArray<Block>,
    /// Per block: its [`RowMasks`], kept by integration, and whether they are stale (the
    /// voxels were written through a public `&mut` path since; then they are recomputed).
    masks: ZeroedArray<RowMasks>,
    masks_stale: ZeroedArray<bool>,
    coords: Vec<BlockCoord>,
    /// Per block: edits that surface tracking must not wait for ([`VoxelMap::block_edits`]).
    edits: ZeroedArray<u32>,
    /// Per block: its 3×3×3 neighbourhood of blocks ([`NearBlocks`]), linked both ways when a
    /// block is allocated and unlinked when it is freed.
    near: ZeroedArray<NearBlocks>,
    /// Freed arena indices, reused (last freed first) before the arena grows.
    free: Vec<u32>,
}

/// The arena indices of the blocks at offsets {−1, 0, 1}³ around one block, at
/// [`NearBlocks::slot`]. Why: the block scan and the adjacency graph reach neighbour blocks for
/// every touched block and every voxel on a block face; a hash look-up is a probe into a table
/// far larger than the cache, about a fifth of the block scan's perf samples (7-Scenes, 1 cm).
#[derive(Debug, Clone, Copy)]
pub struct NearBlocks([u32; 27]);

impl NearBlocks {
    /// Position of block offset `o` (each −1, 0 or 1) in the array: its centre, 13, is the
    /// block itself.
    #[inline]
    pub const fn slot(o: [i32; 3]) -> usize {
        debug_assert!(o[0].abs() <= 1 && o[1].abs() <= 1 && o[2].abs() <= 1);
        ((o[0] + 1) + 3 * (o[1] + 1) + 9 * (o[2] + 1)) as usize
    }

    /// The block offset at slot `k` (< 27): the inverse of [`NearBlocks::slot`].
    #[inline]
    pub const fn offset(k: usize) -> [i32; 3] {
        [
            (k % 3) as i32 - 1,
            (k / 3 % 3) as i32 - 1,
            (k / 9) as i32 - 1,
        ]
    }

    /// The block at slot `k` (< 27), if allocated. (Stored as index + 1, so the zeroed
    /// table reads as no neighbours.)
    #[inline]
    pub fn get(&self, k: usize) -> Option<u32> {
        self.0[k].checked_sub(1)
    }
}

impl VoxelMap {
    /// Allocates the arena (zeroed: pages are only backed by memory once a block is used) and the
    /// hash, all fallibly: a capacity the allocator cannot give is `OutOfMemory`, never an abort.
    /// This is the only allocation the map ever makes.
    pub fn new(config: &MapConfig) -> Result<Self> {
        config.validate()?;
        let n = config.max_blocks as usize;
        // The largest piece first, so an impossible capacity fails before anything is held.
        let arena = ZeroedArray::new(n)?;
        let coords = crate::mem::reserved(n)?;
        Ok(VoxelMap {
            voxel_size_m: config.voxel_size_m,
            hash: BlockHash::new(config.max_blocks)?,
            arena,
            masks: ZeroedArray::new(n)?,
            masks_stale: ZeroedArray::new(n)?,
            coords,
            edits: ZeroedArray::new(n)?,
            near: ZeroedArray::new(n)?,
            free: crate::mem::reserved(n)?,
        })
    }

    /// Bytes [`VoxelMap::new`] allocates for `config` (the arena's pages are backed only
    /// once blocks are used, but a budget must assume they all will be).
    pub fn memory_bytes(config: &MapConfig) -> usize {
        use crate::mem::bytes;
        let n = config.max_blocks as usize;
        bytes::<Block>(n)
            + BlockHash::memory_bytes(config.max_blocks)
            + bytes::<RowMasks>(n)
            + bytes::<bool>(n)
            + bytes::<BlockCoord>(n)
            + 2 * bytes::<u32>(n)
            + bytes::<NearBlocks>(n)
    }

    /// Voxel edge length, metres.
    #[inline]
    pub fn voxel_size_m(&self) -> f32 {
        self.voxel_size_m
    }

    /// Block edge length, metres.
    #[inline]
    pub fn block_size_m(&self) -> f32 {
        self.voxel_size_m * BLOCK_SIDE as f32
    }

    /// Arena indices in use or freed since: loops over the blocks run over `0..block_count()`
    /// (a freed index holds an empty block, see the module doc).
    #[inline]
    pub fn block_count(&self) -> usize {
        self.coords.len()
    }

    /// Blocks in the map: [`VoxelMap::block_count`] less the freed indices.
    #[inline]
    pub fn live_block_count(&self) -> usize {
        self.coords.len() - self.free.len()
    }

    /// Whether arena index `index` holds a block (it is below `block_count()` and not freed).
    #[inline]
    pub fn is_live(&self, index: u32) -> bool {
        (index as usize) < self.coords.len()
            && self.hash.find(self.coords[index as usize]) == Some(index)
    }

    /// Blocks the arena can hold.
    #[inline]
    pub fn capacity(&self) -> usize {
        self.arena.len
    }

    /// Arena index of the block at `coord`.
    #[inline]
    pub fn find_block(&self, coord: BlockCoord) -> Option<u32> {
        self.hash.find(coord)
    }

    /// The block at arena index `index` (`index < block_count()`).
    #[inline]
    pub fn block(&self, index: u32) -> &Block {
        &self.arena.as_slice()[..self.coords.len()][index as usize]
    }

    /// Mutable access to the block at arena index `index`. Its [`RowMasks`] are recomputed
    /// from the voxels from now on (the caller may write any field), until integration next
    /// updates the block. Counts as an edit of the block and of its −x/−y/−z neighbours, whose
    /// marching cubes reach into it ([`VoxelMap::block_edits`]).
    #[inline]
    pub fn block_mut(&mut self, index: u32) -> &mut Block {
        let n = self.coords.len();
        self.masks_stale.as_mut_slice()[..n][index as usize] = true;
        for i in self.cube_blocks(index, -1).into_iter().flatten() {
            self.note_edit(i);
        }
        self.block_mut_keep_masks(index)
    }

    /// The blocks at `coord(index) + toward · (dx, dy, dz)` for (dx, dy, dz) in {0,1}³, at
    /// index dx + 2 dy + 4 dz (0: `index` itself), from [`NearBlocks`]; `None` where absent.
    /// `toward` +1: the blocks the marching cubes of block `index` reach into; −1: the blocks
    /// whose cubes reach into it.
    #[inline]
    pub(crate) fn cube_blocks(&self, index: u32, toward: i32) -> [Option<u32>; 8] {
        let near = self.near_blocks(index);
        core::array::from_fn(|k| {
            let d = [k & 1, (k >> 1) & 1, (k >> 2) & 1].map(|d| toward * d as i32);
            near.get(NearBlocks::slot(d))
        })
    }

    /// The blocks around block `index` (`index < block_count()`), without a hash look-up.
    #[inline]
    pub fn near_blocks(&self, index: u32) -> &NearBlocks {
        &self.near.as_slice()[..self.coords.len()][index as usize]
    }

    /// How many times block `index` (`index < block_count()`) was edited other than by
    /// integration: by label fusion relabelling one of its voxels, or through the public `&mut`
    /// paths ([`VoxelMap::block_mut`], [`VoxelMap::blocks_mut`], [`VoxelMap::voxel_mut`]) on
    /// it or on a +x/+y/+z neighbour its marching cubes reach into; wrapping. Writes of
    /// supervoxel ids, output labels and flags by the later stages are not counted. Why:
    /// surface tracking tests most tracked voxels only every few scans, for integration's
    /// gradual drift; a block edited since its last scan, where any voxel may have changed at
    /// once, gets all of its tracked voxels tested.
    #[inline]
    pub fn block_edits(&self, index: u32) -> u32 {
        self.edits.as_slice()[..self.coords.len()][index as usize]
    }

    /// Counts an edit of block `index` (see [`VoxelMap::block_edits`]).
    #[inline]
    pub(crate) fn note_edit(&mut self, index: u32) {
        let n = self.coords.len();
        let e = &mut self.edits.as_mut_slice()[..n][index as usize];
        *e = e.wrapping_add(1);
    }

    /// Which voxels of block `index` (`index < block_count()`) are observed and which
    /// negative.
    #[inline]
    pub fn row_masks(&self, index: u32) -> RowMasks {
        let i = index as usize;
        let n = self.coords.len();
        if self.masks_stale.as_slice()[..n][i] {
            RowMasks::of(&self.block(index).voxels)
        } else {
            self.masks.as_slice()[..n][i]
        }
    }

    /// [`VoxelMap::block_mut`] for stages that write neither `tsdf` nor `weight` (labels,
    /// supervoxel ids, flags), so the block's [`RowMasks`] stay valid.
    #[inline]
    pub(crate) fn block_mut_keep_masks(&mut self, index: u32) -> &mut Block {
        let n = self.coords.len();
        &mut self.arena.as_mut_slice()[..n][index as usize]
    }

    /// Coordinates of the block at arena index `index`.
    #[inline]
    pub fn block_coord(&self, index: u32) -> BlockCoord {
        self.coords[index as usize]
    }

    /// Coordinates of every block in use, in arena (allocation) order.
    #[inline]
    pub fn block_coords(&self) -> &[BlockCoord] {
        &self.coords
    }

    /// The blocks in use, in arena order (index `i` has coordinates `block_coords()[i]`).
    #[inline]
    pub fn blocks(&self) -> &[Block] {
        &self.arena.as_slice()[..self.coords.len()]
    }

    /// Mutable blocks in use, in arena order (their [`RowMasks`] are then recomputed from the
    /// voxels, and it counts as an edit, as for [`VoxelMap::block_mut`]).
    #[inline]
    pub fn blocks_mut(&mut self) -> &mut [Block] {
        let n = self.coords.len();
        self.masks_stale.as_mut_slice()[..n].fill(true);
        let edits = &mut self.edits.as_mut_slice()[..n];
        edits.iter_mut().for_each(|e| *e = e.wrapping_add(1));
        &mut self.arena.as_mut_slice()[..n]
    }

    /// Finds the block at `coord` or allocates it (all voxels unobserved, at a freed index
    /// first); refuses when the arena is full.
    #[inline]
    pub fn find_or_allocate(&mut self, coord: BlockCoord) -> BlockSlot {
        match self.hash.find_or_slot(coord) {
            Ok(index) => BlockSlot::Existing(index),
            Err(slot) => {
                let index = if let Some(index) = self.free.pop() {
                    self.coords[index as usize] = coord;
                    index
                } else if self.coords.len() < self.arena.len {
                    self.coords.push(coord);
                    self.coords.len() as u32 - 1
                } else {
                    return BlockSlot::Refused;
                };
                self.hash.fill_slot(slot, coord, index);
                self.link_near_blocks(index, coord);
                BlockSlot::Allocated(index)
            }
        }
    }

    /// Removes block `index` from the map: zeroes its voxels, takes it out of the hash and its
    /// neighbours' [`NearBlocks`], and keeps the index for the next allocation. Counts as an
    /// edit of the −x/−y/−z neighbours whose marching cubes reached into it. A freed or
    /// out-of-range index is left alone.
    pub fn free_block(&mut self, index: u32) {
        if !self.is_live(index) {
            return;
        }
        let i = index as usize;
        for j in self.cube_blocks(index, -1).into_iter().flatten() {
            self.note_edit(j);
        }
        let near = self.near.as_mut_slice();
        let links = near[i].0;
        for (k, &j) in links.iter().enumerate() {
            if let Some(j) = j.checked_sub(1).filter(|&j| j != index) {
                near[j as usize].0[26 - k] = 0;
            }
        }
        near[i] = NearBlocks([0; 27]);
        self.hash.remove(self.coords[i]);
        self.arena.as_mut_slice()[i].voxels.fill(Voxel::default());
        self.masks.as_mut_slice()[i] = RowMasks::of(&self.arena.as_slice()[i].voxels);
        self.masks_stale.as_mut_slice()[i] = false;
        self.note_edit(index);
        self.free.push(index);
    }

    /// Enters the new block `index` at `coord` in its own and its allocated neighbours'
    /// [`NearBlocks`] (26 look-ups, once per block).
    fn link_near_blocks(&mut self, index: u32, coord: BlockCoord) {
        let near = self.near.as_mut_slice();
        near[index as usize].0[13] = index + 1;
        for k in (0..27).filter(|&k| k != 13) {
            let o = NearBlocks::offset(k);
            // Wrapping, as the hash's arithmetic is: no coordinate makes this panic.
            let at = [0, 1, 2].map(|a| coord[a].wrapping_add(o[a]));
            if let Some(j) = self.hash.find(at) {
                near[index as usize].0[k] = j + 1;
                // The offset back from j is −o, at slot 26 − k.
                near[j as usize].0[26 - k] = index + 1;
            }
        }
    }

    /// Block coordinates and local linear index of a voxel index.
    #[inline]
    pub fn split_voxel_index(v: VoxelIndex) -> (BlockCoord, usize) {
        let b = [v[0] >> 3, v[1] >> 3, v[2] >> 3];
        let l = Block::local_index(
            (v[0] & 7) as usize,
            (v[1] & 7) as usize,
            (v[2] & 7) as usize,
        );
        (b, l)
    }

    /// The voxel at a world voxel index, if its block exists.
    #[inline]
    pub fn voxel(&self, v: VoxelIndex) -> Option<&Voxel> {
        let (b, l) = Self::split_voxel_index(v);
        self.find_block(b).map(|i| &self.block(i).voxels[l])
    }

    /// Mutable voxel at a world voxel index, if its block exists (through
    /// [`VoxelMap::block_mut`]).
    #[inline]
    pub fn voxel_mut(&mut self, v: VoxelIndex) -> Option<&mut Voxel> {
        let (b, l) = Self::split_voxel_index(v);
        let i = self.find_block(b)?;
        Some(&mut self.block_mut(i).voxels[l])
    }

    /// World position (metres) at which voxel `v` samples the TSDF.
    #[inline]
    pub fn voxel_position_m(&self, v: VoxelIndex) -> [f32; 3] {
        let s = self.voxel_size_m;
        [v[0] as f32 * s, v[1] as f32 * s, v[2] as f32 * s]
    }

    /// The blocks and their masks shared for parallel writes of distinct blocks, with the
    /// block coordinates (still readable meanwhile).
    #[inline]
    pub(crate) fn parallel_blocks(&mut self) -> (BlockWriter<'_>, &[BlockCoord]) {
        let n = self.coords.len();
        let writer = BlockWriter {
            blocks: Disjoint::new(&mut self.arena.as_mut_slice()[..n]),
            masks: Disjoint::new(&mut self.masks.as_mut_slice()[..n]),
            stale: Disjoint::new(&mut self.masks_stale.as_mut_slice()[..n]),
        };
        (writer, &self.coords)
    }

    /// FNV-1a hash of every block coordinate and voxel byte in arena order: equal maps give equal
    /// hashes, so tests can compare runs and thread counts cheaply.
    pub fn content_hash(&self) -> u64 {
        let mut h = Fnv1a::new();
        for (c, b) in self.coords.iter().zip(self.blocks()) {
            for v in c {
                h.write(&v.to_le_bytes());
            }
            for v in &b.voxels {
                h.write(&v.supervoxel.to_le_bytes());
                h.write(&v.tsdf.to_le_bytes());
                h.write(&v.label_confidence.to_le_bytes());
                h.write(&[
                    v.weight,
                    v.colour_weight,
                    v.rgb[0],
                    v.rgb[1],
                    v.rgb[2],
                    v.label,
                    v.flags,
                    v.output_label,
                ]);
            }
        }
        h.finish()
    }
}

/// The blocks in use and their masks, for parallel tasks that each write distinct blocks.
pub(crate) struct BlockWriter<'a> {
    blocks: Disjoint<'a, Block>,
    masks: Disjoint<'a, RowMasks>,
    stale: Disjoint<'a, bool>,
}

impl BlockWriter<'_> {
    /// Mutable block at `index` and its row masks, made current first if they were stale
    /// (the caller keeps them current as it writes voxels).
    ///
    /// # Safety
    /// No other reference to block `index` from this writer may be live: each task claims its
    /// own blocks, once (debug builds check, see [`Disjoint`]).
    ///
    /// # Panics
    /// When `index` is not below the block count.
    #[inline]
    #[allow(clippy::mut_from_ref)]
    pub(crate) unsafe fn block_mut(&self, index: u32) -> (&mut Block, &mut RowMasks) {
        let i = index as usize;
        // SAFETY: this task alone claims index i of the three arrays (the caller's contract).
        let (block, masks, stale) = unsafe {
            (
                self.blocks.get_mut(i),
                self.masks.get_mut(i),
                self.stale.get_mut(i),
            )
        };
        if *stale {
            *masks = RowMasks::of(&block.voxels);
            *stale = false;
        }
        (block, masks)
    }
}

/// Zero-initialised storage allocated once. `alloc_zeroed` lets the OS back pages lazily, so
/// a large capacity costs memory only for the entries actually used.
struct ZeroedArray<T: Zeroable> {
    ptr: NonNull<T>,
    len: usize,
}

/// Types whose all-zero bytes are a valid value (integers, bools and arrays of them).
///
/// # Safety
/// An all-zero bit pattern must be a valid `Self`.
unsafe trait Zeroable {}
// SAFETY: every field of a block's voxels is an integer or an array of integers.
unsafe impl Zeroable for Block {}
// SAFETY: row masks are arrays of integers.
unsafe impl Zeroable for RowMasks {}
// SAFETY: all-zero is `false`.
unsafe impl Zeroable for bool {}
// SAFETY: all-zero is 0.
unsafe impl Zeroable for u32 {}
// SAFETY: an array of integers (all-zero reads as no neighbours).
unsafe impl Zeroable for NearBlocks {}

// SAFETY: ZeroedArray owns its allocation like a Box<[T]>, so it may move to another thread
// when `T` may.
unsafe impl<T: Zeroable + Send> Send for ZeroedArray<T> {}
// SAFETY: as a Box<[T]>, shared access hands out only `&T`, so sharing needs `T: Sync`.
unsafe impl<T: Zeroable + Sync> Sync for ZeroedArray<T> {}

impl<T: Zeroable> ZeroedArray<T> {
    fn new(len: usize) -> Result<Self> {
        let layout = Layout::array::<T>(len).map_err(|_| Error::InvalidConfig("map.max_blocks"))?;
        // SAFETY: layout has non-zero size (len > 0 checked by the caller, T is not zero-sized);
        // an all-zero T is a valid value (`Zeroable`).
        let raw = unsafe { alloc_zeroed(layout) } as *mut T;
        let ptr = NonNull::new(raw).ok_or(Error::OutOfMemory)?;
        Ok(ZeroedArray { ptr, len })
    }

    fn as_slice(&self) -> &[T] {
        // SAFETY: ptr is valid for len initialised (zeroed) values for the array's lifetime.
        unsafe { core::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }

    fn as_mut_slice(&mut self) -> &mut [T] {
        // SAFETY: as above, and &mut self guarantees exclusive access.
        unsafe { core::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: Zeroable> Drop for ZeroedArray<T> {
    fn drop(&mut self) {
        if let Ok(layout) = Layout::array::<T>(self.len) {
            // SAFETY: allocated in new with this layout.
            unsafe { dealloc(self.ptr.as_ptr() as *mut u8, layout) }
        }
    }
}

/// 64-bit FNV-1a, enough to fingerprint map contents in tests.
struct Fnv1a(u64);

impl Fnv1a {
    fn new() -> Self {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The largest capacity `Config::validate` allows asks for a 2 TiB arena and an 8 GiB
    /// hash: a typed error where the allocator refuses, never an abort; where it grants the
    /// (lazily backed) memory, a working map.
    #[test]
    fn the_largest_capacity_is_an_error_or_a_map_never_an_abort() {
        let config = MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 1 << 28,
        };
        match VoxelMap::new(&config) {
            Err(e) => assert_eq!(e, Error::OutOfMemory),
            Ok(map) => assert_eq!(map.capacity(), 1 << 28),
        }
        let hash = BlockHash::new(1 << 28);
        assert!(matches!(&hash, Ok(h) if h.slot_count() == 1 << 29) || hash.is_err());
    }

    #[test]
    fn the_zeroed_hash_finds_what_it_holds() {
        let mut hash = BlockHash::new(4).unwrap();
        assert_eq!(hash.slot_count(), 16);
        for (block, coord) in [[0, 0, 0], [-1, 2, 3], [7, -7, 0]].into_iter().enumerate() {
            assert_eq!(hash.find(coord), None);
            let slot = hash.find_or_slot(coord).unwrap_err();
            hash.fill_slot(slot, coord, block as u32);
        }
        assert_eq!(hash.find([0, 0, 0]), Some(0));
        assert_eq!(hash.find([-1, 2, 3]), Some(1));
        assert_eq!(hash.find_or_slot([7, -7, 0]), Ok(2));
        assert_eq!(hash.find([1, 1, 1]), None);
    }

    #[test]
    fn near_blocks_agree_with_the_hash_in_any_allocation_order_and_when_full() {
        // Two thirds of the 5×5×5 blocks around the origin (negative coordinates too), in a
        // scrambled order; the arena holds all but the last four, which are refused.
        let cube: Vec<BlockCoord> = (0..125)
            .map(|i: i32| [i % 5 - 2, i / 5 % 5 - 2, i / 25 - 2])
            .filter(|c| !spatial_hash(*c).is_multiple_of(3))
            .collect();
        let n = cube.len();
        // A permutation while 37 does not divide n (37 is prime).
        assert!(!n.is_multiple_of(37));
        let order: Vec<BlockCoord> = (0..n).map(|i| cube[i * 37 % n]).collect();
        let capacity = n - 4;
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: capacity as u32,
        })
        .unwrap();
        for (i, &c) in order.iter().enumerate() {
            let slot = map.find_or_allocate(c);
            assert_eq!(slot == BlockSlot::Refused, i >= capacity, "{i}");
        }
        let mut linked = 0;
        for b in 0..map.block_count() as u32 {
            let c = map.block_coord(b);
            let near = map.near_blocks(b);
            for k in 0..27 {
                let o = NearBlocks::offset(k);
                assert_eq!(NearBlocks::slot(o), k);
                let at = [c[0] + o[0], c[1] + o[1], c[2] + o[2]];
                assert_eq!(near.get(k), map.find_block(at), "block {c:?} offset {o:?}");
                linked += usize::from(k != 13 && near.get(k).is_some());
            }
        }
        // Every pair of allocated blocks within one step per axis, seen from both ends.
        let kept = &order[..capacity];
        let near =
            |a: &BlockCoord, b: &BlockCoord| a != b && (0..3).all(|i| (a[i] - b[i]).abs() <= 1);
        let pairs: usize = kept
            .iter()
            .map(|a| kept.iter().filter(|b| near(a, b)).count())
            .sum();
        assert!(pairs > 500, "{pairs}");
        assert_eq!(linked, pairs);
    }

    /// Near blocks agree with the hash for every live block of `map`.
    fn check_near_blocks(map: &VoxelMap) {
        for b in (0..map.block_count() as u32).filter(|&b| map.is_live(b)) {
            let c = map.block_coord(b);
            for k in 0..27 {
                let o = NearBlocks::offset(k);
                let at = [c[0] + o[0], c[1] + o[1], c[2] + o[2]];
                assert_eq!(map.near_blocks(b).get(k), map.find_block(at), "{c:?} {o:?}");
            }
        }
    }

    #[test]
    fn freed_blocks_leave_the_hash_and_their_neighbours_and_their_indices_are_reused() {
        // A 6×6×6 cube in a small table (probe runs collide often), half of it freed in a
        // scrambled order, then a different set allocated into the freed indices.
        let cube: Vec<BlockCoord> = (0..216)
            .map(|i: i32| [i % 6 - 3, i / 6 % 6 - 3, i / 36 - 3])
            .collect();
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 216,
        })
        .unwrap();
        for &c in &cube {
            assert!(matches!(map.find_or_allocate(c), BlockSlot::Allocated(_)));
            let i = map.find_block(c).unwrap();
            map.block_mut(i).voxels[5].weight = 3;
        }
        assert_eq!(map.find_or_allocate([9, 9, 9]), BlockSlot::Refused);
        let freed: Vec<BlockCoord> = (0..108).map(|i| cube[i * 41 % 216]).collect();
        let mut freed_indices = vec![];
        for &c in &freed {
            let i = map.find_block(c).unwrap();
            freed_indices.push(i);
            map.free_block(i);
            assert!(!map.is_live(i));
            assert!(map.block(i).voxels.iter().all(|v| *v == Voxel::default()));
            assert_eq!(map.row_masks(i), RowMasks::of(&map.block(i).voxels));
            map.free_block(i);
        }
        assert_eq!(map.live_block_count(), 108);
        for &c in &cube {
            let kept = !freed.contains(&c);
            assert_eq!(map.find_block(c).is_some(), kept, "{c:?}");
            if let Some(i) = map.find_block(c) {
                assert_eq!(map.block(i).voxels[5].weight, 3);
            }
        }
        check_near_blocks(&map);
        // New blocks take the freed indices, last freed first, and link to the kept ones.
        let reused = map.find_or_allocate([3, 0, 0]);
        assert_eq!(reused, BlockSlot::Allocated(freed_indices[107]));
        for x in 4..110 {
            assert!(matches!(
                map.find_or_allocate([x, 0, 0]),
                BlockSlot::Allocated(_)
            ));
        }
        assert_eq!(map.block_count(), 216);
        assert_eq!(map.live_block_count(), 215);
        check_near_blocks(&map);
        assert!(
            map.blocks()
                .iter()
                .filter(|b| b.voxels[5].weight == 3)
                .count()
                == 108
        );
    }
}
