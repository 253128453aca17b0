//! Boundary-preserving clustering (Lin et al. 2018, algorithms.md §1.4-1.8) on a working graph:
//! fusion of union-find regions under a doubling λ, then exchange refinement of boundary voxels.
//!
//! Departures, each from the paper or a [DESIGN] gap: λ starts at 8·λ₀ (paper §3.1); exchange
//! sweeps stop once fewer than `exchange_min_changes` voxels move (paper); the graph is the
//! 26-neighbourhood, not a kNN graph; a merge or exchange move is refused when the supervoxel
//! would exceed `s_max` voxels (the size rule of §1.8), except a merge of a region smaller
//! than `s_min` into one of at most `2·s_max` (so none exceeds `2·s_max + s_min`): without
//! it, voxels at creases and edges (normals between two faces, far from every neighbour) stay
//! one- to three-voxel regions between full ones; fusion stops at K,
//! or after a pass in which only the size rule refused merges (K unreachable), or after
//! [`MAX_PASSES`] passes (Lin caps λ for the same reason). Exchange measures a
//! voxel's distance to each region's mean (position, normalised normal, colour), not to its
//! root voxel: the root is the voxel that started the region's search, usually on its rim, and
//! anchors are represented by their means too.
//!
//! Anchors (the paper's "transfer the previous cluster centres", §3.1 and algorithms.md §1.11):
//! graph nodes `n..n + a` stand for old supervoxels next to the new voxels, with their centroid,
//! mean normal and colour as representative and their member count as size. They never start
//! a search and never merge with each other; a new region meeting one is merged into it (the
//! anchor stays the root, so the old id survives) under Lin's rule with the roles swapped,
//! λ > size(region) · d(anchor, region). The target K counts new regions only.
//!
//! λ cap: a progressive call stops fusion once λ exceeds `lambda_max`, set by `cluster.rs` a
//! few doublings above the λ at which the full clustering that fixed the nominal size stopped.
//! Both then trade λ per supervoxel against assignment distances on about the same scale, so
//! a small new patch across a boundary stays a small supervoxel instead of being forced into
//! an anchor to reach K (with Lin's stop-at-K alone, K = 0 new supervoxels would merge
//! everything into anchors).

use super::exchange::{compact, exchange};
use super::graph::{Metric, WorkGraph, DEGREE};
use crate::error::Result;
use crate::mem::{bytes, filled, reserved};
use crate::par;
use alloc::vec::Vec;

/// Fusion passes at most (λ grows by 2^MAX_PASSES).
pub(crate) const MAX_PASSES: usize = 48;

/// Scratch for fusion and exchange, sized for the working set (voxels and anchors).
pub(crate) struct BpScratch {
    pub(super) parent: Vec<u32>,
    pub(super) size: Vec<u32>,
    pub(super) visited: Vec<u32>,
    stamp: u32,
    queue: Vec<u32>,
    reps: Vec<u32>,
    list_start: Vec<u32>,
    list_len: Vec<u32>,
    list_pool: Vec<u8>,
    pools: [Vec<u32>; 2],
    pub(super) dist: Vec<f32>,
    /// Per voxel: next to another region when exchange starts.
    pub(super) boundary: Vec<bool>,
    pub(super) active: Vec<u32>,
    pub(super) next: Vec<u32>,
    pub min_dist: Vec<f32>,
    /// Per node: sums, then means (position, normal, colour) of its region.
    pub(super) rep: Vec<[[f32; 3]; 3]>,
    /// λ of the last fusion pass of the last call.
    pub lambda_end: f32,
    /// Adjacency entries dropped because a pool was full (never seen in tests; counted).
    pub truncated: u32,
}

/// Pool id meaning "the list is the graph row itself".
const GRAPH: u8 = 2;

