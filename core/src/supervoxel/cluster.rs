//! Stage 4, `cluster`: progressive re-clustering, SVNet's code version (algorithms.md §1.11).
//!
//! Each frame the working set is the new and moved voxels plus every member of the supervoxels
//! the moved voxels belong to and the new voxels touch (26-neighbourhood), the paper's S ∪ U′
//! (§3.1); it is re-clustered from scratch with the chosen
//! method and a target count from grid sampling (occupied R-cells), so a small isolated
//! leftover becomes one new supervoxel. Ids then follow SVNet: a cluster keeps the old slot
//! holding most of its voxels if no other cluster took it, else the smallest free slot.
//! Supervoxels outside the working set are untouched, except that those losing voxels (left
//! the surface, or moved into the working set) drop them and refresh their statistics.
//!
//! Capacity policies (all counted in [`ClusterReport`], none panics): a supervoxel whose
//! members do not fit the working set is not re-clustered (only refreshed); changed voxels
//! beyond the working set wait for a later frame; a cluster finding the arena full is refused
//! and its voxels keep `supervoxel = 0` until a later frame re-clusters them.

use super::arena::SupervoxelArena;
use super::bp::{cluster_boundary_preserving, BpParams, BpScratch};
use super::graph::{Metric, WorkGraph, DEGREE};
use super::surface::{SurfaceSet, LIVE};
use super::track::{Change, ChangeKind};
use super::vccs::{cluster_vccs, VccsScratch};
use super::{ClusterMethod, SupervoxelConfig};
use crate::error::Result;
use crate::labels::ClassMap;
use crate::map::VoxelMap;
use alloc::vec;
use alloc::vec::Vec;

/// Per-slot roles within one clustering call.
pub(super) const ABSORBED: u8 = 1;
pub(super) const TOUCHED: u8 = 2;
pub(super) const CLAIMED: u8 = 3;
pub(super) const FRESH: u8 = 4;
pub(super) const RELEASED: u8 = 5;

/// Counts of one clustering call.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClusterReport {
    /// Voxels re-clustered.
    pub working_voxels: u32,
    /// Target count K from grid sampling.
    pub target_clusters: u32,
    /// Clusters formed.
    pub clusters: u32,
    /// Old supervoxels re-clustered.
    pub absorbed: u32,
    /// Old supervoxels that did not fit the working set (refreshed only).
    pub skipped_supervoxels: u32,
    /// Changed voxels that did not fit the working set (deferred).
    pub skipped_voxels: u32,
    /// Clusters refused because the arena was full.
    pub refused_clusters: u32,
    /// Slots freed.
    pub released: u32,
    /// Slots reported dirty.
    pub dirty: u32,
}

/// Reusable state of the clustering stage.
pub struct Clusterer {
    pub(super) graph: WorkGraph,
    bp: BpScratch,
    vccs: VccsScratch,
    pub(super) labels: Vec<u32>,
    cells: Vec<(u64, u32)>,
    pub(super) candidates: Vec<u32>,
    state: Vec<u8>,
    state_stamp: Vec<u32>,
    stamp: u32,
    pub(super) scratch: super::assign::AssignScratch,
    pub(super) dirty: Vec<u32>,
    row: [u32; DEGREE],
}

impl Clusterer {
    /// Allocates the scratch for `config`'s working-set and arena capacities.
    pub fn new(config: &SupervoxelConfig) -> Result<Self> {
        let w = config.max_working_voxels as usize;
        let a = config.max_supervoxels as usize;
        Ok(Clusterer {
            graph: WorkGraph::new(w, config.max_surface_voxels as usize),
            bp: BpScratch::new(w),
            vccs: VccsScratch::new(w),
            labels: vec![0; w],
            cells: Vec::with_capacity(w),
            candidates: Vec::with_capacity(a),
            state: vec![0; a],
            state_stamp: vec![0; a],
            stamp: 0,
            scratch: super::assign::AssignScratch::new(w, a),
            dirty: Vec::with_capacity(a),
            row: [0; DEGREE],
        })
    }

