//! The tracked surface voxels: a dense slot per on-surface voxel holding its index, normal and
//! the snapshot taken when it was last clustered, in one record per slot (stages read several
//! of them per visit, and a slot lies wherever the free list had room, so separate arrays cost
//! a cache miss each). A side table (one `u32` per map voxel,
//! allocated zeroed so only pages of used blocks are backed) maps a voxel to its slot in O(1);
//! a second one holds per block a bit per tracked voxel, so the block scan reads 64 bytes
//! instead of the block's 2 KB of slot entries to know which voxels to visit.

use crate::cpu::{prefetch, prefetch_at, PREFETCH_AHEAD};
use crate::error::{Error, Result};
use crate::map::{VoxelIndex, VoxelMap, BLOCK_SIDE, VOXELS_PER_BLOCK};
use crate::mem::{bytes, filled, reserved};
use crate::par::Disjoint;
use alloc::vec::Vec;

/// Slot status: free, on the surface, or left the surface this frame (released by clustering).
pub(crate) const FREE: u8 = 0;
pub(crate) const LIVE: u8 = 1;
pub(crate) const REMOVED: u8 = 2;

/// Snapshot normals are stored × this (i16): the change test and the supervoxel normal sums
/// (`stats.rs`) read them, so they keep 3e-5 of precision.
pub(crate) const NORMAL_SCALE: f32 = 32767.0;

/// A voxel's state when it was last clustered, for change detection.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Snapshot {
    /// Normal × [`NORMAL_SCALE`], rounded.
    pub normal_q: [i16; 3],
    pub tsdf: i16,
    pub rgb: [u8; 3],
    pub label: u8,
}

/// One slot's fields (44 bytes). The snapshot comes first: the block scan's drift test reads
/// only it, and prefetches its line.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C)]
struct SlotRecord {
    snapshot: Snapshot,
    index: VoxelIndex,
    normal: [f32; 3],
    /// Block index × [`VOXELS_PER_BLOCK`] + local index in the map.
    map_pos: u32,
    status: u8,
}

// The record's share of what `SupervoxelConfig::max_surface_voxels` documents per voxel.
const _: () = assert!(core::mem::size_of::<SlotRecord>() == 44);

/// Dense storage of on-surface voxels with a free list (lowest slots first).
pub struct SurfaceSet {
    slot_of_voxel: Vec<u32>,
    /// Per map block and (y, z) row of it, bit x: the voxel has a slot.
    tracked_rows: Vec<[u8; BLOCK_SIDE * BLOCK_SIDE]>,
    slots: Vec<SlotRecord>,
    free: Vec<u32>,
    live: usize,
}

impl SurfaceSet {
    /// Room for `capacity` surface voxels in a map of `map_blocks` blocks.
    pub fn new(capacity: usize, map_blocks: usize) -> Result<Self> {
        let table = map_blocks
            .checked_mul(VOXELS_PER_BLOCK)
            .filter(|&n| n <= u32::MAX as usize)
            .ok_or(Error::InvalidConfig("supervoxel.max_surface_voxels"))?;
        let mut free = reserved(capacity)?;
        free.extend((0..capacity as u32).rev());
        Ok(SurfaceSet {
            slot_of_voxel: filled(table, 0)?,
            tracked_rows: filled(map_blocks, [0; BLOCK_SIDE * BLOCK_SIDE])?,
            slots: filled(capacity, SlotRecord::default())?,
            free,
            live: 0,
        })
    }

    /// Bytes [`SurfaceSet::new`] allocates.
    pub fn memory_bytes(capacity: usize, map_blocks: usize) -> usize {
        bytes::<u32>(map_blocks.saturating_mul(VOXELS_PER_BLOCK))
            + bytes::<[u8; BLOCK_SIDE * BLOCK_SIDE]>(map_blocks)
            + bytes::<SlotRecord>(capacity)
            + bytes::<u32>(capacity)
    }

    /// Surface voxels currently tracked (including those released at the next clustering).
    pub fn len(&self) -> usize {
        self.live
    }

    /// True when no voxel is tracked.
    pub fn is_empty(&self) -> bool {
        self.live == 0
    }

