//! Steps 2 and 3 of the boundary-preserving clustering (`bp.rs`, algorithms.md §1.6-1.7):
//! exchange refinement of boundary voxels against region means, and compaction of the labels.

use super::bp::BpScratch;
use super::graph::{Metric, WorkGraph};
use crate::par;

/// Exchange sweeps at most.
const MAX_SWEEPS: usize = 32;
const NONE: u32 = u32::MAX;

/// Step 2: each boundary voxel moves to the neighbouring supervoxel (or anchor) whose
/// representative is nearer than its own, in index order (Gauss-Seidel), sweep after sweep over
/// the voxels next to a move. Anchors' old members are not in the graph and never move.
pub(super) fn exchange(
    g: &WorkGraph,
    m: &Metric,
    s_max: u32,
    min_changes: u32,
    sc: &mut BpScratch,
    labels: &mut [u32],
) {
    let n = g.len();
    representatives(g, sc, labels);
    let rep = &sc.rep;
    par::fill(&mut sc.dist[..n], 512, &|u| {
        to_rep(g, m, u, &rep[labels[u] as usize])
    });
    let labels_now: &[u32] = labels;
    par::fill(&mut sc.boundary[..n], 512, &|u| {
        g.neighbours(u)
            .iter()
            .any(|&v| labels_now[v as usize] != labels_now[u])
    });
    sc.active.clear();
    for u in 0..n {
        if sc.boundary[u] {
            sc.active.push(u as u32);
        }
    }
    for _ in 0..MAX_SWEEPS {
        let changes = sweep(g, m, s_max, sc, labels);
        if changes == 0 || changes < min_changes {
            break;
        }
        sc.next.sort_unstable();
        core::mem::swap(&mut sc.active, &mut sc.next);
    }
}

/// Labels every voxel with its fusion root and sets each cluster's representative: the mean
/// position and colour and the normalised mean normal of its voxels (an anchor's own features).
fn representatives(g: &WorkGraph, sc: &mut BpScratch, labels: &mut [u32]) {
    let (n, nodes) = (g.len(), g.nodes());
    sc.rep[..n].iter_mut().for_each(|r| *r = [[0.0; 3]; 3]);
    for (u, label) in labels[..n].iter_mut().enumerate() {
        let r = sc.find(u as u32);
        *label = r;
        let (rep, f) = (&mut sc.rep[r as usize], [g.pos_m[u], g.normal[u], g.rgb[u]]);
        for (sum, x) in rep.iter_mut().zip(f) {
            (0..3).for_each(|a| sum[a] += x[a]);
        }
    }
    for (u, label) in labels[..nodes].iter_mut().enumerate() {
        if u >= n {
            *label = u as u32;
            sc.rep[u] = [g.pos_m[u], g.normal[u], g.rgb[u]];
        } else if *label == u as u32 {
            let inv = 1.0 / sc.size[u] as f32;
            let [p, q, c] = &mut sc.rep[u];
            let len = libm::sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).max(1e-12);
            (0..3).for_each(|a| (p[a], q[a], c[a]) = (p[a] * inv, q[a] / len, c[a] * inv));
        }
    }
}

/// One sweep over the active voxels: each moves to the adjacent cluster whose representative
/// is nearest, if nearer than its own and that cluster is below `s_max`; the moved voxels'
/// neighbours form the next active list in `sc.next`. Returns the moves.
fn sweep(g: &WorkGraph, m: &Metric, s_max: u32, sc: &mut BpScratch, labels: &mut [u32]) -> u32 {
    let n = g.len();
    let stamp = sc.next_stamp();
    sc.next.clear();
    let mut changes = 0u32;
    for ai in 0..sc.active.len() {
        let u = sc.active[ai] as usize;
        let (mut best, mut best_d) = (labels[u], sc.dist[u]);
        for &v in g.neighbours(u) {
            let b = labels[v as usize];
            if b != labels[u] && b != best && sc.size[b as usize] < s_max {
                let d = to_rep(g, m, u, &sc.rep[b as usize]);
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
            if (v as usize) < n && sc.visited[v as usize] != stamp {
                sc.visited[v as usize] = stamp;
                sc.next.push(v);
            }
        }
    }
    changes
}

/// Distance from voxel `u` to a region mean.
#[inline]
fn to_rep(g: &WorkGraph, m: &Metric, u: usize, rep: &[[f32; 3]; 3]) -> f32 {
    m.between(
        [&g.pos_m[u], &rep[0]],
        [&g.normal[u], &rep[1]],
        [&g.rgb[u], &rep[2]],
    )
}

/// Step 3: the node labels of voxels `0..n` (each below `bound`) → 0..m in order of first
/// appearance; `roots[c]` receives the node label of cluster `c`; `map` is scratch.
pub(crate) fn compact(
    labels: &mut [u32],
    n: usize,
    bound: usize,
    map: &mut [u32],
    roots: &mut [u32],
) -> usize {
    map[..bound].iter_mut().for_each(|x| *x = NONE);
    let mut m = 0;
    for l in labels[..n].iter_mut() {
        let slot = &mut map[*l as usize];
        if *slot == NONE {
            *slot = m;
            roots[m as usize] = *l;
            m += 1;
        }
        *l = *slot;
    }
    m as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    /// A chain of 10 voxels: region A = voxels 0-6 (colours 0 0 0 0 100 100 100), region
    /// B = voxels 7-9 (colour 100). A's mean colour is 300/7, so each voxel of colour 100 in A
    /// is nearer B's mean: voxel 6 moves in the first sweep, 5 in the second (next to a move),
    /// 4 in the third; voxel 3 (colour 0) stays. One move a sweep.
    fn exchange_run(min_changes: u32) -> Vec<u32> {
        let n = 10;
        let g = WorkGraph::chain(n, 0, |u| {
            let c = if (4..10).contains(&u) { 100.0 } else { 0.0 };
            [[0.0; 3], [0.0, 0.0, 1.0], [c; 3]]
        });
        let mut sc = BpScratch::new(n, n).unwrap();
        for u in 0..n {
            sc.parent[u] = if u < 7 { 0 } else { 7 };
        }
        (sc.size[0], sc.size[7]) = (7, 3);
        let metric = Metric {
            normal: 1.0,
            spatial_per_m: 0.0,
            colour: 0.01,
        };
        let mut labels = vec![0; n];
        exchange(&g, &metric, 20, min_changes, &mut sc, &mut labels);
        labels
    }

    #[test]
    fn exchange_stops_after_a_sweep_with_fewer_moves_than_the_threshold() {
        // Sweeps go on while each moves at least `min_changes` voxels.
        assert_eq!(exchange_run(1), [0, 0, 0, 0, 7, 7, 7, 7, 7, 7]);
        // With 2, the first sweep's single move ends exchange.
        assert_eq!(exchange_run(2), [0, 0, 0, 0, 0, 0, 7, 7, 7, 7]);
    }
}
