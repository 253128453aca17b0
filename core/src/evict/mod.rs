//! Bounded memory by eviction: when the map holds more than `high_water` of its capacity,
//! blocks farther than `keep_radius_m` from the camera, least recently touched first, are
//! written to a [`BlockStore`] with everything the map holds for them (`record.rs`) and freed;
//! a block a later frame reaches is read back where integration would allocate it, so it
//! resumes exactly where it left. Supervoxel members in an evicted block leave their
//! supervoxels as voxels that leave the surface do (a supervoxel left empty is retired); the
//! committed labels stay in the voxels and travel with them. Deterministic (victims in a fixed
//! order) and allocation-free apart from the store's own I/O.

mod record;
mod store;

pub use record::{decode_block, encode_block, max_record_bytes, RecordBuffers, RECORD_FORMAT};
pub use store::{BlockStore, MemoryStore};

use crate::error::{Error, Result};
use crate::labels::bayes::SemanticArena;
use crate::map::{BlockCoord, VoxelMap};
use crate::mem::{bytes, filled, reserved};
use alloc::boxed::Box;
use alloc::vec::Vec;

/// When and what to evict.
#[derive(Debug, Clone, PartialEq)]
pub struct EvictionConfig {
    /// Eviction starts when the map holds more than this fraction of `map.max_blocks`.
    /// Default 0.85: the rest is room for the new blocks of the next frames.
    pub high_water: f32,
    /// Eviction frees blocks until the map holds this fraction. Default 0.7.
    pub low_water: f32,
    /// Blocks whose centre lies within this distance of the camera centre stay, metres. At
    /// least `integration.max_depth_m` + the truncation + a block diagonal (`Config::validate`),
    /// so no block a frame integrates or votes into is out: then a bounded run's voxels equal
    /// an unbounded run's. Default 5 m (the 3 m default depth range at up to 2 cm voxels).
    pub keep_radius_m: f32,
    /// Blocks evicted per frame at most, to bound a frame's cost. Default 512.
    pub max_blocks_per_frame: u32,
}

impl Default for EvictionConfig {
    fn default() -> Self {
        EvictionConfig {
            high_water: 0.85,
            low_water: 0.7,
            keep_radius_m: 5.0,
            max_blocks_per_frame: 512,
        }
    }
}

impl EvictionConfig {
    /// Checks the ranges: 0 < low_water < high_water ≤ 1, a finite non-negative radius, at
    /// least one block per frame.
    pub fn validate(&self) -> Result<()> {
        if !(self.low_water > 0.0 && self.low_water < self.high_water && self.high_water <= 1.0) {
            return Err(Error::InvalidConfig("eviction.low_water/high_water"));
        }
        if !(self.keep_radius_m >= 0.0 && self.keep_radius_m.is_finite()) {
            return Err(Error::InvalidConfig("eviction.keep_radius_m"));
        }
        if self.max_blocks_per_frame == 0 {
            return Err(Error::InvalidConfig("eviction.max_blocks_per_frame"));
        }
        Ok(())
    }
}

/// What eviction did in one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EvictionReport {
    /// Blocks written to the store and freed.
    pub evicted_blocks: u32,
    /// Blocks read back from the store.
    pub reloaded_blocks: u32,
    /// Blocks chosen but kept because their surface voxels could not all leave their
    /// supervoxels this frame (they are read back in place and tried again later).
    pub kept_blocks: u32,
    /// Store operations that failed (policy: the block stays in the map; see `Error::Store`).
    pub store_errors: u32,
    /// Records in the store after the frame.
    pub stored_blocks: u32,
}

/// Eviction's state: the store, per block the frame that last touched it, and buffers sized
/// once for the map's capacity.
pub struct Evictor {
    config: EvictionConfig,
    store: Box<dyn BlockStore>,
    buffers: RecordBuffers,
    /// Per arena index: the frame (counted from 1) that last touched the block.
    last_touched: Vec<u32>,
    frame: u32,
    candidates: Vec<(u32, u32)>,
    victims: Vec<u32>,
    report: EvictionReport,
}

impl Evictor {
    /// Eviction for a map of `capacity` blocks whose Bayes arena has `classes` classes (0: no
    /// side arena), into a [`MemoryStore`] until [`Evictor::set_store`].
    pub fn new(config: &EvictionConfig, capacity: usize, classes: usize) -> Result<Self> {
        config.validate()?;
        Ok(Evictor {
            config: config.clone(),
            store: Box::new(MemoryStore::new()),
            buffers: RecordBuffers::new(classes)?,
            last_touched: filled(capacity, 0)?,
            frame: 0,
            candidates: reserved(capacity)?,
            victims: reserved(capacity)?,
            report: EvictionReport::default(),
        })
    }

