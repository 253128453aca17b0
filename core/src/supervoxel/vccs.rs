//! VCCS baseline (Papon et al. 2013, PCL `SupervoxelClustering`; algorithms.md §1.10) on the
//! same working graph, for the paper's "w/o BP" ablation.
//!
//! Seeds: one per occupied R-cell holding at least `0.05·π·(R/2)²/voxel²` voxels (PCL's
//! min_points rule; simplification: counted in the cell rather than by a 0.5·R radius search),
//! at the voxel nearest the cell centre. Expansion: `⌈1.8·R/voxel⌉` rounds; in each round every
//! voxel that joined a supervoxel in the previous round offers that supervoxel to its
//! neighbours, which accept when their distance to its centroid is below their current one;
//! centroids (mean position and colour, normalised mean normal) are updated after each round.
//! Simplification: PCL expands supervoxel by supervoxel; here frontier voxels go in index order.
//! Distance with PCL's class defaults: 1.0·(1 − |n·n|) + 0.4·‖Δp‖/R + 0.1·‖Δrgb‖/255. Voxels
//! no seed reaches become one supervoxel per connected component.
//!
//! Anchors (old supervoxels next to the new voxels, see `cluster.rs`) are supervoxels already
//! grown, with fixed centroids: before the first round each voxel next to one takes the nearest
//! anchor (unless it is a seed) and joins the frontier, so old supervoxels keep growing.

use super::graph::{Metric, WorkGraph};
use crate::error::Result;
use crate::mem::{bytes, filled, reserved};
use alloc::vec::Vec;

const NONE: u32 = u32::MAX;

/// VCCS metric weights (PCL `SupervoxelClustering` defaults).
pub(crate) fn vccs_metric(supervoxel_size_m: f32) -> Metric {
    Metric {
        normal: 1.0,
        spatial_per_m: 0.4 / supervoxel_size_m,
        colour: 0.1 / 255.0,
    }
}

/// PCL's min_points for seeds, 0.05·π·(R/2)²/voxel² (1/20 of a planar R-disc).
pub(crate) fn min_points(supervoxel_size_m: f32, voxel_size_m: f32) -> usize {
    let r_vox = supervoxel_size_m / voxel_size_m;
    (0.05 * core::f32::consts::PI * 0.25 * r_vox * r_vox) as usize
}

/// Scratch for VCCS, sized at construction.
pub(crate) struct VccsScratch {
    best: Vec<f32>,
    frontier: Vec<u32>,
    next: Vec<u32>,
    seen: Vec<u32>,
    stamp: u32,
    centroid: Vec<[[f32; 3]; 3]>,
    sums: Vec<[f32; 10]>,
    remap: Vec<u32>,
}

impl VccsScratch {
    /// Room for `capacity` voxels and `nodes` ≥ `capacity` graph nodes.
    pub fn new(capacity: usize, nodes: usize) -> Result<Self> {
        Ok(VccsScratch {
            best: filled(capacity, 0.0)?,
            frontier: reserved(capacity)?,
            next: reserved(capacity)?,
            seen: filled(capacity, 0)?,
            stamp: 0,
            centroid: filled(capacity, [[0.0; 3]; 3])?,
            sums: filled(capacity, [0.0; 10])?,
            remap: filled(nodes, 0)?,
        })
    }

    /// Bytes [`VccsScratch::new`] allocates.
    pub fn memory_bytes(capacity: usize, nodes: usize) -> usize {
        bytes::<f32>(capacity)
            + 3 * bytes::<u32>(capacity)
            + bytes::<[[f32; 3]; 3]>(capacity)
            + bytes::<[f32; 10]>(capacity)
            + bytes::<u32>(nodes)
    }

    fn next_stamp(&mut self) -> u32 {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.seen.iter_mut().for_each(|v| *v = 0);
            self.stamp = 1;
        }
        self.stamp
    }
}

