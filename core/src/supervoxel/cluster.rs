//! Stage 4, `cluster`: progressive clustering with transferred centres (the paper's §3.1
//! variant of SVNet's progressive scheme, algorithms.md §1.11).
//!
//! - **New voxels only.** Each frame clusters the voxels newly on the surface or without a
//!   supervoxel. The old supervoxels they touch (26-neighbourhood) join the graph as anchors,
//!   one node each with their centroid, mean normal and colour, so a new voxel grows an old
//!   supervoxel (its id kept) or joins a new one (`bp.rs`, `vccs.rs`). A voxel that moved past
//!   the change thresholds stays where it is and refreshes its supervoxel's statistics. Why:
//!   re-clustering every supervoxel a changed voxel belongs to (SVNet) redoes most of the view
//!   every frame while a young map converges; this way the cost follows the new surface.
//! - **Drifted supervoxels** (`recluster_changes` > 0, default on): a touched supervoxel whose
//!   members changed that often per member and that is at least `recluster_thickness_m` thick
//!   along its normal (`stats.rs`) is dissolved and clustered again with the new voxels, up to
//!   `recluster_budget` × (new voxels + s_nom) voxels a frame. Why: supervoxels formed from a
//!   young map's first views keep their boundaries, and the impure ones are the thick ones.
//! - **Target count.** A clustering with no live supervoxel asks for VCCS's count at the same
//!   R (`count.rs`): occupied R-cells with at least VCCS's min_points voxels, plus one per patch
//!   VCCS's growth does not reach; it fixes the nominal size s_nom = N / K and the λ its fusion
//!   ended at. Later frames re-estimate both from the map's R-cells (`cells.rs`) and ask for
//!   round((|U′| − room) / s_nom) new supervoxels, room being what the anchors lack to s_nom,
//!   with fusion capped at `LAMBDA_CAP` times that λ. Calls stay full until the map counts
//!   `MIN_NOMINAL_CELLS` cells (the rules: `nominal.rs`). Why: the paper compares BP and VCCS at the same R, and one view is a poor sample
//!   of the map's supervoxel size.
//! - **Size rule.** Merges stop at `max_size_ratio` · s_nom voxels, except that a region below
//!   `min_size_ratio` · s_nom may still join one of up to twice that.
//!
//! Capacity policies (all counted in [`ClusterReport`], none panics): new voxels beyond the
//! working set wait for a later frame; old supervoxels beyond the anchor capacity are only
//! neighbours; a cluster finding the arena full is refused and its voxels keep
//! `supervoxel = 0` until a later frame clusters them.

use super::arena::SupervoxelArena;
use super::assign::AssignScratch;
use super::bp::{cluster_boundary_preserving, BpParams, BpScratch};
use super::cells::CellCounts;
use super::graph::{Metric, WorkGraph, DEGREE};
use super::nominal::{Call, Nominal, Target};
use super::stats::Contribution;
use super::surface::{Snapshot, SurfaceSet, NORMAL_SCALE};
use super::track::{Change, ChangeKind};
use super::vccs::{cluster_vccs, expansion_rounds, min_points, VccsParams, VccsScratch};
use super::{ClusterMethod, SupervoxelConfig};
use crate::cpu::PREFETCH_AHEAD;
use crate::error::Result;
use crate::labels::ClassMap;
use crate::map::VoxelMap;
use crate::mem::{bytes, filled, reserved};
use alloc::vec::Vec;

/// Per-slot roles within one clustering call.
pub(super) const ANCHOR: u8 = 1;
pub(super) const TOUCHED: u8 = 2;
pub(super) const FRESH: u8 = 3;
pub(super) const RELEASED: u8 = 4;
/// An old supervoxel next to the working voxels that found the anchor capacity exhausted.
pub(super) const SKIPPED: u8 = 5;