impl BpScratch {
    /// Room for `voxels` working voxels and `nodes` ≥ `voxels` graph nodes.
    pub fn new(voxels: usize, nodes: usize) -> Result<Self> {
        Ok(BpScratch {
            parent: filled(nodes, 0)?,
            size: filled(nodes, 0)?,
            visited: filled(nodes, 0)?,
            stamp: 0,
            queue: reserved(nodes)?,
            reps: reserved(voxels)?,
            list_start: filled(voxels, 0)?,
            list_len: filled(voxels, 0)?,
            list_pool: filled(voxels, GRAPH)?,
            pools: [reserved(voxels * DEGREE)?, reserved(voxels * DEGREE)?],
            dist: filled(voxels, 0.0)?,
            boundary: filled(voxels, false)?,
            active: reserved(voxels)?,
            next: reserved(voxels)?,
            min_dist: reserved(voxels)?,
            rep: filled(nodes, [[0.0; 3]; 3])?,
            lambda_end: 0.0,
            truncated: 0,
        })
    }

    /// Bytes [`BpScratch::new`] allocates.
    pub fn memory_bytes(voxels: usize, nodes: usize) -> usize {
        4 * bytes::<u32>(nodes)
            + bytes::<[[f32; 3]; 3]>(nodes)
            + 5 * bytes::<u32>(voxels)
            + 2 * bytes::<u32>(voxels * DEGREE)
            + bytes::<u8>(voxels)
            + 2 * bytes::<f32>(voxels)
            + bytes::<bool>(voxels)
    }

    #[inline]
    pub(super) fn find(&mut self, mut x: u32) -> u32 {
        while self.parent[x as usize] != x {
            let p = self.parent[x as usize];
            self.parent[x as usize] = self.parent[p as usize];
            x = p;
        }
        x
    }

    pub(super) fn next_stamp(&mut self) -> u32 {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.visited.iter_mut().for_each(|v| *v = 0);
            self.stamp = 1;
        }
        self.stamp
    }

    /// Pushes the roots of voxel `x`'s adjacency list not yet visited onto the queue.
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
    /// Target count K of new regions (anchors are not counted).
    pub k_target: usize,
    /// Size cap, voxels.
    pub s_max: u32,
    /// Regions smaller than this may merge beyond the cap.
    pub s_min: u32,
    /// λ = λ₀ · this at the first pass.
    pub lambda_scale: f32,
    /// No fusion pass runs with a larger λ (infinite for a full clustering).
    pub lambda_max: f32,
    /// Exchange stops below this many moves per sweep.
    pub exchange_min_changes: u32,
}

/// Clusters the working graph into its anchors plus about `k_target` new supervoxels; writes a
/// compact cluster index per voxel into `labels`, the root node of cluster `c` into `roots[c]`
/// (a node `>= g.len()` is an anchor), and returns the number of clusters.
pub(crate) fn cluster_boundary_preserving(
    g: &WorkGraph,
    metric: &Metric,
    p: &BpParams,
    sc: &mut BpScratch,
    labels: &mut [u32],
    roots: &mut [u32],
) -> usize {
    let n = g.len();
    if n == 0 {
        return 0;
    }
    fuse(g, metric, p, sc);
    exchange(g, metric, p.s_max, p.exchange_min_changes, sc, labels);
    compact(labels, n, g.nodes(), &mut sc.parent, roots)
}

