//! Boundary-preserving clustering (Lin et al. 2018, algorithms.md §1.4-1.8) on a working graph:
//! fusion of union-find regions under a doubling λ, then exchange refinement of boundary voxels.
//!
//! Departures, each from the paper or a [DESIGN] gap: λ starts at 8·λ₀ (paper §3.1); exchange
//! sweeps stop once fewer than `exchange_min_changes` voxels move (paper); the graph is the
//! 26-neighbourhood, not a kNN graph; a merge or exchange move is refused when the supervoxel
//! would exceed `max_size_ratio · N/K` voxels (the size rule of §1.8); fusion stops at K, or
//! after a pass in which only the size rule refused merges (K unreachable), or after
//! [`MAX_PASSES`] passes (Lin caps λ for the same reason, issue #6).

use super::graph::{Metric, WorkGraph, DEGREE};
use alloc::vec;
use alloc::vec::Vec;

/// Fusion passes at most (λ grows by 2^MAX_PASSES).
pub(crate) const MAX_PASSES: usize = 48;
/// Exchange sweeps at most.
const MAX_SWEEPS: usize = 32;
const NONE: u32 = u32::MAX;

/// Scratch for fusion and exchange, sized for the working set at construction.
pub(crate) struct BpScratch {
    parent: Vec<u32>,
    size: Vec<u32>,
    visited: Vec<u32>,
    stamp: u32,
    queue: Vec<u32>,
    reps: Vec<u32>,
    list_start: Vec<u32>,
    list_len: Vec<u32>,
    list_pool: Vec<u8>,
    pools: [Vec<u32>; 2],
    dist: Vec<f32>,
    active: Vec<u32>,
    next: Vec<u32>,
    pub min_dist: Vec<f32>,
    /// Adjacency entries dropped because a pool was full (never seen in tests; counted).
    pub truncated: u32,
}

/// Pool id meaning "the list is the graph row itself".
const GRAPH: u8 = 2;

impl BpScratch {
    pub fn new(capacity: usize) -> Self {
        BpScratch {
            parent: vec![0; capacity],
            size: vec![0; capacity],
            visited: vec![0; capacity],
            stamp: 0,
            queue: Vec::with_capacity(capacity),
            reps: Vec::with_capacity(capacity),
            list_start: vec![0; capacity],
            list_len: vec![0; capacity],
            list_pool: vec![GRAPH; capacity],
            pools: [
                Vec::with_capacity(capacity * DEGREE),
                Vec::with_capacity(capacity * DEGREE),
            ],
            dist: vec![0.0; capacity],
            active: Vec::with_capacity(capacity),
            next: Vec::with_capacity(capacity),
            min_dist: Vec::with_capacity(capacity),
            truncated: 0,
        }
    }

    #[inline]
    fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let p = self.parent[x as usize];
            self.parent[x as usize] = self.parent[p as usize];
            x = p;
        }
        x
    }

    fn next_stamp(&mut self) -> u32 {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.visited.iter_mut().for_each(|v| *v = 0);
            self.stamp = 1;
        }
        self.stamp
    }

    /// Pushes the roots of `x`'s adjacency list not yet visited onto the queue.
    fn push_list(&mut self, g: &WorkGraph, x: u32, stamp: u32) {
        let i = x as usize;
        for k in 0..self.list_len[i] as usize {
            let e = match self.list_pool[i] {
                GRAPH => g.rows[i * DEGREE + k],
                p => self.pools[p as usize][self.list_start[i] as usize + k],
            };
            let r = self.find(e);
            if self.visited[r as usize] != stamp {
                self.visited[r as usize] = stamp;
                self.queue.push(r);
            }
        }
    }
}

/// Parameters of one clustering call.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BpParams {
    /// Target count K (occupied R-cells).
    pub k_target: usize,
    /// Size cap, voxels.
    pub s_max: u32,
    /// λ = λ₀ · this.
    pub lambda_scale: f32,
    /// Exchange stops below this many moves per sweep.
    pub exchange_min_changes: u32,
}

/// Clusters the working graph into about `k_target` supervoxels; writes a compact cluster index
/// per voxel into `labels` and returns the number of clusters.
pub(crate) fn cluster_boundary_preserving(
    g: &WorkGraph,
    metric: &Metric,
    p: &BpParams,
    sc: &mut BpScratch,
    labels: &mut [u32],
) -> usize {
    let n = g.len();
    if n == 0 {
        return 0;
    }
    fuse(g, metric, p.k_target.max(1), p.s_max, p.lambda_scale, sc);
    exchange(g, metric, p.s_max, p.exchange_min_changes, sc, labels);
    compact(labels, n, &mut sc.parent)
}

