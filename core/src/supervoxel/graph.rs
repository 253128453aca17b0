//! The working set of one clustering call and its voxel adjacency graph: the 26-neighbourhood
//! of on-surface voxels found through the map's per-block neighbour tables (no kd-tree: the
//! grid is the index). Rows have a fixed stride of 26: in-set neighbours (node indices) from
//! the front, supervoxel slots of out-of-set neighbours from the back; rows are written in
//! parallel, one per voxel.
//!
//! Nodes `0..len()` are the working voxels; nodes `len()..nodes()` are anchors, old supervoxels
//! next to them that stand in as one node each (centroid, mean normal and colour, member count;
//! see `bp.rs`). [`WorkGraph::link_anchors`] moves a row's out-of-set entries that belong to an
//! anchor into its in-set front.

use super::surface::SurfaceSet;
use crate::cpu::PREFETCH_AHEAD;
use crate::error::Result;
use crate::map::{Block, NearBlocks, VoxelMap};
use crate::mem::{bytes, filled, reserved};
use crate::par;
use alloc::vec::Vec;

/// Neighbours of a voxel in the 26-neighbourhood.
pub(crate) const DEGREE: usize = 26;

/// The distance of algorithms.md §1.2 (SVNet's colour-aware metric):
/// d = w_n (1 − |n_a·n_b|) + w_s ‖p_a − p_b‖ / R + w_c ‖c_a − c_b‖.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Metric {
    pub normal: f32,
    pub spatial_per_m: f32,
    pub colour: f32,
}

impl Metric {
    #[inline]
    pub fn between(&self, p: [&[f32; 3]; 2], n: [&[f32; 3]; 2], c: [&[f32; 3]; 2]) -> f32 {
        let dot = n[0][0] * n[1][0] + n[0][1] * n[1][1] + n[0][2] * n[1][2];
        let sq = |a: &[f32; 3], b: &[f32; 3]| {
            let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
            libm::sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        };
        self.normal * (1.0 - libm::fabsf(dot))
            + self.spatial_per_m * sq(p[0], p[1])
            + self.colour * sq(c[0], c[1])
    }

    /// Distance between working voxels `a` and `b`.
    #[inline]
    pub fn voxels(&self, g: &WorkGraph, a: usize, b: usize) -> f32 {
        self.between(
            [&g.pos_m[a], &g.pos_m[b]],
            [&g.normal[a], &g.normal[b]],
            [&g.rgb[a], &g.rgb[b]],
        )
    }
}

/// Working voxels with features and adjacency rows.
pub(crate) struct WorkGraph {
    pub slot: Vec<u32>,
    pub pos_m: Vec<[f32; 3]>,
    pub normal: Vec<[f32; 3]>,
    pub rgb: Vec<[f32; 3]>,
    /// In-set neighbours per voxel (front of the row); 0 for anchors.
    pub degree: Vec<u8>,
    /// Out-of-set supervoxel neighbours per voxel (back of the row).
    pub outside: Vec<u8>,
    pub rows: Vec<u32>,
    /// Arena slot and member count of each anchor.
    anchors: Vec<(u32, u32)>,
    /// Per surface slot: [stamp, local index]; in the set when the stamp is current. One pair
    /// so a look-up is one cache miss (the table spans the whole surface set).
    member: Vec<[u32; 2]>,
    stamp: u32,
}

impl WorkGraph {
    /// Room for `capacity` voxels and `anchors` anchors drawn from a surface set of
    /// `surface_capacity` slots.
    pub fn new(capacity: usize, anchors: usize, surface_capacity: usize) -> Result<Self> {
        let nodes = capacity + anchors;
        Ok(WorkGraph {
            slot: reserved(capacity)?,
            pos_m: filled(nodes, [0.0; 3])?,
            normal: filled(nodes, [0.0; 3])?,
            rgb: filled(nodes, [0.0; 3])?,
            degree: filled(nodes, 0)?,
            outside: filled(capacity, 0)?,
            rows: filled(capacity * DEGREE, 0)?,
            anchors: reserved(anchors)?,
            member: filled(surface_capacity, [0; 2])?,
            stamp: 0,
        })
    }

