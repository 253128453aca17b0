//! Stage 5: which supervoxels are predicted this frame. The dirty supervoxels (new members,
//! statistics or neighbours) whose features drifted since their last prediction (the gate of
//! [`super::refresh`]) and their K neighbours, whose neighbourhoods changed with them;
//! at most `max_predicted`, and a dirty supervoxel that does not fit waits for the next frame
//! (deferred ones go first, so none waits forever). Also builds the CRF graph of the selection
//! with batch-local indices.

use super::refresh::{PredictedState, RefreshConfig};
use crate::error::Result;
use crate::mem::{bytes, filled, reserved};
use crate::segment::crf::CrfGraph;
use crate::supervoxel::SupervoxelArena;
use alloc::vec::Vec;

/// Neighbour slot marking "not in the selection" for the CRF (skipped there).
const OUTSIDE: u32 = u32::MAX;

/// What one selection did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SelectReport {
    /// Supervoxels selected (dirty + neighbours).
    pub selected: u32,
    /// Dirty supervoxels deferred to the next frame because the selection was full.
    pub deferred: u32,
    /// Dirty supervoxels the refresh gate passed over because their features had not drifted
    /// (one may still be in the batch as a neighbour of a supervoxel that had).
    pub unchanged: u32,
}

/// The selection and its CRF graph, in buffers sized at construction.
pub struct Selection {
    k: usize,
    max_selected: usize,
    slots: Vec<u32>,
    local: Vec<u32>,
    stamp: Vec<u32>,
    current: u32,
    pending: Vec<u32>,
    next_pending: Vec<u32>,
    pending_stamp: Vec<u32>,
    neighbours: Vec<u32>,
    centroids_m: Vec<[f32; 3]>,
    colours: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    predicted: PredictedState,
}

impl Selection {
    /// Buffers for `max_selected` supervoxels of K neighbours and M classes out of `slots`
    /// arena slots.
    pub fn new(
        max_selected: usize,
        k: usize,
        m: usize,
        slots: usize,
        refresh: RefreshConfig,
    ) -> Result<Self> {
        Ok(Selection {
            k,
            max_selected,
            slots: reserved(max_selected)?,
            local: filled(slots, 0)?,
            stamp: filled(slots, 0)?,
            current: 0,
            pending: reserved(slots)?,
            next_pending: reserved(slots)?,
            pending_stamp: filled(slots, 0)?,
            neighbours: reserved(max_selected * k)?,
            centroids_m: reserved(max_selected)?,
            colours: reserved(max_selected)?,
            normals: reserved(max_selected)?,
            predicted: PredictedState::new(refresh, slots, k, m)?,
        })
    }

    /// Bytes [`Selection::new`] allocates.
    pub fn memory_bytes(max_selected: usize, k: usize, m: usize, slots: usize) -> usize {
        bytes::<u32>(max_selected)
            + 5 * bytes::<u32>(slots)
            + bytes::<u32>(max_selected * k)
            + 3 * bytes::<[f32; 3]>(max_selected)
            + PredictedState::memory_bytes(slots, k, m)
    }

    /// Selects the deferred and the `dirty` supervoxels with their neighbours, then builds the
    /// CRF graph over them.
    pub fn select_supervoxels(&mut self, dirty: &[u32], arena: &SupervoxelArena) -> SelectReport {
        self.begin();
        let (mut deferred, mut unchanged) = (0, 0);
        let pending = core::mem::take(&mut self.pending);
        for &s in pending.iter().chain(dirty) {
            if !arena.is_live(s) || self.is_selected(s) && self.contains_neighbourhood(s, arena) {
                continue;
            }
            if !self.predicted.needs_prediction(s, arena) {
                unchanged += 1;
                continue;
            }
            let missing = 1 + arena
                .neighbours(s)
                .iter()
                .filter(|&&n| !self.is_selected(n))
                .count();
            if self.slots.len() + missing > self.max_selected {
                if self.pending_stamp[s as usize] != self.current {
                    self.pending_stamp[s as usize] = self.current;
                    self.next_pending.push(s);
                }
                deferred += 1;
                continue;
            }
            self.add(s);
            for &n in arena.neighbours(s) {
                self.add(n);
            }
        }
        self.pending = pending;
        self.pending.clear();
        core::mem::swap(&mut self.pending, &mut self.next_pending);
        self.build_graph(arena);
        SelectReport {
            selected: self.slots.len() as u32,
            deferred,
            unchanged,
        }
    }

    /// Arena slots of the selection, in selection order (row i of every batch buffer).
    pub fn slots(&self) -> &[u32] {
        &self.slots
    }

    /// The CRF graph over the selection; neighbours outside it are skipped.
    pub fn crf_graph(&self) -> CrfGraph<'_> {
        CrfGraph {
            neighbours: &self.neighbours,
            centroids_m: &self.centroids_m,
            colours: &self.colours,
            normals: &self.normals,
        }
    }

    fn begin(&mut self) {
        self.slots.clear();
        self.current = self.current.wrapping_add(1);
        if self.current == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.pending_stamp.iter_mut().for_each(|s| *s = 0);
            self.current = 1;
        }
    }

    fn is_selected(&self, s: u32) -> bool {
        self.stamp.get(s as usize) == Some(&self.current)
    }

    fn contains_neighbourhood(&self, s: u32, arena: &SupervoxelArena) -> bool {
        arena.neighbours(s).iter().all(|&n| self.is_selected(n))
    }

    fn add(&mut self, s: u32) {
        let i = s as usize;
        if i < self.stamp.len()
            && self.stamp[i] != self.current
            && self.slots.len() < self.max_selected
        {
            self.stamp[i] = self.current;
            self.local[i] = self.slots.len() as u32;
            self.slots.push(s);
        }
    }

    fn build_graph(&mut self, arena: &SupervoxelArena) {
        self.neighbours.clear();
        self.centroids_m.clear();
        self.colours.clear();
        self.normals.clear();
        for &s in &self.slots {
            for &n in arena.neighbours(s) {
                let local = if self.stamp[n as usize] == self.current {
                    self.local[n as usize]
                } else {
                    OUTSIDE
                };
                self.neighbours.push(local);
            }
            self.centroids_m.push(arena.centroid_m(s));
            self.colours.push(arena.rgb(s).map(|c| c / 255.0));
            self.normals.push(arena.normal(s));
            self.predicted.record(s, arena);
        }
        debug_assert_eq!(self.neighbours.len(), self.slots.len() * self.k);
    }
}