/// Sizes of one VCCS call.
#[derive(Debug, Clone, Copy)]
pub(crate) struct VccsParams {
    /// R (the seed resolution), metres.
    pub supervoxel_size_m: f32,
    /// Voxel edge, metres.
    pub voxel_size_m: f32,
    /// Voxels an R-cell needs to seed: PCL's [`min_points`] for a full clustering. A
    /// progressive call asks for half the nominal size instead: with PCL's rule (6 voxels at
    /// 2 cm) every cell the new band of a frame crosses seeded its own supervoxel, and a
    /// 40-frame stream ended with 5× the supervoxels of BP and a size CV of 1.4.
    pub min_seed_points: usize,
}

/// Clusters by seeded region growing; `cells` holds (R-cell key, voxel) sorted by key (from
/// the caller's grid sampling). Writes a compact cluster index per voxel and the root node of
/// each cluster into `roots` (as `bp.rs`: a node `>= g.len()` is an anchor); returns the count.
pub(crate) fn cluster_vccs(
    g: &WorkGraph,
    cells: &[(u64, u32)],
    p: &VccsParams,
    sc: &mut VccsScratch,
    labels: &mut [u32],
    roots: &mut [u32],
) -> usize {
    let n = g.len();
    let m = vccs_metric(p.supervoxel_size_m);
    labels[..n].iter_mut().for_each(|l| *l = NONE);
    sc.frontier.clear();
    let seeds = plant_seeds(g, cells, p.min_seed_points, sc, labels);
    attach_to_anchors(g, &m, sc, labels);
    sc.frontier.sort_unstable();
    let rounds = expansion_rounds(p.supervoxel_size_m, p.voxel_size_m);
    for _ in 0..rounds {
        if sc.frontier.is_empty() {
            break;
        }
        expand(g, &m, sc, labels);
        update_centroids(g, labels, seeds as usize, sc);
        sc.next.sort_unstable();
        core::mem::swap(&mut sc.frontier, &mut sc.next);
    }
    label_leftovers(g, labels, seeds, sc);
    super::exchange::compact(labels, n, g.nodes(), &mut sc.remap, roots)
}

/// Seeds one supervoxel per R-cell holding at least `min_points` voxels (at the voxel
/// nearest the cell's centre) and puts the seeds on the frontier; returns the seed count.
fn plant_seeds(
    g: &WorkGraph,
    cells: &[(u64, u32)],
    min_points: usize,
    sc: &mut VccsScratch,
    labels: &mut [u32],
) -> u32 {
    let mut seeds = 0u32;
    let mut i = 0;
    while i < cells.len() {
        let key = cells[i].0;
        let mut j = i;
        while j < cells.len() && cells[j].0 == key {
            j += 1;
        }
        if j - i >= min_points.max(1) {
            let seed = cell_seed(g, &cells[i..j]);
            labels[seed as usize] = seeds;
            sc.best[seed as usize] = 0.0;
            let s = seed as usize;
            sc.centroid[seeds as usize] = [g.pos_m[s], g.normal[s], g.rgb[s]];
            sc.frontier.push(seed);
            seeds += 1;
        }
        i = j;
    }
    seeds
}

/// Gives every unseeded voxel beside an anchor (a live supervoxel outside the working set)
/// the nearest such anchor and puts it on the frontier, so anchors grow like seeds.
fn attach_to_anchors(g: &WorkGraph, m: &Metric, sc: &mut VccsScratch, labels: &mut [u32]) {
    let n = g.len();
    for (u, label) in labels[..n].iter_mut().enumerate() {
        if *label != NONE {
            continue;
        }
        for &v in g.neighbours(u) {
            let a = v as usize;
            if a < n {
                continue;
            }
            let d = m.voxels(g, u, a);
            if *label == NONE || d < sc.best[u] {
                (*label, sc.best[u]) = (v, d);
            }
        }
        if *label != NONE {
            sc.frontier.push(u as u32);
        }
    }
}