/// A unit normal as stored in snapshots (× [`NORMAL_SCALE`], rounded half away from zero).
#[inline]
pub(super) fn quantise(n: [f32; 3]) -> [i16; 3] {
    n.map(|x| crate::num::round_half_away(x * NORMAL_SCALE) as i16)
}

/// Counts of one clustering call.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClusterReport {
    /// New voxels clustered.
    pub working_voxels: u32,
    /// Old supervoxels taking part as anchors.
    pub anchors: u32,
    /// Target count K of new supervoxels.
    pub target_clusters: u32,
    /// Clusters formed or grown (anchors that gained voxels and new supervoxels).
    pub clusters: u32,
    /// Old supervoxels whose statistics were refreshed because members moved or left.
    pub refreshed: u32,
    /// Members of old supervoxels dissolved to be clustered again (`recluster_changes`).
    pub reclustered: u32,
    /// Old supervoxels dissolved.
    pub reclustered_supervoxels: u32,
    /// Of those, formed again from most of their members: they keep slot and generation.
    pub kept_ids: u32,
    /// Old supervoxels beyond the anchor capacity (neighbours only).
    pub skipped_supervoxels: u32,
    /// New voxels that did not fit the working set (deferred).
    pub skipped_voxels: u32,
    /// Clusters refused because the arena was full.
    pub refused_clusters: u32,
    /// Voxels that joined a supervoxel this frame uncounted in the R-cell table because it was
    /// full: the nominal size then reads a smaller map (`cells.rs`'s policy). A flow, not a
    /// total: a voxel that joins again counts again, one that leaves is not subtracted.
    pub uncounted_voxels: u32,
    /// Slots freed.
    pub released: u32,
    /// Slots reported dirty.
    pub dirty: u32,
}

/// Reusable state of the clustering stage.
pub struct Clusterer {
    /// The clustering algorithm.
    method: ClusterMethod,
    pub(super) graph: WorkGraph,
    bp: BpScratch,
    vccs: VccsScratch,
    pub(super) labels: Vec<u32>,
    pub(super) roots: Vec<u32>,
    pub(super) cells: Vec<(u64, u32)>,
    pub(super) candidates: Vec<u32>,
    state: Vec<u8>,
    state_stamp: Vec<u32>,
    anchor_node: Vec<u32>,
    stamp: u32,
    /// Of the largest full (GridSample) clustering so far.
    nominal: Option<Nominal>,
    /// R-cells of the clustered voxels, kept as members join and leave (`cells.rs`).
    pub(super) occupancy: CellCounts,
    /// Per arena slot: member geometry or colour changes since the slot was formed.
    pub(super) restated: Vec<u32>,
    pub(super) scratch: super::assign::AssignScratch,
    pub(super) dirty: Vec<u32>,
    /// Supervoxels dissolved in this call: (first, end, slot), their members being the
    /// working voxels `dissolved_members[first..end]` (`recluster`).
    pub(super) dissolved: Vec<(u32, u32, u32)>,
    pub(super) dissolved_members: Vec<u32>,
}

impl Clusterer {
    /// Allocates the scratch for `config`'s working-set and arena capacities, to cluster by
    /// `method`.
    pub fn new(config: &SupervoxelConfig, method: ClusterMethod) -> Result<Self> {
        let w = config.max_working_voxels as usize;
        let a = config.max_supervoxels as usize;
        let anchors = a.min(w);
        Ok(Clusterer {
            method,
            graph: WorkGraph::new(w, anchors, config.max_surface_voxels as usize)?,
            bp: BpScratch::new(w, w + anchors)?,
            vccs: VccsScratch::new(w, w + anchors)?,
            labels: filled(w + anchors, 0)?,
            roots: filled(w, 0)?,
            cells: reserved(w)?,
            candidates: reserved(a)?,
            state: filled(a, 0)?,
            state_stamp: filled(a, 0)?,
            anchor_node: filled(a, 0)?,
            stamp: 0,
            nominal: None,
            occupancy: CellCounts::new(config.max_surface_voxels as usize / 16)?,
            restated: filled(a, 0)?,
            scratch: AssignScratch::new(w, a)?,
            dirty: reserved(a)?,
            dissolved: reserved(a)?,
            dissolved_members: reserved(w)?,
        })
    }