    /// Slots available.
    pub fn capacity(&self) -> usize {
        self.slots.len()
    }

    /// Blocks of the map the set was built for (its tables cover blocks `0..map_blocks()`).
    pub fn map_blocks(&self) -> usize {
        self.tracked_rows.len()
    }

    /// Per (y, z) row of block `block`, bit x: the voxel is tracked (has a slot); all clear
    /// for a block beyond the set's map capacity.
    #[inline]
    pub(crate) fn tracked_rows(&self, block: u32) -> [u8; BLOCK_SIDE * BLOCK_SIDE] {
        self.tracked_rows
            .get(block as usize)
            .copied()
            .unwrap_or([0; BLOCK_SIDE * BLOCK_SIDE])
    }

    /// Asks the cache for `slot`'s record, which a pass over a list of slots will read a few
    /// items later (slots are scattered, so each record is a cache miss otherwise; a record
    /// that straddles two lines gets only its first).
    #[inline]
    pub(crate) fn prefetch_slot(&self, slot: u32) {
        prefetch_at(&self.slots, slot as usize);
    }

    /// Slot of the voxel at local index `local` of block `block`, if tracked.
    #[inline]
    pub fn slot_at(&self, block: u32, local: usize) -> Option<u32> {
        let s = *self
            .slot_of_voxel
            .get(block as usize * VOXELS_PER_BLOCK + local)?;
        s.checked_sub(1)
    }

    /// Asks the cache for the snapshots of block `block`'s tracked voxels (`tracked`, its
    /// [`Self::tracked_rows`]) before the block scan's visits read them. Why: a slot is wherever
    /// the free list had room when its voxel was first seen, so these loads took a third of
    /// `scan_block`'s perf samples (the room at 1 cm). (A snapshot that straddles two lines
    /// gets only its first.)
    #[inline]
    pub(crate) fn prefetch_snapshots(&self, block: u32, tracked: &[u8; BLOCK_SIDE * BLOCK_SIDE]) {
        for (row, &bits) in tracked.iter().enumerate() {
            let mut bits = bits;
            while bits != 0 {
                let x = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let slot = self.slot_at(block, row * BLOCK_SIDE + x);
                if let Some(record) = slot.and_then(|s| self.slots.get(s as usize)) {
                    prefetch(&record.snapshot);
                }
            }
        }
    }

    /// Slot of world voxel `v`, if tracked.
    #[inline]
    pub fn slot_of(&self, map: &VoxelMap, v: VoxelIndex) -> Option<u32> {
        let (b, l) = VoxelMap::split_voxel_index(v);
        self.slot_at(map.find_block(b)?, l)
    }

    /// World voxel index of `slot`.
    #[inline]
    pub fn voxel_index(&self, slot: u32) -> VoxelIndex {
        self.slots[slot as usize].index
    }

    /// Block index and local index of `slot`'s voxel in the map.
    #[inline]
    pub fn map_position(&self, slot: u32) -> (u32, usize) {
        let p = self.slots[slot as usize].map_pos;
        (
            p / VOXELS_PER_BLOCK as u32,
            (p % VOXELS_PER_BLOCK as u32) as usize,
        )
    }

    /// Unit normal (TSDF gradient, pointing to free space) from the last tracking that recorded
    /// a change of this voxel (its current one whenever clustering reads it).
    #[inline]
    pub fn normal(&self, slot: u32) -> [f32; 3] {
        self.slots[slot as usize].normal
    }

    #[inline]
    pub(crate) fn set_normal(&mut self, slot: u32, n: [f32; 3]) {
        self.slots[slot as usize].normal = n;
    }

    /// The snapshot of `slot`'s voxel taken when it was last clustered or changed.
    #[inline]
    pub(crate) fn snapshot(&self, slot: u32) -> &Snapshot {
        &self.slots[slot as usize].snapshot
    }

    #[inline]
    pub(crate) fn snapshot_mut(&mut self, slot: u32) -> &mut Snapshot {
        &mut self.slots[slot as usize].snapshot
    }