    /// Bytes [`Evictor::new`] allocates (the store's records not counted).
    pub fn memory_bytes(capacity: usize, classes: usize) -> usize {
        RecordBuffers::memory_bytes(classes)
            + 2 * bytes::<u32>(capacity)
            + bytes::<(u32, u32)>(capacity)
    }

    /// Puts evicted blocks into `store` from now on; refused once a block went to the old one.
    pub fn set_store(&mut self, store: Box<dyn BlockStore>) -> Result<()> {
        if !self.store.is_empty() {
            return Err(Error::Store(
                "the store is in use: blocks were evicted into it",
            ));
        }
        self.store = store;
        Ok(())
    }

    /// The store.
    pub fn store(&self) -> &dyn BlockStore {
        &*self.store
    }

    /// This frame's victims, between [`Evictor::write_out_far_blocks`] and
    /// [`Evictor::free_victims`].
    pub fn victims(&self) -> &[u32] {
        &self.victims
    }

    /// What the current frame did so far.
    pub fn report(&self) -> EvictionReport {
        EvictionReport {
            stored_blocks: self.store.len() as u32,
            ..self.report
        }
    }

    /// Starts a frame: clears the report.
    pub fn start_frame(&mut self) {
        self.frame = self.frame.wrapping_add(1).max(1);
        self.report = EvictionReport::default();
    }

    /// Records that the blocks `touched` were used by this frame.
    pub fn note_touched(&mut self, touched: &[u32]) {
        for &b in touched {
            if let Some(t) = self.last_touched.get_mut(b as usize) {
                *t = self.frame;
            }
        }
    }

    /// Called for a block just allocated at `index`: fills it (and `semantic`) from the store
    /// when the block was evicted before, and drops the record. On an error the block is freed
    /// again and the record stays, so nothing is lost.
    pub fn reload_block(
        &mut self,
        map: &mut VoxelMap,
        index: u32,
        semantic: Option<&mut SemanticArena>,
    ) -> Result<()> {
        let coord = map.block_coord(index);
        let read =
            self.store
                .get(coord, self.buffers.read_buffer())
                .and_then(|found| match found {
                    None => Ok(false),
                    Some(n) => {
                        let bytes = &self.buffers.read_buffer()[..n];
                        decode_block(bytes, coord, map, index, semantic)?;
                        Ok(true)
                    }
                });
        match read {
            Ok(false) => Ok(()),
            Ok(true) => {
                self.report.reloaded_blocks += 1;
                if let Some(t) = self.last_touched.get_mut(index as usize) {
                    *t = self.frame;
                }
                // Stays readable if the removal fails: a later reload reads the same record
                // over it, and eviction replaces it.
                if self.store.remove(coord).is_err() {
                    self.report.store_errors += 1;
                }
                Ok(())
            }
            Err(e) => {
                self.report.store_errors += 1;
                map.free_block(index);
                Err(e)
            }
        }
    }

    /// Reads back every stored block next to a block `touched` this frame (one of its 26
    /// neighbours), before label fusion: a frame's votes and surface cubes reach one voxel
    /// past the blocks integration touched. A neighbour the full arena cannot take, or whose
    /// record cannot be read (counted in `store_errors`), stays stored: the frame is already
    /// integrated, so this never fails it.
    pub fn reload_around(
        &mut self,
        map: &mut VoxelMap,
        touched: &[u32],
        mut semantic: Option<&mut SemanticArena>,
    ) {
        if self.store.is_empty() {
            return;
        }
        for &b in touched {
            let near = *map.near_blocks(b);
            let c = map.block_coord(b);
            for k in (0..27).filter(|&k| near.get(k).is_none()) {
                let o = crate::map::NearBlocks::offset(k);
                let at = [0, 1, 2].map(|a| c[a].wrapping_add(o[a]));
                if !self.store.contains(at) {
                    continue;
                }
                if let crate::map::BlockSlot::Allocated(i) = map.find_or_allocate(at) {
                    // An error is counted and frees the block again; the record stays.
                    let _ = self.reload_block(map, i, semantic.as_deref_mut());
                }
            }
        }
    }