    /// Bytes [`Clusterer::new`] allocates for `config`.
    pub fn memory_bytes(config: &SupervoxelConfig) -> usize {
        let w = config.max_working_voxels as usize;
        let a = config.max_supervoxels as usize;
        let anchors = a.min(w);
        WorkGraph::memory_bytes(w, anchors, config.max_surface_voxels as usize)
            + BpScratch::memory_bytes(w, w + anchors)
            + VccsScratch::memory_bytes(w, w + anchors)
            + bytes::<u32>(w + anchors)
            + 2 * bytes::<u32>(w)
            + bytes::<(u64, u32)>(w)
            + 5 * bytes::<u32>(a)
            + bytes::<u8>(a)
            + CellCounts::memory_bytes(config.max_surface_voxels as usize / 16)
            + AssignScratch::memory_bytes(w, a)
            + bytes::<(u32, u32, u32)>(a)
    }

    /// Slots changed by the last call.
    pub fn dirty(&self) -> &[u32] {
        &self.dirty
    }

    /// The nominal supervoxel size (voxels) progressive calls aim at, once a full clustering
    /// fixed one (calls stay full until the map counts `MIN_NOMINAL_CELLS` cells).
    pub fn nominal_size_voxels(&self) -> Option<f32> {
        self.nominal.map(|n| n.now(&self.occupancy).0)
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

    /// Clusters the new voxels of `changes` and refreshes what else they touched; see the
    /// module doc.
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
        let (r_m, voxel_m) = (config.supervoxel_size_m, map.voxel_size_m());
        let pcl = min_points(r_m, voxel_m);
        let lost_before = self.occupancy.lost;
        self.begin();
        self.occupancy.set_grid(r_m, voxel_m, pcl);
        self.gather(changes, surface, arena, classes, &mut report);
        self.refresh_touched(map, surface, arena, classes, config, &mut report);
        let n = self.graph.len();
        report.working_voxels = n as u32;
        if n > 0 {
            self.graph.build_graph(map, surface);
            self.add_anchors(arena, &mut report);
            let call = Call::of(self.nominal, arena.live_count(), n);
            let target = self.target(call, n, config, voxel_m, pcl, &report);
            report.target_clusters = target.k as u32;
            let live_before = arena.live_count();
            let m = self.run_clusterer(call, &target, config, voxel_m, pcl);
            report.clusters = m as u32;
            self.assign_slots(map, surface, arena, classes, m, &mut report);
            let (k_all, lambda_end) = (target.k + live_before, self.bp.lambda_end);
            Nominal::fix(
                &mut self.nominal,
                call,
                n,
                k_all,
                &self.occupancy,
                lambda_end,
            );
        }
        for c in changes {
            if c.kind == ChangeKind::Removed {
                surface.release(c.slot);
            }
        }
        self.refresh_neighbours(arena, report.clusters as usize);
        report.dirty = self.dirty.len() as u32;
        report.uncounted_voxels = self.occupancy.lost.wrapping_sub(lost_before);
        report
    }