/// Step 0 and 1: λ₀ from the median nearest-neighbour distance, then fusion passes.
fn fuse(g: &WorkGraph, m: &Metric, k: usize, s_max: u32, scale: f32, sc: &mut BpScratch) {
    let n = g.len();
    sc.min_dist.clear();
    for u in 0..n {
        sc.parent[u] = u as u32;
        sc.size[u] = 1;
        sc.list_pool[u] = GRAPH;
        sc.list_len[u] = g.degree[u] as u32;
        let best = g
            .neighbours(u)
            .iter()
            .map(|&v| m.voxels(g, u, v as usize))
            .fold(f32::INFINITY, f32::min);
        if best.is_finite() {
            sc.min_dist.push(best);
        }
    }
    let lambda0 = if sc.min_dist.is_empty() {
        f32::EPSILON
    } else {
        let mid = sc.min_dist.len() / 2;
        *sc.min_dist.select_nth_unstable_by(mid, f32::total_cmp).1
    };
    let mut lambda = lambda0.max(f32::EPSILON) * scale;
    let mut count = n;
    sc.reps.clear();
    sc.reps.extend(0..n as u32);
    for pass in 0..MAX_PASSES {
        let pool = pass % 2;
        sc.pools[pool].clear();
        let (mut merges, mut lambda_refusals) = (0usize, 0usize);
        for ri in 0..sc.reps.len() {
            let r = sc.reps[ri];
            if sc.find(r) != r {
                continue;
            }
            let stamp = sc.next_stamp();
            sc.visited[r as usize] = stamp;
            sc.queue.clear();
            sc.push_list(g, r, stamp);
            let start = sc.pools[pool].len() as u32;
            let mut head = 0;
            while head < sc.queue.len() && count > k {
                let j = sc.queue[head];
                head += 1;
                let (ru, ju) = (r as usize, j as usize);
                let cost = sc.size[ju] as f32 * m.voxels(g, ru, ju);
                let fits = sc.size[ru] + sc.size[ju] <= s_max;
                if lambda - cost > 0.0 && fits {
                    sc.parent[ju] = r;
                    sc.size[ru] += sc.size[ju];
                    sc.push_list(g, j, stamp);
                    sc.list_len[ju] = 0;
                    count -= 1;
                    merges += 1;
                } else {
                    lambda_refusals += usize::from(fits);
                    if sc.pools[pool].len() < sc.pools[pool].capacity() {
                        sc.pools[pool].push(j);
                    } else {
                        sc.truncated += 1;
                    }
                }
            }
            let ri_ = r as usize;
            sc.list_pool[ri_] = pool as u8;
            sc.list_start[ri_] = start;
            sc.list_len[ri_] = sc.pools[pool].len() as u32 - start;
            if count <= k {
                return;
            }
        }
        if merges == 0 && lambda_refusals == 0 {
            return;
        }
        let mut kept = 0;
        for ri in 0..sc.reps.len() {
            let r = sc.reps[ri];
            if sc.parent[r as usize] == r {
                sc.reps[kept] = r;
                kept += 1;
            }
        }
        sc.reps.truncate(kept);
        lambda *= 2.0;
    }
}

/// Step 2: each boundary voxel moves to the neighbouring supervoxel whose representative is
/// nearer than its own, in index order (Gauss-Seidel), sweep after sweep over the voxels next
/// to a move.
fn exchange(
    g: &WorkGraph,
    m: &Metric,
    s_max: u32,
    min_changes: u32,
    sc: &mut BpScratch,
    labels: &mut [u32],
) {
    let n = g.len();
    for (u, label) in labels[..n].iter_mut().enumerate() {
        let r = sc.find(u as u32);
        *label = r;
        sc.dist[u] = m.voxels(g, u, r as usize);
    }
    sc.active.clear();
    for u in 0..n {
        if g.neighbours(u)
            .iter()
            .any(|&v| labels[v as usize] != labels[u])
        {
            sc.active.push(u as u32);
        }
    }
    for _ in 0..MAX_SWEEPS {
        let stamp = sc.next_stamp();
        sc.next.clear();
        let mut changes = 0u32;
        for ai in 0..sc.active.len() {
            let u = sc.active[ai] as usize;
            let (mut best, mut best_d) = (labels[u], sc.dist[u]);
            for &v in g.neighbours(u) {
                let b = labels[v as usize];
                if b != labels[u] && b != best && sc.size[b as usize] < s_max {
                    let d = m.voxels(g, u, b as usize);
                    if d < best_d {
                        (best, best_d) = (b, d);
                    }
                }
            }
            if best == labels[u] {
                continue;
            }
            sc.size[labels[u] as usize] -= 1;
            sc.size[best as usize] += 1;
            labels[u] = best;
            sc.dist[u] = best_d;
            changes += 1;
            for &v in g.neighbours(u) {
                if sc.visited[v as usize] != stamp {
                    sc.visited[v as usize] = stamp;
                    sc.next.push(v);
                }
            }
        }
        if changes == 0 || changes < min_changes {
            break;
        }
        sc.next.sort_unstable();
        core::mem::swap(&mut sc.active, &mut sc.next);
    }
}

