//! Writing one clustering result back: slots with stable ids (old slot kept if unused, else the
//! smallest free one), member lists, voxel `supervoxel` fields and snapshots, statistics, and
//! the K-neighbour arrays of the new clusters and of the supervoxels around them.
//!
//! Neighbour refresh outside the working set is incremental: a supervoxel next to the region
//! keeps its previous neighbours that still exist and were not re-clustered, gains the new
//! adjacent clusters, and is re-sorted by centroid distance. An adjacent supervoxel it had
//! already dropped beyond K stays dropped (it was farther than the K kept).

use super::arena::SupervoxelArena;
use super::cluster::{ClusterReport, Clusterer, ABSORBED, CLAIMED, FRESH, RELEASED, TOUCHED};
use super::surface::{Snapshot, SurfaceSet};
use crate::labels::ClassMap;
use crate::map::VoxelMap;
use alloc::vec;
use alloc::vec::Vec;

const NONE: u32 = u32::MAX;
/// Distinct adjacent supervoxels considered per cluster.
const MAX_ADJACENT: usize = 128;

/// Scratch for assignment, sized at construction.
pub(crate) struct AssignScratch {
    order: Vec<u32>,
    start: Vec<u32>,
    cluster_slot: Vec<u32>,
    vote: Vec<u32>,
    mark: Vec<u32>,
    mark_stamp: u32,
    dirty_mark: Vec<u32>,
    dirty_stamp: u32,
    adjacent: Vec<u32>,
    pairs: Vec<(u32, u32)>,
    refresh: Vec<u32>,
    hist: [u32; 256],
}

impl AssignScratch {
    pub fn new(working: usize, slots: usize) -> Self {
        AssignScratch {
            order: vec![0; working],
            start: vec![0; working + 1],
            cluster_slot: vec![NONE; working],
            vote: vec![0; slots],
            mark: vec![0; slots],
            mark_stamp: 0,
            dirty_mark: vec![0; slots],
            dirty_stamp: 1,
            adjacent: Vec::with_capacity(MAX_ADJACENT),
            pairs: Vec::with_capacity(8 * slots),
            refresh: Vec::with_capacity(slots),
            hist: [0; 256],
        }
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

    /// Recomputes `s`'s statistics from its member list; returns the member count.
    pub fn restat(
        &mut self,
        s: u32,
        map: &VoxelMap,
        surface: &SurfaceSet,
        arena: &mut SupervoxelArena,
        classes: &ClassMap,
    ) -> u32 {
        let mut sums = [[0.0f32; 3]; 3];
        let mut count = 0;
        self.hist[..classes.len()].fill(0);
        let size = map.voxel_size_m();
        for m in arena.members(s) {
            let v = surface.voxel_index(m);
            let (b, l) = surface.map_position(m);
            let voxel = &map.block(b).voxels[l];
            let n = surface.normal(m);
            for a in 0..3 {
                sums[0][a] += v[a] as f32 * size;
                sums[1][a] += n[a];
                sums[2][a] += voxel.rgb[a] as f32;
            }
            if let Some(c) = classes.index(voxel.label) {
                self.hist[c] += 1;
            }
            count += 1;
        }
        arena.set_stats(s, &sums, count, &self.hist);
        count
    }
}

impl Clusterer {
    /// Gives each of the `m` clusters a slot and writes members, voxels, snapshots and stats.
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
        // Pass 1: each cluster claims the absorbed slot holding most of its voxels, if free.
        for c in 0..m {
            let stamp = self.scratch.next_mark();
            let (mut best, mut best_votes) = (NONE, 0u32);
            let (lo, hi) = (self.scratch.start[c], self.scratch.start[c + 1]);
            for i in lo..hi {
                let u = self.scratch.order[i as usize] as usize;
                let (b, l) = surface.map_position(self.graph.slot[u]);
                let Some(old) = map.block(b).voxels[l].supervoxel.checked_sub(1) else {
                    continue;
                };
                if self.role(old) != ABSORBED {
                    continue;
                }
                let sc = &mut self.scratch;
                if sc.mark[old as usize] != stamp {
                    sc.mark[old as usize] = stamp;
                    sc.vote[old as usize] = 0;
                }
                sc.vote[old as usize] += 1;
                let v = sc.vote[old as usize];
                if v > best_votes || (v == best_votes && old < best) {
                    (best, best_votes) = (old, v);
                }
            }
            self.scratch.cluster_slot[c] = best;
            if best != NONE {
                self.set_role(best, CLAIMED);
            }
        }
        for ci in 0..self.candidates.len() {
            let s = self.candidates[ci];
            if self.role(s) == ABSORBED {
                self.release_slot(arena, s);
                report.released += 1;
            }
        }
        // Pass 2: unclaimed clusters take the smallest free slot; write everything.
        for c in 0..m {
            let mut s = self.scratch.cluster_slot[c];
            if s == NONE {
                s = match arena.allocate() {
                    Some(s) => {
                        self.set_role(s, FRESH);
                        s
                    }
                    None => {
                        report.refused_clusters += 1;
                        NONE
                    }
                };
                self.scratch.cluster_slot[c] = s;
            }
            self.write_cluster(c, s, map, surface, arena, classes);
        }
    }