    #[inline]
    pub(crate) fn status(&self, slot: u32) -> u8 {
        self.slots[slot as usize].status
    }

    /// Tracks the voxel at (`block`, `local`) whose block has coordinates `coord`; `None` when
    /// the set is full.
    pub(crate) fn insert(&mut self, block: u32, coord: [i32; 3], local: usize) -> Option<u32> {
        let slot = self.free.pop()?;
        // The record the insert PREFETCH_AHEAD inserts from now will fill.
        if let Some(i) = self.free.len().checked_sub(PREFETCH_AHEAD) {
            self.prefetch_slot(self.free[i]);
        }
        let entries = BlockEntries::of(&mut self.slot_of_voxel, &mut self.tracked_rows, block);
        track(&mut self.slots[slot as usize], slot, coord, local, entries);
        self.live += 1;
        Some(slot)
    }

    /// Marks `slot` as having left the surface; [`SurfaceSet::release`] frees it later.
    pub(crate) fn mark_removed(&mut self, slot: u32) {
        let record = &mut self.slots[slot as usize];
        let block = record.map_pos / VOXELS_PER_BLOCK as u32;
        untrack(
            record,
            BlockEntries::of(&mut self.slot_of_voxel, &mut self.tracked_rows, block),
        );
    }

    /// The free list in pop order from its end (the next insert takes the last entry) and a
    /// [`SurfaceWriter`] for a parallel pass of inserts that take slots off that end; the
    /// pass ends with [`SurfaceSet::commit_inserts`].
    pub(crate) fn parallel_inserts(&mut self) -> (&[u32], SurfaceWriter<'_>) {
        let writer = SurfaceWriter {
            slots: Disjoint::new(&mut self.slots),
            slot_of_voxel: Disjoint::new(self.slot_of_voxel.as_chunks_mut().0),
            tracked_rows: Disjoint::new(&mut self.tracked_rows),
        };
        (&self.free, writer)
    }

    /// Takes the `n` slots a [`SurfaceSet::parallel_inserts`] pass tracked off the free list.
    pub(crate) fn commit_inserts(&mut self, n: usize) {
        self.free.truncate(self.free.len() - n);
        self.live += n;
    }

    /// Frees a removed slot.
    pub(crate) fn release(&mut self, slot: u32) {
        let record = &mut self.slots[slot as usize];
        if record.status == REMOVED {
            record.status = FREE;
            self.free.push(slot);
            self.live -= 1;
        }
    }
}

/// What tracking or removing a voxel writes besides its slot's record: its block's entries in
/// the voxel → slot table and the block's tracked-row bits.
struct BlockEntries<'t> {
    block: u32,
    slot_of_voxel: &'t mut [u32; VOXELS_PER_BLOCK],
    tracked_rows: &'t mut [u8; BLOCK_SIDE * BLOCK_SIDE],
}

impl<'t> BlockEntries<'t> {
    /// Block `block`'s entries of the two tables.
    fn of(
        slot_of_voxel: &'t mut [u32],
        tracked_rows: &'t mut [[u8; BLOCK_SIDE * BLOCK_SIDE]],
        block: u32,
    ) -> Self {
        let b = block as usize;
        BlockEntries {
            block,
            slot_of_voxel: &mut slot_of_voxel.as_chunks_mut().0[b],
            tracked_rows: &mut tracked_rows[b],
        }
    }
}

/// Makes free slot `slot`'s `record` the record of the voxel at local index `local` of the
/// entries' block, whose coordinates are `coord`.
fn track(
    record: &mut SlotRecord,
    slot: u32,
    coord: [i32; 3],
    local: usize,
    entries: BlockEntries<'_>,
) {
    let s = BLOCK_SIDE as i32;
    let [x, y, z] = crate::map::Block::local_coords(local);
    record.index = [
        coord[0] * s + x as i32,
        coord[1] * s + y as i32,
        coord[2] * s + z as i32,
    ];
    record.map_pos = (entries.block as usize * VOXELS_PER_BLOCK + local) as u32;
    record.status = LIVE;
    record.snapshot = Snapshot::default();
    entries.slot_of_voxel[local] = slot + 1;
    entries.tracked_rows[local / BLOCK_SIDE] |= 1 << (local % BLOCK_SIDE);
}

