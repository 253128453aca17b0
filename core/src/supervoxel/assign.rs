//! Writing one clustering result back: slots with stable ids (an anchor keeps its slot and old
//! members and gains the new ones; a supervoxel dissolved for re-clustering keeps its slot and
//! generation when more than half of its members form more than half of one new cluster;
//! any other new cluster takes the smallest free slot), member lists,
//! voxel `supervoxel` fields and snapshots, statistics, and the K-neighbour arrays of the new
//! clusters and of the old supervoxels around them.
//!
//! A new cluster's neighbour array is computed from all its voxels' rows. An old supervoxel's
//! is refreshed incrementally: it keeps its previous neighbours that still exist, gains the new
//! adjacent clusters, and is re-sorted by centroid distance. An adjacent supervoxel it had
//! already dropped beyond K stays dropped (it was farther than the K kept).

use super::arena::SupervoxelArena;
use super::cluster::{quantise, ClusterReport, Clusterer, FRESH, RELEASED};
use super::graph::DEGREE;
use super::stats::Contribution;
use super::surface::{Snapshot, SurfaceSet};
use crate::cpu::{prefetch, PREFETCH_AHEAD};
use crate::error::Result;
use crate::labels::ClassMap;
use crate::map::VoxelMap;
use crate::mem::{bytes, filled, reserved};
use alloc::vec::Vec;

const NONE: u32 = u32::MAX;
/// Distinct adjacent supervoxels considered per cluster.
const MAX_ADJACENT: usize = 128;

/// Scratch for assignment, sized at construction.
pub(crate) struct AssignScratch {
    order: Vec<u32>,
    start: Vec<u32>,
    cluster_slot: Vec<u32>,
    mark: Vec<u32>,
    mark_stamp: u32,
    dirty_mark: Vec<u32>,
    dirty_stamp: u32,
    adjacent: Vec<u32>,
    pairs: Vec<(u32, u32)>,
    refresh: Vec<u32>,
    /// Per cluster: the dissolved slot it takes back (NONE: none) and how many of that slot's
    /// members it holds; per cluster, scratch overlap counts.
    retained: Vec<(u32, u32)>,
    overlap: Vec<u32>,
}

impl AssignScratch {
    pub fn new(working: usize, slots: usize) -> Result<Self> {
        Ok(AssignScratch {
            order: filled(working, 0)?,
            start: filled(working + 1, 0)?,
            cluster_slot: filled(working, NONE)?,
            mark: filled(slots, 0)?,
            mark_stamp: 0,
            dirty_mark: filled(slots, 0)?,
            dirty_stamp: 1,
            adjacent: reserved(MAX_ADJACENT)?,
            pairs: reserved(8 * slots)?,
            refresh: reserved(slots)?,
            retained: filled(working, (NONE, 0))?,
            overlap: filled(working, 0)?,
        })
    }

    /// Bytes [`AssignScratch::new`] allocates.
    pub fn memory_bytes(working: usize, slots: usize) -> usize {
        3 * bytes::<u32>(working)
            + bytes::<u32>(working + 1)
            + bytes::<(u32, u32)>(working)
            + 3 * bytes::<u32>(slots)
            + bytes::<(u32, u32)>(8 * slots)
            + bytes::<u32>(MAX_ADJACENT)
    }

    fn next_mark(&mut self) -> u32 {
        self.mark_stamp = self.mark_stamp.wrapping_add(1);
        if self.mark_stamp == 0 {
            self.mark.iter_mut().for_each(|m| *m = 0);
            self.mark_stamp = 1;
        }
        self.mark_stamp
    }

    /// Starts a clustering call: empties the dirty marks and the refresh lists.
    pub fn begin(&mut self) {
        self.dirty_stamp = self.dirty_stamp.wrapping_add(1);
        if self.dirty_stamp == 0 {
            self.dirty_mark.iter_mut().for_each(|m| *m = 0);
            self.dirty_stamp = 1;
        }
        self.pairs.clear();
        self.refresh.clear();
    }

    /// True if `s` was already marked dirty in this call; marks it.
    pub fn dirty_seen(&mut self, s: u32) -> bool {
        let m = &mut self.dirty_mark[s as usize];
        let seen = *m == self.dirty_stamp;
        *m = self.dirty_stamp;
        seen
    }
}