    /// Writes cluster `c` into slot `s` (or clears its voxels when `s` is NONE).
    fn write_cluster(
        &mut self,
        c: usize,
        s: u32,
        map: &mut VoxelMap,
        surface: &mut SurfaceSet,
        arena: &mut SupervoxelArena,
        classes: &ClassMap,
    ) {
        if s != NONE {
            arena.clear_members(s);
        }
        let (lo, hi) = (self.scratch.start[c], self.scratch.start[c + 1]);
        for i in lo..hi {
            let u = self.scratch.order[i as usize] as usize;
            let slot = self.graph.slot[u];
            let (b, l) = surface.map_position(slot);
            let voxel = &mut map.block_mut(b).voxels[l];
            if s == NONE {
                voxel.supervoxel = 0;
                continue;
            }
            voxel.supervoxel = s + 1;
            let nrm = self.graph.normal[u];
            surface.snapshot[slot as usize] = Snapshot {
                normal_q: nrm.map(|x| libm::roundf(x * 127.0) as i8),
                tsdf: voxel.tsdf,
                rgb: voxel.rgb,
                label: voxel.label,
            };
            arena.push_member(s, slot);
        }
        if s != NONE {
            self.scratch.restat(s, map, surface, arena, classes);
            self.push_dirty(s);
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

    /// Neighbour arrays of the new clusters, then of the supervoxels around them.
    pub(super) fn refresh_neighbours(&mut self, arena: &mut SupervoxelArena, m: usize) {
        for c in 0..m {
            let s = self.scratch.cluster_slot[c];
            if s == NONE {
                continue;
            }
            let stamp = self.scratch.next_mark();
            self.scratch.adjacent.clear();
            let (lo, hi) = (self.scratch.start[c], self.scratch.start[c + 1]);
            for i in lo..hi {
                let u = self.scratch.order[i as usize] as usize;
                for &v in self.graph.neighbours(u) {
                    let t = self.scratch.cluster_slot[self.labels[v as usize] as usize];
                    self.scratch.add_adjacent(s, t, stamp);
                }
                for &t in self.graph.outside_neighbours(u) {
                    let live = arena.is_live(t) && self.role(t) != RELEASED;
                    let room = self.scratch.pairs.len() < self.scratch.pairs.capacity();
                    if live && self.scratch.add_adjacent(s, t, stamp) && room {
                        self.scratch.pairs.push((t, s));
                    }
                }
            }
            let mut adjacent = core::mem::take(&mut self.scratch.adjacent);
            sort_by_distance(arena, s, &mut adjacent);
            arena.set_neighbours(s, &adjacent);
            self.scratch.adjacent = adjacent;
        }
        self.refresh_outside(arena);
    }

    /// Supervoxels next to the re-clustered region: keep surviving neighbours, add new ones.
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
            let role = self.role(t);
            if arena.is_live(t) && (role == 0 || role == TOUCHED) {
                let stamp = self.scratch.next_mark();
                self.scratch.adjacent.clear();
                for k in 0..arena.neighbour_count(t) {
                    let e = arena.neighbours(t)[k];
                    let r = self.role(e);
                    if arena.is_live(e) && (r == 0 || r == TOUCHED) {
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