    /// Chooses this frame's victims when the map is above its high-water mark (blocks not
    /// touched this frame, farther than the keep radius from `camera_W`, least recently
    /// touched first, ties by index; `cost` of a block, summed, within `budget`), writes each
    /// to the store, drops its distributions from `semantic` and zeroes its voxels. Returns
    /// them: the caller lets their surface voxels leave (`Supervoxels::update` over them) and
    /// then calls [`Evictor::free_victims`]. A block whose record could not be written stays
    /// as it was.
    pub fn write_out_far_blocks(
        &mut self,
        map: &mut VoxelMap,
        camera_W: [f32; 3],
        mut semantic: Option<&mut SemanticArena>,
        cost: impl Fn(u32) -> u32,
        budget: u32,
    ) -> &[u32] {
        self.victims.clear();
        let capacity = map.capacity() as f32;
        let live = map.live_block_count();
        if live as f32 <= self.config.high_water * capacity {
            return &self.victims;
        }
        let wanted = live.saturating_sub((self.config.low_water * capacity) as usize);
        let wanted = wanted.min(self.config.max_blocks_per_frame as usize);
        let keep2 = self.config.keep_radius_m * self.config.keep_radius_m;
        let block_m = map.block_size_m();
        let centre = |c: BlockCoord| c.map(|v| (v as f32 + 0.5) * block_m);
        self.candidates.clear();
        for b in 0..map.block_count() as u32 {
            let t = self.last_touched[b as usize];
            if t == self.frame || !map.is_live(b) {
                continue;
            }
            let p = centre(map.block_coord(b));
            let d2: f32 = (0..3)
                .map(|a| (p[a] - camera_W[a]) * (p[a] - camera_W[a]))
                .sum();
            if d2 > keep2 {
                self.candidates.push((t, b));
            }
        }
        self.candidates.sort_unstable();
        let mut spent = 0u32;
        for &(_, b) in &self.candidates {
            if self.victims.len() == wanted {
                break;
            }
            let c = cost(b);
            if spent.saturating_add(c) > budget {
                continue;
            }
            let arena = semantic.as_deref();
            let written = encode_block(map, b, arena, &mut self.buffers).and_then(|n| {
                self.store
                    .put(map.block_coord(b), &self.buffers.record[..n])
            });
            if written.is_err() {
                self.report.store_errors += 1;
                continue;
            }
            spent += c;
            if let Some(arena) = semantic.as_deref_mut() {
                arena.take_block(b, |_, _| {});
            }
            map.block_mut(b).voxels.fill(crate::map::Voxel::default());
            self.victims.push(b);
        }
        &self.victims
    }

    /// Frees the victims of [`Evictor::write_out_far_blocks`]. A victim for which
    /// `still_tracked` holds (some of its surface voxels could not leave their supervoxels this
    /// frame) is read back in place from its record instead, and counted in `kept_blocks`.
    pub fn free_victims(
        &mut self,
        map: &mut VoxelMap,
        mut semantic: Option<&mut SemanticArena>,
        still_tracked: impl Fn(u32) -> bool,
    ) {
        for i in 0..self.victims.len() {
            let b = self.victims[i];
            if !still_tracked(b) {
                map.free_block(b);
                self.report.evicted_blocks += 1;
                continue;
            }
            let coord = map.block_coord(b);
            let read = self.store.get(coord, self.buffers.read_buffer());
            let restored = match read {
                Ok(Some(n)) => {
                    let bytes = &self.buffers.read_buffer()[..n];
                    decode_block(bytes, coord, map, b, semantic.as_deref_mut())
                }
                Ok(None) => Err(Error::Store("a written record is missing")),
                Err(e) => Err(e),
            };
            match restored.and_then(|()| self.store.remove(coord)) {
                Ok(()) => self.report.kept_blocks += 1,
                Err(_) => {
                    // The record is the only copy now: free the block so that a later frame
                    // reads the record back rather than overwriting it with the zeroed block.
                    self.report.store_errors += 1;
                    map.free_block(b);
                    self.report.evicted_blocks += 1;
                }
            }
        }
        self.victims.clear();
    }

    /// Reads the records of `coords` into new blocks of `map` (an export: the records stay, the
    /// Bayes distributions are not read back).
    pub fn read_into(&mut self, coords: &[BlockCoord], map: &mut VoxelMap) -> Result<()> {
        for &c in coords {
            let crate::map::BlockSlot::Allocated(index) = map.find_or_allocate(c) else {
                return Err(Error::Store(
                    "the export map has no room for a stored block",
                ));
            };
            let n = self
                .store
                .get(c, self.buffers.read_buffer())?
                .ok_or(Error::Store("a listed record is missing"))?;
            decode_block(&self.buffers.read_buffer()[..n], c, map, index, None)?;
        }
        Ok(())
    }
}

/// The world position of camera pose `T_W_C`'s centre.
pub(crate) fn camera_centre_W(T_W_C: &crate::camera::Pose) -> [f32; 3] {
    let t = T_W_C.translation.vector;
    [t.x, t.y, t.z]
}