impl Clusterer {
    /// Gives each of the `m` clusters a slot (its anchor's, a dissolved one it takes back, or
    /// the smallest free one) and writes members, voxels, snapshots and statistics.
    pub(super) fn assign_slots(
        &mut self,
        map: &mut VoxelMap,
        surface: &mut SurfaceSet,
        arena: &mut SupervoxelArena,
        classes: &ClassMap,
        m: usize,
        report: &mut ClusterReport,
    ) {
        let n = self.graph.len();
        let sc = &mut self.scratch;
        sc.start[..=m].fill(0);
        for u in 0..n {
            sc.start[self.labels[u] as usize + 1] += 1;
        }
        for c in 0..m {
            sc.start[c + 1] += sc.start[c];
        }
        for u in 0..n {
            let c = self.labels[u] as usize;
            sc.order[sc.start[c] as usize] = u as u32;
            sc.start[c] += 1;
        }
        for c in (1..=m).rev() {
            sc.start[c] = sc.start[c - 1];
        }
        sc.start[0] = 0;
        self.retain_dissolved(m);
        // Taken back before any allocation, which could hand one of them to another cluster.
        for c in 0..m {
            let s = self.scratch.retained[c].0;
            if s != NONE && arena.reclaim(s) {
                self.set_role(s, FRESH);
                self.restated[s as usize] = 0;
                report.kept_ids += 1;
            } else {
                self.scratch.retained[c].0 = NONE;
            }
        }
        for c in 0..m {
            let anchor = self.graph.anchor_slot(self.roots[c] as usize);
            let kept = self.scratch.retained[c].0;
            let s = match anchor {
                Some(s) => s,
                None if kept != NONE => kept,
                None => match arena.allocate() {
                    Some(s) => {
                        self.set_role(s, FRESH);
                        self.restated[s as usize] = 0;
                        s
                    }
                    None => {
                        report.refused_clusters += 1;
                        NONE
                    }
                },
            };
            self.scratch.cluster_slot[c] = s;
            self.write_cluster(c, s, map, surface, arena, classes);
        }
    }

    /// Writes cluster `c` into slot `s` (or clears its voxels when `s` is NONE): a fresh slot
    /// starts empty (`claim`), an anchor's keeps its old members; the new ones are linked with
    /// their new snapshots' contributions.
    fn write_cluster(
        &mut self,
        c: usize,
        s: u32,
        map: &mut VoxelMap,
        surface: &mut SurfaceSet,
        arena: &mut SupervoxelArena,
        classes: &ClassMap,
    ) {
        let (lo, hi) = (self.scratch.start[c], self.scratch.start[c + 1]);
        let n = self.graph.len();
        let order = &self.scratch.order[..n];
        for i in lo..hi {
            // The clusters' voxels follow each other in `order`, so look past this one's end:
            // the records twice as far ahead as the voxels, whose addresses they hold.
            if let Some(&later) = order.get(i as usize + 2 * PREFETCH_AHEAD) {
                let slot = self.graph.slot[later as usize];
                surface.prefetch_slot(slot);
                arena.prefetch_links(slot);
            }
            if let Some(&soon) = order.get(i as usize + PREFETCH_AHEAD) {
                let (b, l) = surface.map_position(self.graph.slot[soon as usize]);
                prefetch(&map.block(b).voxels[l]);
            }
            let u = self.scratch.order[i as usize] as usize;
            let slot = self.graph.slot[u];
            let (b, l) = surface.map_position(slot);
            // A new voxel belongs to no list; unlink defensively so sums stay exact.
            let owned = arena.owner(slot).is_some();
            if owned {
                let before = Contribution::of(surface, slot, classes);
                arena.unlink_member(slot, &before);
            }
            let voxel = &mut map.block_mut_keep_masks(b).voxels[l];
            if s == NONE {
                voxel.supervoxel = 0;
                if owned {
                    self.occupancy.count_voxel(surface.voxel_index(slot), false);
                }
                continue;
            }
            if !owned {
                self.occupancy.count_voxel(surface.voxel_index(slot), true);
            }
            voxel.supervoxel = s + 1;
            *surface.snapshot_mut(slot) = Snapshot {
                normal_q: quantise(self.graph.normal[u]),
                tsdf: voxel.tsdf,
                rgb: voxel.rgb,
                label: voxel.label,
            };
            arena.link_member(s, slot, &Contribution::of(surface, slot, classes));
        }
        if s != NONE {
            arena.finish_stats(s, map.voxel_size_m());
            self.push_dirty(s);
        }
    }