    /// Bytes [`WorkGraph::new`] allocates.
    pub fn memory_bytes(capacity: usize, anchors: usize, surface_capacity: usize) -> usize {
        let nodes = capacity + anchors;
        bytes::<u32>(capacity)
            + 3 * bytes::<[f32; 3]>(nodes)
            + bytes::<u8>(nodes)
            + bytes::<u8>(capacity)
            + bytes::<u32>(capacity * DEGREE)
            + bytes::<(u32, u32)>(anchors)
            + bytes::<[u32; 2]>(surface_capacity)
    }

    pub fn len(&self) -> usize {
        self.slot.len()
    }

    /// Anchors.
    pub fn anchor_count(&self) -> usize {
        self.anchors.len()
    }

    /// Voxels and anchors.
    pub fn nodes(&self) -> usize {
        self.slot.len() + self.anchors.len()
    }

    /// Voxels a node stands for: 1, or an anchor's member count.
    #[inline]
    pub fn node_size(&self, u: usize) -> u32 {
        u.checked_sub(self.slot.len())
            .map_or(1, |a| self.anchors[a].1)
    }

    /// Arena slot of anchor node `u`, if `u` is an anchor.
    #[inline]
    pub fn anchor_slot(&self, u: usize) -> Option<u32> {
        let a = u.checked_sub(self.slot.len())?;
        self.anchors.get(a).map(|&(s, _)| s)
    }

    /// Adds an anchor for arena slot `slot` after the voxels; its node index, or `None` when
    /// full. `features` = centroid (m), unit normal, RGB.
    pub fn push_anchor(&mut self, slot: u32, count: u32, features: [[f32; 3]; 3]) -> Option<u32> {
        if self.anchors.len() >= self.anchors.capacity() {
            return None;
        }
        let u = self.nodes();
        [self.pos_m[u], self.normal[u], self.rgb[u]] = features;
        self.degree[u] = 0;
        self.anchors.push((slot, count));
        Some(u as u32)
    }

    /// Moves each row's out-of-set entries for which `node_of(slot)` names an anchor node into
    /// the row's in-set front (repeats are kept; they are harmless to fusion and exchange).
    pub fn link_anchors(&mut self, node_of: impl Fn(u32) -> Option<u32>) {
        for u in 0..self.slot.len() {
            let row = &mut self.rows[u * DEGREE..(u + 1) * DEGREE];
            let (mut front, o) = (self.degree[u] as usize, self.outside[u] as usize);
            let mut back = [0u32; DEGREE];
            back[..o].copy_from_slice(&row[DEGREE - o..]);
            let mut kept = 0;
            for i in 0..o {
                let t = back[i];
                match node_of(t) {
                    Some(node) => {
                        row[front] = node;
                        front += 1;
                    }
                    None => {
                        back[kept] = t;
                        kept += 1;
                    }
                }
            }
            row[DEGREE - kept..].copy_from_slice(&back[..kept]);
            self.degree[u] = front as u8;
            self.outside[u] = kept as u8;
        }
    }