    /// The call's target count K, the nominal size of its size rule and its λ cap (module
    /// doc, "Target count"); counts the R-cells (VCCS's seeds) unless a progressive BP call
    /// needs none.
    fn target(
        &mut self,
        call: Call,
        n: usize,
        config: &SupervoxelConfig,
        voxel_m: f32,
        pcl: usize,
        report: &ClusterReport,
    ) -> Target {
        let r_m = config.supervoxel_size_m;
        let cells = match (call, self.method) {
            (Call::Progressive(_), ClusterMethod::BoundaryPreserving) => 0,
            _ => self.grid_sample(r_m, pcl),
        };
        match call {
            Call::Progressive(nominal) => {
                let graph = &self.graph;
                let room_of = |s_nom: f32| {
                    (0..graph.anchor_count())
                        .map(|a| (s_nom - graph.node_size(n + a) as f32).max(0.0))
                        .sum()
                };
                // Dissolved supervoxels are asked for again, one each. (Had every live one
                // been dissolved, this would be a full call, which counts them anew.)
                let fresh = n.saturating_sub(report.reclustered as usize);
                let dissolved = report.reclustered_supervoxels as usize;
                Target::progressive(&nominal, &self.occupancy, room_of, fresh, dissolved)
            }
            Call::Fringe(nominal) => {
                let k = cells + self.unreached_components(pcl, expansion_rounds(r_m, voxel_m));
                Target::full(k, nominal.now(&self.occupancy).0)
            }
            Call::Full => {
                let k = cells + self.unreached_components(pcl, expansion_rounds(r_m, voxel_m));
                Target::full(k.max(1), n as f32 / k.max(1) as f32)
            }
        }
    }

    /// Runs the clusterer on the working graph for `target`; returns the clusters made.
    fn run_clusterer(
        &mut self,
        call: Call,
        target: &Target,
        config: &SupervoxelConfig,
        voxel_m: f32,
        pcl: usize,
    ) -> usize {
        let r_m = config.supervoxel_size_m;
        match self.method {
            ClusterMethod::BoundaryPreserving => {
                let params = BpParams {
                    k_target: target.k,
                    s_max: libm::ceilf(config.max_size_ratio * target.s_nom) as u32,
                    s_min: libm::ceilf(config.min_size_ratio * target.s_nom) as u32,
                    lambda_scale: config.lambda_scale,
                    lambda_max: target.lambda_max,
                    exchange_min_changes: config.exchange_min_changes,
                };
                let metric = Metric {
                    normal: 1.0,
                    spatial_per_m: config.spatial_weight / r_m,
                    colour: config.colour_weight,
                };
                cluster_boundary_preserving(
                    &self.graph,
                    &metric,
                    &params,
                    &mut self.bp,
                    &mut self.labels,
                    &mut self.roots,
                )
            }
            ClusterMethod::Vccs => {
                let params = VccsParams {
                    supervoxel_size_m: r_m,
                    voxel_size_m: voxel_m,
                    min_seed_points: match call {
                        Call::Progressive(_) => pcl.max(libm::ceilf(target.s_nom / 2.0) as usize),
                        _ => pcl,
                    },
                };
                cluster_vccs(
                    &self.graph,
                    &self.cells,
                    &params,
                    &mut self.vccs,
                    &mut self.labels,
                    &mut self.roots,
                )
            }
        }
    }