/// Step 0 and 1: λ₀ from the median nearest-neighbour distance, then fusion passes with λ
/// doubling until about `k_target` clusters remain, λ passes `lambda_max`, or a pass finds
/// nothing to merge.
fn fuse(g: &WorkGraph, m: &Metric, p: &BpParams, sc: &mut BpScratch) {
    let (n, nodes) = (g.len(), g.nodes());
    let mut lambda = start(g, m, sc) * p.lambda_scale;
    sc.lambda_end = lambda;
    let target = p.k_target + (nodes - n);
    let mut count = nodes;
    sc.reps.clear();
    sc.reps.extend(0..n as u32);
    for pass in 0..MAX_PASSES {
        if count <= target || lambda > p.lambda_max {
            return;
        }
        sc.lambda_end = lambda;
        let fusion = Pass {
            g,
            m,
            s_max: p.s_max,
            s_min: p.s_min,
            target,
            lambda,
            pool: pass % 2,
        };
        let (merges, lambda_refusals) = fusion.run(sc, &mut count);
        if count <= target || (merges == 0 && lambda_refusals == 0) {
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

/// Resets the forest (every node its own root) and every voxel's candidate list (its graph
/// neighbours); returns λ₀, the median of the finite nearest-neighbour distances.
fn start(g: &WorkGraph, m: &Metric, sc: &mut BpScratch) -> f32 {
    let n = g.len();
    sc.min_dist.clear();
    for u in 0..g.nodes() {
        sc.parent[u] = u as u32;
        sc.size[u] = g.node_size(u);
    }
    // Each voxel's nearest-neighbour distance (in parallel: a quarter of the stage's serial
    // time before), then the finite ones in index order.
    par::fill(&mut sc.dist[..n], 512, &|u| {
        g.neighbours(u)
            .iter()
            .map(|&v| m.voxels(g, u, v as usize))
            .fold(f32::INFINITY, f32::min)
    });
    for u in 0..n {
        sc.list_pool[u] = GRAPH;
        sc.list_len[u] = g.degree[u] as u32;
        if sc.dist[u].is_finite() {
            sc.min_dist.push(sc.dist[u]);
        }
    }
    let lambda0 = if sc.min_dist.is_empty() {
        f32::EPSILON
    } else {
        let mid = sc.min_dist.len() / 2;
        *sc.min_dist.select_nth_unstable_by(mid, f32::total_cmp).1
    };
    lambda0.max(f32::EPSILON)
}

/// One fusion pass at a fixed λ: every live region, in representative order, absorbs the
/// candidates whose merge cost is below λ and whose sizes fit; the refused candidates form its
/// list for the next pass (in `pools[pool]`, the other pool holding this pass's lists).
struct Pass<'a> {
    g: &'a WorkGraph,
    m: &'a Metric,
    s_max: u32,
    s_min: u32,
    /// Stop once this many clusters remain.
    target: usize,
    lambda: f32,
    pool: usize,
}

impl Pass<'_> {
    /// Runs the pass; returns (merges, merges the size rule allowed but λ refused). `count`
    /// (clusters left) goes down by one per merge.
    fn run(&self, sc: &mut BpScratch, count: &mut usize) -> (usize, usize) {
        sc.pools[self.pool].clear();
        let mut counts = (0, 0);
        for ri in 0..sc.reps.len() {
            let r = sc.reps[ri];
            if sc.find(r) != r {
                continue;
            }
            self.grow(sc, r, count, &mut counts);
            if *count <= self.target {
                break;
            }
        }
        counts
    }

    /// Grows root `r` breadth-first over its candidate list; a region that merges into an
    /// anchor stops there (the anchor keeps its root).
    fn grow(&self, sc: &mut BpScratch, r: u32, count: &mut usize, counts: &mut (usize, usize)) {
        let (g, m, pool, n) = (self.g, self.m, self.pool, self.g.len());
        let stamp = sc.next_stamp();
        sc.visited[r as usize] = stamp;
        sc.queue.clear();
        sc.push_list(g, r, stamp);
        let start = sc.pools[pool].len() as u32;
        let mut head = 0;
        let mut anchored = false;
        while head < sc.queue.len() && *count > self.target {
            let j = sc.queue[head];
            head += 1;
            let (ru, ju) = (r as usize, j as usize);
            let (a, b) = (sc.size[ru].min(sc.size[ju]), sc.size[ru].max(sc.size[ju]));
            let fits = a + b <= self.s_max || (a < self.s_min && b <= 2 * self.s_max);
            // An anchor keeps its root: the region moves into it (roles swapped). The
            // distance only when the size rule allows the merge (late passes often not).
            let into_anchor = ju >= n;
            let cost = || match into_anchor {
                true => sc.size[ru] as f32 * m.voxels(g, ju, ru),
                false => sc.size[ju] as f32 * m.voxels(g, ru, ju),
            };
            if fits && self.lambda - cost() > 0.0 {
                *count -= 1;
                counts.0 += 1;
                if into_anchor {
                    sc.parent[ru] = j;
                    sc.size[ju] += sc.size[ru];
                    anchored = true;
                    break;
                }
                sc.parent[ju] = r;
                sc.size[ru] += sc.size[ju];
                sc.push_list(g, j, stamp);
                sc.list_len[ju] = 0;
            } else {
                counts.1 += usize::from(fits);
                if sc.pools[pool].len() < sc.pools[pool].capacity() {
                    sc.pools[pool].push(j);
                } else {
                    sc.truncated += 1;
                }
            }
        }
        let ri = r as usize;
        sc.list_pool[ri] = pool as u8;
        sc.list_start[ri] = start;
        sc.list_len[ri] = if anchored {
            0
        } else {
            sc.pools[pool].len() as u32 - start
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::supervoxel::vccs::{cluster_vccs, VccsParams, VccsScratch};

    /// An L of 2·`half` voxels 1 cm apart: a floor run (normal +z) then a wall run (normal +x),
    /// each voxel linked to its chain neighbours.
    fn l_shape(half: usize) -> WorkGraph {
        let n = 2 * half;
        WorkGraph::chain(n, 2, |u| match u < half {
            true => [
                [(half - u) as f32 * 0.01, 0.0, 0.0],
                [0.0, 0.0, 1.0],
                [100.0; 3],
            ],
            false => [
                [0.0, 0.0, (u - half) as f32 * 0.01],
                [1.0, 0.0, 0.0],
                [100.0; 3],
            ],
        })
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
            s_min: 1,
            lambda_scale: 8.0,
            lambda_max: f32::INFINITY,
            exchange_min_changes: 1,
        };
        let mut sc = BpScratch::new(20, 22).unwrap();
        let mut labels = vec![0; 22];
        let mut roots = vec![0; 20];
        let m = cluster_boundary_preserving(&g, &metric, &p, &mut sc, &mut labels, &mut roots);
        assert_eq!(m, 2);
        assert_eq!(labels[..20], [[0; 10], [1; 10]].concat());
        assert_eq!(roots[..2], [0, 10]);
        // λ₀ is the median nearest-neighbour distance: 0.8 · 0.01 m on both runs.
        assert!((sc.min_dist[3] - 0.008).abs() < 1e-6);
    }

    #[test]
    fn the_first_fusion_pass_runs_at_lambda_scale_times_lambda_zero() {
        // K = 19 of 20: the first merge reaches it, so fusion ends in its first pass. (At a
        // scale of 1 no merge passes Lin's strict λ > size · d in it, and λ doubles.)
        let g = l_shape(10);
        let metric = Metric {
            normal: 1.0,
            spatial_per_m: 0.8,
            colour: 0.0,
        };
        for scale in [8.0, 2.0] {
            let p = BpParams {
                k_target: 19,
                s_max: 20,
                s_min: 1,
                lambda_scale: scale,
                lambda_max: f32::INFINITY,
                exchange_min_changes: 1,
            };
            let mut sc = BpScratch::new(20, 22).unwrap();
            let (mut labels, mut roots) = (vec![0; 22], vec![0; 20]);
            let m = cluster_boundary_preserving(&g, &metric, &p, &mut sc, &mut labels, &mut roots);
            assert_eq!(m, 19);
            // λ₀ = 0.8 · 0.01 m, the median nearest-neighbour distance.
            assert!(
                (sc.lambda_end - 0.008 * scale).abs() < 1e-7,
                "{}",
                sc.lambda_end
            );
        }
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
            s_min: 1,
            lambda_scale: 8.0,
            lambda_max: f32::INFINITY,
            exchange_min_changes: 1,
        };
        let mut sc = BpScratch::new(20, 22).unwrap();
        let mut labels = vec![0; 22];
        let mut roots = vec![0; 20];
        let m = cluster_boundary_preserving(&g, &metric, &p, &mut sc, &mut labels, &mut roots);
        // K = 1 is unreachable under s_max = 5: fusion stops with 4 clusters of 5.
        assert_eq!(m, 4);
        let mut sizes = [0; 4];
        labels[..20].iter().for_each(|&l| sizes[l as usize] += 1);
        assert_eq!(sizes, [5; 4]);
    }

    /// A floor run of 10 new voxels between anchor A (floor-like, slot 7, next to voxel 0) and
    /// anchor B (wall-like, slot 8, next to voxel 9), linked through `link_anchors`.
    fn run_between_anchors() -> WorkGraph {
        let mut g = WorkGraph::chain(10, 2, |u| {
            [[u as f32 * 0.01, 0.0, 0.0], [0.0, 0.0, 1.0], [100.0; 3]]
        });
        for (u, slot) in [(0, 7), (9, 8)] {
            g.rows[(u + 1) * DEGREE - 1] = slot;
            g.outside[u] = 1;
        }
        let floor = [[-0.015, 0.0, 0.0], [0.0, 0.0, 1.0], [100.0; 3]];
        let wall = [[0.1, 0.0, 0.05], [1.0, 0.0, 0.0], [100.0; 3]];
        assert_eq!(g.push_anchor(7, 50, floor), Some(10));
        assert_eq!(g.push_anchor(8, 50, wall), Some(11));
        assert!(!g.push(20), "no voxel after an anchor");
        g.link_anchors(|t| [(7, 10), (8, 11)].iter().find(|p| p.0 == t).map(|p| p.1));
        g
    }

    #[test]
    fn new_voxels_grow_the_similar_anchor_and_keep_its_root() {
        let g = run_between_anchors();
        assert_eq!((g.neighbours(0), g.outside[0]), (&[1, 10][..], 0));
        assert_eq!((g.neighbours(9), g.node_size(11)), (&[8, 11][..], 50));
        let metric = Metric {
            normal: 1.0,
            spatial_per_m: 0.8,
            colour: 0.0,
        };
        let mut p = BpParams {
            k_target: 0,
            s_max: 100,
            s_min: 1,
            lambda_scale: 8.0,
            lambda_max: f32::INFINITY,
            exchange_min_changes: 1,
        };
        let mut sc = BpScratch::new(10, 12).unwrap();
        let (mut labels, mut roots) = (vec![0; 12], vec![0; 10]);
        let m = cluster_boundary_preserving(&g, &metric, &p, &mut sc, &mut labels, &mut roots);
        // K = 0 new supervoxels: every voxel joins the floor anchor, none the wall anchor.
        assert_eq!((m, roots[0]), (1, 10));
        assert_eq!(labels[..10], [0; 10]);
        // With A nearly full the size rule stops fusion at 50 + 5; under the λ cap voxels 5-9
        // become a new region (root 5) rather than join the wall anchor B. Exchange then hands
        // voxels 3 and 4 to it: they are nearer its mean (x = 7 cm) than A's (x = -1.5 cm).
        p.s_max = 55;
        p.lambda_max = 1.0;
        let m = cluster_boundary_preserving(&g, &metric, &p, &mut sc, &mut labels, &mut roots);
        assert_eq!(roots[..m], [10, 5]);
        assert_eq!(labels[..10], [0, 0, 0, 1, 1, 1, 1, 1, 1, 1]);
    }

    #[test]
    fn vccs_grows_one_supervoxel_per_seed_cell() {
        let g = l_shape(10);
        // Cells of R = 0.25 m hold the whole L: one seed, so everything joins it.
        let cells: Vec<(u64, u32)> = (0..20).map(|u| (0, u)).collect();
        let mut sc = VccsScratch::new(20, 20).unwrap();
        let params = VccsParams {
            supervoxel_size_m: 0.25,
            voxel_size_m: 0.01,
            min_seed_points: 9,
        };
        let mut labels = vec![0; 22];
        let mut roots = vec![0; 20];
        assert_eq!(
            cluster_vccs(&g, &cells, &params, &mut sc, &mut labels, &mut roots),
            1
        );
        assert!(labels[..20].iter().all(|&l| l == 0));
    }
}