/// Marks tracked `record` as having left the surface (see [`SurfaceSet::mark_removed`]);
/// `entries` are its voxel's block's.
fn untrack(record: &mut SlotRecord, entries: BlockEntries<'_>) {
    record.status = REMOVED;
    let p = record.map_pos as usize;
    assert_eq!(p / VOXELS_PER_BLOCK, entries.block as usize);
    let local = p % VOXELS_PER_BLOCK;
    entries.slot_of_voxel[local] = 0;
    entries.tracked_rows[local / BLOCK_SIDE] &= !(1 << (local % BLOCK_SIDE));
}

/// A [`SurfaceSet`]'s records and tables shared by tracking's parallel pass, where each task
/// claims its own block's table entries and the records of that block's changed voxels and of
/// the free slots it was given; meanwhile the free list is only read and nothing else reads
/// the records or tables.
pub(crate) struct SurfaceWriter<'a> {
    slots: Disjoint<'a, SlotRecord>,
    /// The voxel → slot table by block.
    slot_of_voxel: Disjoint<'a, [u32; VOXELS_PER_BLOCK]>,
    tracked_rows: Disjoint<'a, [u8; BLOCK_SIDE * BLOCK_SIDE]>,
}

impl SurfaceWriter<'_> {
    /// Claims block `block`'s table entries, for the changes of its voxels.
    ///
    /// # Safety
    /// No other task may claim `block` from this writer.
    ///
    /// # Panics
    /// When `block` lies beyond the set's map capacity.
    pub(crate) unsafe fn block(&self, block: u32) -> BlockClaim<'_> {
        let b = block as usize;
        // SAFETY: block `b`'s entries are this task's alone (the caller's contract).
        let (slot_of_voxel, tracked_rows) =
            unsafe { (self.slot_of_voxel.get_mut(b), self.tracked_rows.get_mut(b)) };
        BlockClaim {
            slots: &self.slots,
            block,
            slot_of_voxel,
            tracked_rows,
        }
    }

    /// Asks the cache for `slot`'s record (see [`SurfaceSet::prefetch_slot`]).
    #[inline]
    pub(crate) fn prefetch_slot(&self, slot: u32) {
        let s = slot as usize;
        if s < self.slots.len() {
            crate::cpu::prefetch_ptr(self.slots.raw_range(s..s + 1));
        }
    }
}

/// One block's claim on a [`SurfaceWriter`]: its table entries, and the records of its voxels.
pub(crate) struct BlockClaim<'w> {
    slots: &'w Disjoint<'w, SlotRecord>,
    block: u32,
    slot_of_voxel: &'w mut [u32; VOXELS_PER_BLOCK],
    tracked_rows: &'w mut [u8; BLOCK_SIDE * BLOCK_SIDE],
}

impl BlockClaim<'_> {
    /// Records one change of the block's voxel at local index `local` in `slot`: makes it the
    /// voxel's record first if `new_in` gives the block's coordinates (a free slot), sets its
    /// normal if given, and marks it removed if `removed`.
    ///
    /// # Safety
    /// No other task or call may claim `slot` from this writer: it is a free slot given to
    /// this task, or the slot of one of the block's voxels, each changed once.
    #[inline]
    pub(crate) unsafe fn record_change(
        &mut self,
        slot: u32,
        local: usize,
        new_in: Option<[i32; 3]>,
        normal: Option<[f32; 3]>,
        removed: bool,
    ) {
        // SAFETY: `slot` is claimed once, here (the caller's contract).
        let record = unsafe { self.slots.get_mut(slot as usize) };
        if let Some(coord) = new_in {
            track(record, slot, coord, local, self.entries());
        }
        if let Some(n) = normal {
            record.normal = n;
        }
        if removed {
            untrack(record, self.entries());
        }
    }

    fn entries(&mut self) -> BlockEntries<'_> {
        BlockEntries {
            block: self.block,
            slot_of_voxel: self.slot_of_voxel,
            tracked_rows: self.tracked_rows,
        }
    }
}