    /// Slots changed by the last call.
    pub fn dirty(&self) -> &[u32] {
        &self.dirty
    }

    /// Role of arena slot `s` in this call (0 = none).
    #[inline]
    pub(super) fn role(&self, s: u32) -> u8 {
        let i = s as usize;
        if self.state_stamp.get(i) == Some(&self.stamp) {
            self.state[i]
        } else {
            0
        }
    }

    #[inline]
    pub(super) fn set_role(&mut self, s: u32, role: u8) {
        let i = s as usize;
        if i < self.state.len() {
            self.state[i] = role;
            self.state_stamp[i] = self.stamp;
        }
    }

    /// Re-clusters what `changes` touched; see the module doc.
    pub fn cluster(
        &mut self,
        map: &mut VoxelMap,
        changes: &[Change],
        surface: &mut SurfaceSet,
        arena: &mut SupervoxelArena,
        classes: &ClassMap,
        config: &SupervoxelConfig,
    ) -> ClusterReport {
        let mut report = ClusterReport::default();
        self.begin();
        self.gather(map, changes, surface, arena, &mut report);
        let n = self.graph.len();
        report.working_voxels = n as u32;
        if n > 0 {
            self.graph.build_graph(map, surface);
            let k = self.grid_sample(config.supervoxel_size_m);
            report.target_clusters = k as u32;
            let m = match config.method {
                ClusterMethod::BoundaryPreserving => {
                    let params = BpParams {
                        k_target: k,
                        s_max: libm::ceilf(config.max_size_ratio * n as f32 / k.max(1) as f32)
                            as u32,
                        lambda_scale: config.lambda_scale,
                        exchange_min_changes: config.exchange_min_changes,
                    };
                    let metric = Metric {
                        normal: 1.0,
                        spatial_per_m: config.spatial_weight / config.supervoxel_size_m,
                        colour: config.colour_weight,
                    };
                    cluster_boundary_preserving(
                        &self.graph,
                        &metric,
                        &params,
                        &mut self.bp,
                        &mut self.labels,
                    )
                }
                ClusterMethod::Vccs => cluster_vccs(
                    &self.graph,
                    &self.cells,
                    config.supervoxel_size_m,
                    map.voxel_size_m(),
                    &mut self.vccs,
                    &mut self.labels,
                ),
            };
            report.clusters = m as u32;
            self.assign_slots(map, surface, arena, classes, m, &mut report);
        }
        self.refresh_touched(map, surface, arena, classes, &mut report);
        for c in changes {
            if c.kind == ChangeKind::Removed {
                surface.release(c.slot);
            }
        }
        self.refresh_neighbours(arena, report.clusters as usize);
        report.dirty = self.dirty.len() as u32;
        report
    }