    /// Empties the set (O(1): membership is stamped).
    pub fn clear(&mut self) {
        self.slot.clear();
        self.anchors.clear();
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.member.iter_mut().for_each(|m| m[0] = 0);
            self.stamp = 1;
        }
    }

    /// Local index of surface slot `slot`, if in the set.
    #[inline]
    pub fn local(&self, slot: u32) -> Option<u32> {
        local_in(&self.member, self.stamp, slot)
    }

    /// Asks the cache for `slot`'s membership entry (see `SurfaceSet::prefetch_slot`).
    #[inline]
    pub fn prefetch_member(&self, slot: u32) {
        crate::cpu::prefetch_at(&self.member, slot as usize);
    }

    /// Adds `slot`; false when full (already present counts as added). Voxels come before
    /// anchors: none is added once an anchor is.
    pub fn push(&mut self, slot: u32) -> bool {
        if self.local(slot).is_some() {
            return true;
        }
        if self.slot.len() >= self.slot.capacity() || !self.anchors.is_empty() {
            return false;
        }
        let i = slot as usize;
        self.member[i] = [self.stamp, self.slot.len() as u32];
        self.slot.push(slot);
        true
    }

    /// In-set neighbours of `u`.
    #[inline]
    pub fn neighbours(&self, u: usize) -> &[u32] {
        &self.rows[u * DEGREE..u * DEGREE + self.degree[u] as usize]
    }

    /// Supervoxel slots of `u`'s out-of-set surface neighbours (may repeat).
    #[inline]
    pub fn outside_neighbours(&self, u: usize) -> &[u32] {
        let end = (u + 1) * DEGREE;
        &self.rows[end - self.outside[u] as usize..end]
    }

    /// Fills features and adjacency rows for every voxel in the set, in parallel, one task
    /// per voxel.
    pub fn build_graph(&mut self, map: &VoxelMap, surface: &SurfaceSet) {
        let s = map.voxel_size_m();
        let n = self.slot.len();
        let (rows, _) = self.rows[..n * DEGREE].as_chunks_mut::<DEGREE>();
        let outputs = (
            rows,
            &mut self.degree[..n],
            &mut self.outside[..n],
            &mut self.pos_m[..n],
            &mut self.normal[..n],
            &mut self.rgb[..n],
        );
        let lookup = Lookup {
            slot: &self.slot,
            member: &self.member,
            stamp: self.stamp,
        };
        par::for_each_part(outputs, 256, &|u, out| {
            let (row, degree, outside, pos_m, normal, rgb) = out;
            if let Some(&later) = lookup.slot.get(u + PREFETCH_AHEAD) {
                surface.prefetch_slot(later);
            }
            let slot = lookup.slot[u];
            let (b, l) = surface.map_position(slot);
            [*pos_m, *normal, *rgb] = [
                surface.voxel_index(slot).map(|c| c as f32 * s),
                surface.normal(slot),
                map.block(b).voxels[l].rgb.map(f32::from),
            ];
            *row = [0; DEGREE];
            (*degree, *outside) = lookup.neighbour_row(map, surface, (b, l), row);
        });
    }
}

/// Local index of surface slot `slot` in a set whose membership table is `member` (see
/// [`WorkGraph`]) and whose current stamp is `stamp`.
#[inline]
fn local_in(member: &[[u32; 2]], stamp: u32, slot: u32) -> Option<u32> {
    member
        .get(slot as usize)
        .and_then(|&[s, local]| (s == stamp).then_some(local))
}

/// Read-only view of the set membership, shared by the row tasks.
struct Lookup<'a> {
    slot: &'a [u32],
    member: &'a [[u32; 2]],
    stamp: u32,
}

impl Lookup<'_> {
    #[inline]
    fn local(&self, slot: u32) -> Option<u32> {
        local_in(self.member, self.stamp, slot)
    }

    /// The row of the voxel at `(home, l)` (block, local index); returns (in-set count,
    /// out-of-set count).
    #[inline]
    fn neighbour_row(
        &self,
        map: &VoxelMap,
        surface: &SurfaceSet,
        (home, l): (u32, usize),
        row: &mut [u32; DEGREE],
    ) -> (u8, u8) {
        let near = map.near_blocks(home);
        let local = Block::local_coords(l).map(|c| c as i32);
        let (mut front, mut back) = (0usize, DEGREE);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if dx == 0 && dy == 0 && dz == 0 {
                        continue;
                    }
                    let w = [local[0] + dx, local[1] + dy, local[2] + dz];
                    // Block offset −1, 0 or +1 per axis (arithmetic shift), and the local index.
                    let Some(b) = near.get(NearBlocks::slot(w.map(|c| c >> 3))) else {
                        continue;
                    };
                    let l = Block::local_index(
                        (w[0] & 7) as usize,
                        (w[1] & 7) as usize,
                        (w[2] & 7) as usize,
                    );
                    let Some(slot) = surface.slot_at(b, l) else {
                        continue;
                    };
                    if let Some(local) = self.local(slot) {
                        row[front] = local;
                        front += 1;
                    } else {
                        let sv = map.block(b).voxels[l].supervoxel;
                        if sv != 0 {
                            back -= 1;
                            row[back] = sv - 1;
                        }
                    }
                }
            }
        }
        (front as u8, (DEGREE - back) as u8)
    }
}