    /// For each supervoxel dissolved in this call, the new cluster holding most of its former
    /// members (ties: the lower cluster) takes its slot back when they are more than half of
    /// those members and more than half of the cluster, and the cluster is no anchor's; a
    /// cluster meeting two such takes the one it holds more of (ties: the one dissolved
    /// first). Into `retained`, for clusters `0..m`. Why both halves: the id carries the
    /// supervoxel's label votes (`segment/commit.rs`), which should not pass to a region that
    /// is mostly new, nor to a small part of the old one.
    fn retain_dissolved(&mut self, m: usize) {
        let sc = &mut self.scratch;
        sc.retained[..m].fill((NONE, 0));
        let labels = &self.labels;
        for &(first, end, slot) in &self.dissolved {
            let members = &self.dissolved_members[first as usize..end as usize];
            // One pass: the running counts reach every cluster's final one, ties go lower.
            let (mut best, mut most) = (NONE, 0);
            for &u in members {
                let c = labels[u as usize];
                let k = &mut sc.overlap[c as usize];
                *k += 1;
                if *k > most || (*k == most && c < best) {
                    (best, most) = (c, *k);
                }
            }
            members
                .iter()
                .for_each(|&u| sc.overlap[labels[u as usize] as usize] = 0);
            let Some(&root) = self.roots.get(best as usize) else {
                continue;
            };
            let (c, most) = (best as usize, most as usize);
            let size = (sc.start[c + 1] - sc.start[c]) as usize;
            let fresh = self.graph.anchor_slot(root as usize).is_none();
            let majority = 2 * most > members.len() && 2 * most > size;
            if fresh && majority && most > sc.retained[c].1 as usize {
                sc.retained[c] = (slot, most as u32);
            }
        }
    }

    /// Frees `s`, remembering its neighbours so their arrays drop it.
    pub(super) fn release_slot(&mut self, arena: &mut SupervoxelArena, s: u32) {
        let k = arena.neighbour_count(s);
        for i in 0..k {
            let t = arena.neighbours(s)[i];
            if self.scratch.refresh.len() < self.scratch.refresh.capacity() {
                self.scratch.refresh.push(t);
            }
        }
        self.set_role(s, RELEASED);
        arena.release(s);
    }

    /// Slot holding graph node `v` after assignment (a voxel's cluster, or an anchor).
    #[inline]
    fn node_slot(&self, v: usize) -> u32 {
        match self.graph.anchor_slot(v) {
            Some(s) => s,
            None => self.scratch.cluster_slot[self.labels[v] as usize],
        }
    }

    /// Neighbour arrays: a new cluster's from all its voxels' rows; an old supervoxel (anchor
    /// or outside neighbour) keeps its surviving neighbours and gains the new adjacent ones.
    pub(super) fn refresh_neighbours(&mut self, arena: &mut SupervoxelArena, m: usize) {
        let n = self.graph.len();
        for c in 0..m {
            let s = self.scratch.cluster_slot[c];
            if s == NONE {
                continue;
            }
            let fresh = self.graph.anchor_slot(self.roots[c] as usize).is_none();
            let stamp = self.scratch.next_mark();
            self.scratch.adjacent.clear();
            let (lo, hi) = (self.scratch.start[c], self.scratch.start[c + 1]);
            for i in lo..hi {
                let u = self.scratch.order[i as usize] as usize;
                for k in 0..self.graph.degree[u] as usize {
                    let v = self.graph.rows[u * DEGREE + k] as usize;
                    // A voxel of the same cluster (most of a row): `s` itself.
                    if v < n && self.labels[v] as usize == c {
                        continue;
                    }
                    let t = self.node_slot(v);
                    let old = self.graph.anchor_slot(v).is_some() || !fresh;
                    self.link(arena, s, t, stamp, old);
                }
                for k in 0..self.graph.outside[u] as usize {
                    let t = self.graph.rows[(u + 1) * DEGREE - 1 - k];
                    self.link(arena, s, t, stamp, true);
                }
            }
            if fresh {
                let mut adjacent = core::mem::take(&mut self.scratch.adjacent);
                sort_by_distance(arena, s, &mut adjacent);
                arena.set_neighbours(s, &adjacent);
                self.scratch.adjacent = adjacent;
            }
        }
        self.refresh_outside(arena);
    }