    fn begin(&mut self) {
        self.graph.clear();
        self.candidates.clear();
        self.dirty.clear();
        self.scratch.begin();
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.state_stamp.iter_mut().for_each(|s| *s = 0);
            self.stamp = 1;
        }
    }

    /// Builds the working set: changed voxels, then the members of the supervoxels the moved
    /// ones belong to and the new ones touch, in discovery order, while they fit.
    fn gather(
        &mut self,
        map: &VoxelMap,
        changes: &[Change],
        surface: &mut SurfaceSet,
        arena: &SupervoxelArena,
        report: &mut ClusterReport,
    ) {
        // New voxels first, so that `0..new` below are exactly the new ones (U′).
        let mut new = 0;
        for pass_new in [true, false] {
            for c in changes {
                // A stale id (e.g. a map clustered by another stage instance) is ignored.
                let old = c
                    .old_supervoxel
                    .checked_sub(1)
                    .filter(|&s| arena.is_live(s));
                match c.kind {
                    ChangeKind::New | ChangeKind::Geometry | ChangeKind::Colour => {
                        if (c.kind == ChangeKind::New) != pass_new {
                            continue;
                        }
                        if !self.graph.push(c.slot) {
                            report.skipped_voxels += 1;
                            if let Some(s) = old {
                                self.mark(s, TOUCHED);
                            }
                            continue;
                        }
                        if let Some(s) = old {
                            self.mark(s, ABSORBED);
                        }
                    }
                    ChangeKind::Label | ChangeKind::Removed if !pass_new => {
                        if c.kind == ChangeKind::Label {
                            let (b, l) = surface.map_position(c.slot);
                            surface.snapshot[c.slot as usize].label = map.block(b).voxels[l].label;
                        }
                        if let Some(s) = old {
                            self.mark(s, TOUCHED);
                        }
                    }
                    ChangeKind::Label | ChangeKind::Removed => {}
                }
            }
            if pass_new {
                new = self.graph.len();
            }
        }
        for u in 0..new {
            let (_, o) = self.graph.neighbour_row(map, surface, u, &mut self.row);
            for i in DEGREE - o as usize..DEGREE {
                let s = self.row[i];
                if arena.is_live(s) {
                    self.mark(s, ABSORBED);
                }
            }
        }
        for ci in 0..self.candidates.len() {
            let s = self.candidates[ci];
            if self.role(s) != ABSORBED || !arena.is_live(s) {
                continue;
            }
            if self.graph.len() + arena.count(s) as usize > self.graph.capacity() {
                self.set_role(s, TOUCHED);
                report.skipped_supervoxels += 1;
                continue;
            }
            report.absorbed += 1;
            for m in arena.members(s) {
                if surface.status(m) == LIVE {
                    self.graph.push(m);
                }
            }
        }
    }

    /// Records slot `s` as a candidate with `role`; ABSORBED wins over TOUCHED.
    fn mark(&mut self, s: u32, role: u8) {
        match self.role(s) {
            0 if self.candidates.len() < self.candidates.capacity() => {
                self.candidates.push(s);
                self.set_role(s, role);
            }
            TOUCHED if role == ABSORBED => self.set_role(s, ABSORBED),
            _ => {}
        }
    }

    /// Occupied R-cells of the working set (Lin's GridSample count); leaves `cells` sorted.
    fn grid_sample(&mut self, r_m: f32) -> usize {
        self.cells.clear();
        let inv = 1.0 / r_m;
        for u in 0..self.graph.len() {
            let p = self.graph.pos_m[u];
            let key = p.iter().fold(0u64, |k, &x| {
                let c = (libm::floorf(x * inv) as i64 + (1 << 20)) as u64 & ((1 << 21) - 1);
                (k << 21) | c
            });
            self.cells.push((key, u as u32));
        }
        self.cells.sort_unstable();
        let mut k = 0;
        let mut last = None;
        for &(key, _) in &self.cells {
            if last != Some(key) {
                k += 1;
                last = Some(key);
            }
        }
        k
    }

    /// Supervoxels that lost voxels but were not re-clustered: drop the members now elsewhere,
    /// refresh statistics, free the slot if it emptied.
    fn refresh_touched(
        &mut self,
        map: &VoxelMap,
        surface: &SurfaceSet,
        arena: &mut SupervoxelArena,
        classes: &ClassMap,
        report: &mut ClusterReport,
    ) {
        for ci in 0..self.candidates.len() {
            let s = self.candidates[ci];
            if self.role(s) != TOUCHED || !arena.is_live(s) {
                continue;
            }
            arena.retain_members(s, |m| {
                let (b, l) = surface.map_position(m);
                surface.status(m) == LIVE && map.block(b).voxels[l].supervoxel == s + 1
            });
            if self.scratch.restat(s, map, surface, arena, classes) == 0 {
                self.release_slot(arena, s);
                report.released += 1;
            }
            self.push_dirty(s);
        }
    }

    /// Adds `s` to the dirty list once.
    pub(super) fn push_dirty(&mut self, s: u32) {
        if !self.scratch.dirty_seen(s) && self.dirty.len() < self.dirty.capacity() {
            self.dirty.push(s);
        }
    }
}