/// Test support for the clustering tests.
#[cfg(test)]
impl WorkGraph {
    /// Working voxels `0..n` in a chain, each linked to `u − 1` and `u + 1`, with features
    /// `features(u)` (position, normal, colour), and room for `anchors` anchors.
    pub(crate) fn chain(
        n: usize,
        anchors: usize,
        features: impl Fn(usize) -> [[f32; 3]; 3],
    ) -> Self {
        let mut g = WorkGraph::new(n, anchors, n).unwrap();
        g.clear();
        for u in 0..n {
            assert!(g.push(u as u32));
            [g.pos_m[u], g.normal[u], g.rgb[u]] = features(u);
            let mut d = 0;
            for v in [u.wrapping_sub(1), u + 1] {
                if v < n {
                    g.rows[u * DEGREE + d] = v as u32;
                    d += 1;
                }
            }
            g.degree[u] = d as u8;
        }
        g
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MapConfig;

    /// The row of voxel `u` from world voxel indices through the block hash (independent of
    /// `neighbour_row`'s block-relative arithmetic): in-set neighbours in the order dz, dy, dx,
    /// then out-of-set supervoxels in reverse order, as the row stores them from its back.
    fn probed_row(g: &WorkGraph, map: &VoxelMap, surface: &SurfaceSet, u: usize) -> Vec<u32> {
        let v = surface.voxel_index(g.slot[u]);
        let (mut inside, mut outside) = (Vec::new(), Vec::new());
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let w = [v[0] + dx, v[1] + dy, v[2] + dz];
                    let Some(slot) = surface.slot_of(map, w).filter(|_| w != v) else {
                        continue;
                    };
                    match g.local(slot) {
                        Some(local) => inside.push(local),
                        None => match map.voxel(w).unwrap().supervoxel {
                            0 => {}
                            sv => outside.push(sv - 1),
                        },
                    }
                }
            }
        }
        outside.reverse();
        [inside, outside].concat()
    }

    #[test]
    fn adjacency_rows_match_probing_every_neighbour_by_world_index() {
        let mut map = VoxelMap::new(&MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 16,
        })
        .unwrap();
        // 2 × 2 × 2 blocks, so every face and edge of block 0 has a neighbour block, and one
        // block apart, so some neighbours are missing.
        let coords: Vec<[i32; 3]> = (0..8)
            .map(|k| [k & 1, (k >> 1) & 1, (k >> 2) & 1])
            .chain([[3, 0, 0]])
            .collect();
        let blocks: Vec<u32> = coords
            .iter()
            .map(|&c| match map.find_or_allocate(c) {
                crate::map::BlockSlot::Allocated(b) => b,
                other => panic!("{other:?}"),
            })
            .collect();
        let mut surface = SurfaceSet::new(8192, map.capacity()).unwrap();
        let mut g = WorkGraph::new(4096, 16, surface.capacity()).unwrap();
        g.clear();
        let hash = |b: u32, l: usize| (b as usize * 512 + l).wrapping_mul(2_654_435_761) >> 7;
        for (&b, &c) in blocks.iter().zip(&coords) {
            for l in 0..512 {
                let h = hash(b, l);
                // Every voxel may carry a supervoxel id: the row must ignore it for voxels in
                // the set (they are in the front) and for voxels off the surface.
                if h % 3 == 0 {
                    map.block_mut(b).voxels[l].supervoxel = (h % 40) as u32 + 1;
                }
                if h % 5 < 2 {
                    let slot = surface.insert(b, c, l).unwrap();
                    if h % 7 < 4 {
                        assert!(g.push(slot));
                    }
                }
            }
        }
        assert!(g.len() > 500);
        g.build_graph(&map, &surface);
        let mut both = 0;
        for u in 0..g.len() {
            let (d, o) = (g.degree[u] as usize, g.outside[u] as usize);
            let row = [g.neighbours(u), g.outside_neighbours(u)].concat();
            assert_eq!(row, probed_row(&g, &map, &surface, u), "voxel {u}");
            both += usize::from(d > 0 && o > 0);
        }
        assert!(both > 100, "rows with both kinds of neighbour: {both}");
    }
}