    fn begin(&mut self) {
        self.graph.clear();
        self.candidates.clear();
        self.dirty.clear();
        self.dissolved.clear();
        self.dissolved_members.clear();
        self.scratch.begin();
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.state_stamp.iter_mut().for_each(|s| *s = 0);
            self.stamp = 1;
        }
    }

    /// New voxels into the working set; a member that moved or was relabelled gets a new
    /// snapshot and its supervoxel's sums swap its old contribution for the new one; a member
    /// that left is unlinked. Those supervoxels are marked for a refresh.
    fn gather(
        &mut self,
        changes: &[Change],
        surface: &mut SurfaceSet,
        arena: &mut SupervoxelArena,
        classes: &ClassMap,
        report: &mut ClusterReport,
    ) {
        for (i, c) in changes.iter().enumerate() {
            if let Some(later) = changes.get(i + PREFETCH_AHEAD) {
                surface.prefetch_slot(later.slot);
                arena.prefetch_links(later.slot);
                self.graph.prefetch_member(later.slot);
            }
            // A stale id (e.g. a map clustered by another stage instance) counts as none.
            let old = c
                .old_supervoxel
                .checked_sub(1)
                .filter(|&s| arena.is_live(s));
            match (c.kind, old) {
                (ChangeKind::Removed, None) => {}
                (ChangeKind::New, _) | (_, None) => {
                    if !self.graph.push(c.slot) {
                        report.skipped_voxels += 1;
                    }
                }
                (ChangeKind::Label, Some(_)) => {
                    // Only the histogram moves (most changes after a keyframe are these).
                    let snap = surface.snapshot_mut(c.slot);
                    let (from, to) = (classes.index(snap.label), classes.index(c.label));
                    snap.label = c.label;
                    if let Some(s) = arena.relabel_member(c.slot, from, to) {
                        self.mark(s, TOUCHED);
                    }
                }
                (ChangeKind::Geometry | ChangeKind::Colour, Some(_)) => {
                    let before = Contribution::of(surface, c.slot, classes);
                    let normal_q = quantise(surface.normal(c.slot));
                    *surface.snapshot_mut(c.slot) = Snapshot {
                        normal_q,
                        tsdf: c.tsdf,
                        rgb: c.rgb,
                        label: c.label,
                    };
                    let after = Contribution::of(surface, c.slot, classes);
                    if let Some(s) = arena.restate_member(c.slot, &before, &after) {
                        self.restated[s as usize] = self.restated[s as usize].saturating_add(1);
                        self.mark(s, TOUCHED);
                    }
                }
                (ChangeKind::Removed, Some(_)) => {
                    let before = Contribution::of(surface, c.slot, classes);
                    if let Some(s) = arena.unlink_member(c.slot, &before) {
                        self.occupancy.count_voxel(before.index, false);
                        self.mark(s, TOUCHED);
                    }
                }
            }
        }
    }

    /// Every live supervoxel next to a working voxel becomes an anchor node (in order of first
    /// contact), and rows are relinked to the anchor nodes.
    fn add_anchors(&mut self, arena: &SupervoxelArena, report: &mut ClusterReport) {
        let mut row = [0u32; DEGREE];
        for u in 0..self.graph.len() {
            let outside = self.graph.outside_neighbours(u);
            let o = outside.len();
            row[..o].copy_from_slice(outside);
            for &t in &row[..o] {
                if !arena.is_live(t) || matches!(self.role(t), ANCHOR | RELEASED | SKIPPED) {
                    continue;
                }
                let features = [arena.centroid_m(t), arena.normal(t), arena.rgb(t)];
                match self.graph.push_anchor(t, arena.count(t), features) {
                    Some(node) => {
                        self.mark(t, ANCHOR);
                        self.set_role(t, ANCHOR);
                        self.anchor_node[t as usize] = node;
                        report.anchors += 1;
                    }
                    None => {
                        // Counted once per slot: the next contact finds it marked.
                        self.mark(t, SKIPPED);
                        self.set_role(t, SKIPPED);
                        report.skipped_supervoxels += 1;
                    }
                }
            }
        }
        let (state, stamp, nodes) = (&self.state, &self.state_stamp, &self.anchor_node);
        let current = self.stamp;
        self.graph.link_anchors(|t| {
            let i = t as usize;
            (stamp.get(i) == Some(&current) && state[i] == ANCHOR).then(|| nodes[i])
        });
    }

    /// Records slot `s` as a candidate with `role`; ANCHOR wins over TOUCHED.
    fn mark(&mut self, s: u32, role: u8) {
        match self.role(s) {
            0 if self.candidates.len() < self.candidates.capacity() => {
                self.candidates.push(s);
                self.set_role(s, role);
            }
            TOUCHED if role == ANCHOR => self.set_role(s, role),
            _ => {}
        }
    }

    /// Supervoxels whose members moved, were relabelled or left: means from the updated sums
    /// (O(1) each), and the slot is freed if it emptied. One whose members changed
    /// `recluster_changes` times per member since it formed and that is at least
    /// `recluster_thickness_m` thick along its normal is dissolved instead, its members
    /// joining the new voxels (within the frame's budget, see [`Clusterer::recluster`]).
    fn refresh_touched(
        &mut self,
        map: &mut VoxelMap,
        surface: &SurfaceSet,
        arena: &mut SupervoxelArena,
        classes: &ClassMap,
        config: &SupervoxelConfig,
        report: &mut ClusterReport,
    ) {
        let (mut budget, s_nom) = match Nominal::progressive(self.nominal, arena.live_count()) {
            Some(nom) if config.recluster_changes > 0.0 => {
                let s_nom = nom.now(&self.occupancy).0;
                let budget = config.recluster_budget * (self.graph.len() as f32 + s_nom);
                (budget as usize, s_nom)
            }
            _ => (0, 1.0),
        };
        for ci in 0..self.candidates.len() {
            let s = self.candidates[ci];
            if self.role(s) != TOUCHED || !arena.is_live(s) {
                continue;
            }
            let count = arena.count(s) as usize;
            arena.finish_stats(s, map.voxel_size_m());
            let stale = self.restated[s as usize] as f32 >= config.recluster_changes * count as f32;
            if count > 0
                && budget >= count
                && stale
                && arena.thickness_m(s, map.voxel_size_m()) >= config.recluster_thickness_m
                && self.arena_has_room(arena, count, s_nom)
                && self.recluster(s, map, surface, arena, classes)
            {
                budget -= count;
                report.reclustered += count as u32;
                report.reclustered_supervoxels += 1;
                report.released += 1;
                continue;
            }
            report.refreshed += 1;
            if arena.count(s) == 0 {
                self.release_slot(arena, s);
                report.released += 1;
            }
            self.push_dirty(s);
        }
    }

    /// True when dissolving a supervoxel of `count` voxels leaves the arena room for twice the
    /// clusters the working set would then ask for at `s_nom` voxels each, so its voxels are not
    /// refused (which would leave them without a supervoxel until a later frame).
    fn arena_has_room(&self, arena: &SupervoxelArena, count: usize, s_nom: f32) -> bool {
        let asks = (self.graph.len() + count) as f32 / s_nom.max(1.0);
        ((arena.capacity() - arena.live_count()) as f32) > 2.0 * asks + 1.0
    }

    /// Dissolves supervoxel `s` (if the working set has room for its members): its members
    /// join the working set as new voxels with no supervoxel, and the slot is freed.
    fn recluster(
        &mut self,
        s: u32,
        map: &mut VoxelMap,
        surface: &SurfaceSet,
        arena: &mut SupervoxelArena,
        classes: &ClassMap,
    ) -> bool {
        if self.graph.len() + arena.count(s) as usize > self.graph.slot.capacity() {
            return false;
        }
        // One member at a time off the list's head, so each is unlinked and uncounted once
        // whether or not the working set already held it.
        let first = self.dissolved_members.len() as u32;
        while let Some(slot) = arena.members(s).next() {
            let c = Contribution::of(surface, slot, classes);
            arena.unlink_member(slot, &c);
            self.occupancy.count_voxel(c.index, false);
            let (b, l) = surface.map_position(slot);
            map.block_mut_keep_masks(b).voxels[l].supervoxel = 0;
            let pushed = self.graph.push(slot);
            debug_assert!(pushed, "room was checked");
            // Its working index, also when the working set held it already (it moved).
            if let Some(u) = self.graph.local(slot) {
                self.dissolved_members.push(u);
            }
        }
        self.release_slot(arena, s);
        self.push_dirty(s);
        let end = self.dissolved_members.len() as u32;
        self.dissolved.push((first, end, s));
        true
    }

    /// Adds `s` to the dirty list once.
    pub(super) fn push_dirty(&mut self, s: u32) {
        if !self.scratch.dirty_seen(s) && self.dirty.len() < self.dirty.capacity() {
            self.dirty.push(s);
        }
    }
}