/// Step 3: representative indices → 0..m in order of first appearance; `map` is scratch.
pub(crate) fn compact(labels: &mut [u32], n: usize, map: &mut [u32]) -> usize {
    map[..n].iter_mut().for_each(|x| *x = NONE);
    let mut m = 0;
    for l in labels[..n].iter_mut() {
        let slot = &mut map[*l as usize];
        if *slot == NONE {
            *slot = m;
            m += 1;
        }
        *l = *slot;
    }
    m as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervoxel::vccs::{cluster_vccs, VccsScratch};

    /// An L of 2·`half` voxels 1 cm apart: a floor run (normal +z) then a wall run (normal +x),
    /// each voxel linked to its chain neighbours.
    fn l_shape(half: usize) -> WorkGraph {
        let n = 2 * half;
        let mut g = WorkGraph::new(n, n);
        g.clear();
        for u in 0..n {
            assert!(g.push(u as u32));
            let (p, nrm) = if u < half {
                ([(half - u) as f32 * 0.01, 0.0, 0.0], [0.0, 0.0, 1.0])
            } else {
                ([0.0, 0.0, (u - half) as f32 * 0.01], [1.0, 0.0, 0.0])
            };
            g.pos_m[u] = p;
            g.normal[u] = nrm;
            g.rgb[u] = [100.0; 3];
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

    #[test]
    fn two_clusters_split_exactly_at_the_crease() {
        let g = l_shape(10);
        let metric = Metric {
            normal: 1.0,
            spatial_per_m: 0.2 / 0.25,
            colour: 0.002,
        };
        let p = BpParams {
            k_target: 2,
            s_max: 20,
            lambda_scale: 8.0,
            exchange_min_changes: 1,
        };
        let mut sc = BpScratch::new(20);
        let mut labels = vec![0; 20];
        let m = cluster_boundary_preserving(&g, &metric, &p, &mut sc, &mut labels);
        assert_eq!(m, 2);
        assert_eq!(labels, [[0; 10], [1; 10]].concat());
        // λ₀ is the median nearest-neighbour distance: 0.8 · 0.01 m on both runs.
        assert!((sc.min_dist[3] - 0.008).abs() < 1e-6);
    }

    #[test]
    fn the_size_rule_refuses_oversized_merges() {
        let g = l_shape(10);
        let metric = Metric {
            normal: 1.0,
            spatial_per_m: 0.8,
            colour: 0.0,
        };
        let p = BpParams {
            k_target: 1,
            s_max: 5,
            lambda_scale: 8.0,
            exchange_min_changes: 1,
        };
        let mut sc = BpScratch::new(20);
        let mut labels = vec![0; 20];
        let m = cluster_boundary_preserving(&g, &metric, &p, &mut sc, &mut labels);
        // K = 1 is unreachable under s_max = 5: fusion stops with 4 clusters of 5.
        assert_eq!(m, 4);
        let mut sizes = [0; 4];
        labels.iter().for_each(|&l| sizes[l as usize] += 1);
        assert_eq!(sizes, [5; 4]);
    }

    #[test]
    fn vccs_grows_one_supervoxel_per_seed_cell() {
        let g = l_shape(10);
        // Cells of R = 0.25 m hold the whole L: one seed, so everything joins it.
        let cells: Vec<(u64, u32)> = (0..20).map(|u| (0, u)).collect();
        let mut sc = VccsScratch::new(20);
        let mut labels = vec![0; 20];
        assert_eq!(
            cluster_vccs(&g, &cells, 0.25, 0.01, &mut sc, &mut labels),
            1
        );
        assert!(labels.iter().all(|&l| l == 0));
    }
}