    /// Notes that `s` and `t` are adjacent: into `s`'s list when `s` is new, and as a pair for
    /// the old side's incremental refresh when `old`. The cheap tests come first: most rows
    /// link a cluster to itself or to one it has already met.
    #[inline]
    fn link(&mut self, arena: &SupervoxelArena, s: u32, t: u32, stamp: u32, old: bool) {
        if t == s || t == NONE || self.scratch.mark.get(t as usize) == Some(&stamp) {
            return;
        }
        let live = arena.is_live(t) && self.role(t) != RELEASED;
        if !live || !self.scratch.add_adjacent(s, t, stamp) || !old {
            return;
        }
        let room = self.scratch.pairs.len() + 2 <= self.scratch.pairs.capacity();
        if room {
            self.scratch.pairs.push((t, s));
            self.scratch.pairs.push((s, t));
        }
    }

    /// Old supervoxels next to the clustered region or to a freed slot: keep surviving
    /// neighbours, add new ones, re-sort by centroid distance.
    fn refresh_outside(&mut self, arena: &mut SupervoxelArena) {
        for i in 0..self.scratch.refresh.len() {
            let t = self.scratch.refresh[i];
            if self.scratch.pairs.len() < self.scratch.pairs.capacity() {
                self.scratch.pairs.push((t, NONE));
            }
        }
        self.scratch.pairs.sort_unstable();
        let mut i = 0;
        while i < self.scratch.pairs.len() {
            let t = self.scratch.pairs[i].0;
            let mut j = i;
            while j < self.scratch.pairs.len() && self.scratch.pairs[j].0 == t {
                j += 1;
            }
            if arena.is_live(t) && !matches!(self.role(t), FRESH | RELEASED) {
                let stamp = self.scratch.next_mark();
                self.scratch.adjacent.clear();
                for k in 0..arena.neighbour_count(t) {
                    let e = arena.neighbours(t)[k];
                    if arena.is_live(e) && !matches!(self.role(e), FRESH | RELEASED) {
                        self.scratch.add_adjacent(t, e, stamp);
                    }
                }
                for p in i..j {
                    let s = self.scratch.pairs[p].1;
                    if s != NONE && arena.is_live(s) {
                        self.scratch.add_adjacent(t, s, stamp);
                    }
                }
                let mut list = core::mem::take(&mut self.scratch.adjacent);
                sort_by_distance(arena, t, &mut list);
                arena.set_neighbours(t, &list);
                self.scratch.adjacent = list;
                self.push_dirty(t);
            }
            i = j;
        }
    }
}

impl AssignScratch {
    /// Adds `t` to the adjacency of `s` once per stamp; true if it was new.
    fn add_adjacent(&mut self, s: u32, t: u32, stamp: u32) -> bool {
        if t == s || t == NONE || self.mark[t as usize] == stamp {
            return false;
        }
        self.mark[t as usize] = stamp;
        if self.adjacent.len() < self.adjacent.capacity() {
            self.adjacent.push(t);
        }
        true
    }
}

/// Sorts `list` by centroid distance to `s`, ties by slot (a fixed, thread-free order).
fn sort_by_distance(arena: &SupervoxelArena, s: u32, list: &mut [u32]) {
    let c = arena.centroid_m(s);
    let d2 = |t: u32| {
        let p = arena.centroid_m(t);
        (0..3).map(|a| (p[a] - c[a]) * (p[a] - c[a])).sum::<f32>()
    };
    list.sort_unstable_by(|&a, &b| d2(a).total_cmp(&d2(b)).then(a.cmp(&b)));
}