/// One expansion round: each frontier voxel offers its cluster to its neighbours, which take
/// the nearest offer (against the cluster's centroid, or the anchor's own features); the
/// voxels that changed form the next frontier in `sc.next`.
fn expand(g: &WorkGraph, m: &Metric, sc: &mut VccsScratch, labels: &mut [u32]) {
    let n = g.len();
    let stamp = sc.next_stamp();
    sc.next.clear();
    for fi in 0..sc.frontier.len() {
        let u = sc.frontier[fi] as usize;
        let c = labels[u];
        let [cp, cn, cc] = match c as usize {
            a if a >= n => [&g.pos_m[a], &g.normal[a], &g.rgb[a]],
            s => {
                let [p, q, r] = &sc.centroid[s];
                [p, q, r]
            }
        };
        for &v in g.neighbours(u) {
            let vi = v as usize;
            if vi >= n || labels[vi] == c {
                continue;
            }
            let d = m.between([&g.pos_m[vi], cp], [&g.normal[vi], cn], [&g.rgb[vi], cc]);
            if labels[vi] == NONE || d < sc.best[vi] {
                labels[vi] = c;
                sc.best[vi] = d;
                if sc.seen[vi] != stamp {
                    sc.seen[vi] = stamp;
                    sc.next.push(v);
                }
            }
        }
    }
}

/// The seed of one R-cell (its (key, voxel) entries): the voxel nearest the cell's centroid,
/// ties to the lower index.
pub(super) fn cell_seed(g: &WorkGraph, cell: &[(u64, u32)]) -> u32 {
    let mut centre = [0.0f32; 3];
    for &(_, u) in cell {
        let p = g.pos_m[u as usize];
        (0..3).for_each(|a| centre[a] += p[a]);
    }
    let c = centre.map(|x| x / cell.len().max(1) as f32);
    let d2 = |u: u32| {
        let p = g.pos_m[u as usize];
        (0..3).map(|a| (p[a] - c[a]) * (p[a] - c[a])).sum::<f32>()
    };
    cell.iter()
        .map(|&(_, u)| u)
        .min_by(|&a, &b| d2(a).total_cmp(&d2(b)).then(a.cmp(&b)))
        .unwrap_or(0)
}

/// VCCS's expansion rounds at R: `⌈1.8·R/voxel⌉`.
pub(crate) fn expansion_rounds(supervoxel_size_m: f32, voxel_size_m: f32) -> usize {
    libm::ceilf(1.8 * (supervoxel_size_m / voxel_size_m)) as usize
}

/// Mean position, colour and normalised mean normal of each supervoxel.
fn update_centroids(g: &WorkGraph, labels: &[u32], count: usize, sc: &mut VccsScratch) {
    sc.sums[..count].iter_mut().for_each(|s| *s = [0.0; 10]);
    for (u, &l) in labels[..g.len()].iter().enumerate() {
        if l as usize >= count {
            continue;
        }
        let s = &mut sc.sums[l as usize];
        for a in 0..3 {
            s[a] += g.pos_m[u][a];
            s[3 + a] += g.normal[u][a];
            s[6 + a] += g.rgb[u][a];
        }
        s[9] += 1.0;
    }
    for (c, s) in sc.centroid[..count].iter_mut().zip(&sc.sums[..count]) {
        if s[9] == 0.0 {
            continue;
        }
        let len = libm::sqrtf(s[3] * s[3] + s[4] * s[4] + s[5] * s[5]).max(1e-12);
        *c = [
            [s[0] / s[9], s[1] / s[9], s[2] / s[9]],
            [s[3] / len, s[4] / len, s[5] / len],
            [s[6] / s[9], s[7] / s[9], s[8] / s[9]],
        ];
    }
}

/// Gives each connected component of unreached voxels its own label.
fn label_leftovers(g: &WorkGraph, labels: &mut [u32], mut next: u32, sc: &mut VccsScratch) {
    for start in 0..g.len() {
        if labels[start] != NONE {
            continue;
        }
        labels[start] = next;
        sc.frontier.clear();
        sc.frontier.push(start as u32);
        while let Some(u) = sc.frontier.pop() {
            for &v in g.neighbours(u as usize) {
                if (v as usize) < g.len() && labels[v as usize] == NONE {
                    labels[v as usize] = next;
                    sc.frontier.push(v);
                }
            }
        }
        next += 1;
    }
}
