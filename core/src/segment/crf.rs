//! Mean-field CRF over the supervoxel graph, after CRFasRNN (Zheng et al. 2015) as the paper
//! applies it to the Supervoxel-CNN output.
//!
//! Simplifications, stated: the dense (permutohedral) filtering is replaced by exact sums over
//! each supervoxel's stored K neighbours; kernel weights are scalars rather than trained M×M
//! matrices, and the compatibility is Potts. Each iteration computes, for node i and label l,
//! `q_i(l) = ln p_i(l) + Σ_kernels w · (Q_i(l) + Σ_j k(i,j) Q_j(l)) / (1 + Σ_j k(i,j))` — the
//! self term and the all-ones normalisation as in CRFasRNN — then `Q_i = softmax(q_i)`, with
//! kernels on centroid distance (spatial), centroid + colour (bilateral) and centroid + normal.
//! Updates are Jacobi (all nodes from the previous iteration), so the result is deterministic
//! and the thread count changes nothing.

use crate::error::{Error, Result};
use crate::mem::filled;
use crate::model::WeightsError;
use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

/// Neighbour slots per node at most (as `supervoxel.k_neighbours`).
pub const MAX_NEIGHBOURS: usize = 64;

/// CRF parameters, stored in the weights file. Defaults follow algorithms.md §4 for 0.25 m
/// supervoxels (θ_γ ≈ R, θ_α ≈ 2R, θ_β ≈ 20 RGB levels, normal σ 0.1, 10 iterations) with the
/// CRFasRNN PyTorch kernel weights (3 spatial, 5 bilateral) and SemanticFusion's 3 for the
/// normal term; they are not tuned on data.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct CrfParams {
    /// Mean-field iterations (0 returns the input).
    pub iterations: u32,
    /// Spatial kernel width θ_γ on centroid distance (m); default 0.25.
    pub theta_spatial_m: f32,
    /// Bilateral kernel width θ_α on centroid distance (m); default 0.5.
    pub theta_bilateral_m: f32,
    /// Bilateral kernel width θ_β on colour in 0..1 units; default 20/255.
    pub theta_colour: f32,
    /// Normal kernel width on unit-normal difference; default 0.1.
    pub theta_normal: f32,
    /// Weight of the spatial kernel; default 3.
    pub weight_spatial: f32,
    /// Weight of the bilateral kernel; default 5.
    pub weight_bilateral: f32,
    /// Weight of the normal kernel (spatial width θ_γ); default 3.
    pub weight_normal: f32,
}

impl Default for CrfParams {
    fn default() -> Self {
        Self {
            iterations: 10,
            theta_spatial_m: 0.25,
            theta_bilateral_m: 0.5,
            theta_colour: 20.0 / 255.0,
            theta_normal: 0.1,
            weight_spatial: 3.0,
            weight_bilateral: 5.0,
            weight_normal: 3.0,
        }
    }
}

impl CrfParams {
    /// Widths must be finite and positive, weights finite and non-negative.
    pub fn validate(&self) -> core::result::Result<(), WeightsError> {
        let widths = [
            self.theta_spatial_m,
            self.theta_bilateral_m,
            self.theta_colour,
            self.theta_normal,
        ];
        let weights = [
            self.weight_spatial,
            self.weight_bilateral,
            self.weight_normal,
        ];
        let ok = widths.iter().all(|t| t.is_finite() && *t > 0.0)
            && weights.iter().all(|w| w.is_finite() && *w >= 0.0)
            && self.iterations <= 1000;
        ok.then_some(())
            .ok_or(WeightsError::Malformed("CRF parameters out of range"))
    }
}

/// The supervoxel graph for one CRF run: `n` nodes with per-node geometry and `K` neighbour
/// slots per node. Slots holding the node itself or an index `≥ n` (padding such as
/// `u32::MAX`) are skipped.
#[derive(Clone, Copy, Debug)]
pub struct CrfGraph<'a> {
    /// `n × K` neighbour indices.
    pub neighbours: &'a [u32],
    /// Centroid of each node (m).
    pub centroids_m: &'a [[f32; 3]],
    /// Mean colour of each node (0..1).
    pub colours: &'a [[f32; 3]],
    /// Mean unit normal of each node.
    pub normals: &'a [[f32; 3]],
}

/// A CRF sized once for up to `max_nodes` nodes of `K` neighbours and `M` classes.
#[derive(Clone, Debug)]
pub struct Crf {
    params: CrfParams,
    k: usize,
    classes: usize,
    max_nodes: usize,
    /// Per node: K neighbour weights then the self weight (K + 1 values).
    edges: Vec<f32>,
    unary: Vec<f32>,
    q: [Vec<f32>; 2],
}

fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// `exp(−d² / (2θ²))`.
fn gauss(d2: f32, theta: f32) -> f32 {
    libm::expf(-d2 / (2.0 * theta * theta))
}

impl Crf {
    /// Bytes [`Crf::new`] allocates.
    pub fn memory_bytes(k: usize, classes: usize, max_nodes: usize) -> usize {
        crate::mem::bytes::<f32>(max_nodes * (k + 1) + 3 * max_nodes * classes)
    }

    /// Allocates every buffer for graphs of up to `max_nodes` nodes.
    pub fn new(params: CrfParams, k: usize, classes: usize, max_nodes: usize) -> Result<Self> {
        params.validate()?;
        if k > MAX_NEIGHBOURS {
            return Err(Error::InvalidConfig("crf neighbours per node (at most 64)"));
        }
        let q = max_nodes * classes;
        Ok(Self {
            params,
            k,
            classes,
            max_nodes,
            edges: filled(max_nodes * (k + 1), 0.0)?,
            unary: filled(q, 0.0)?,
            q: [filled(q, 0.0)?, filled(q, 0.0)?],
        })
    }

    /// Smooths `probabilities` (`n × M`) over `graph` into `out` (`n × M`). No allocation.
    pub fn refine(
        &mut self,
        graph: &CrfGraph<'_>,
        probabilities: &[f32],
        out: &mut [f32],
    ) -> Result<()> {
        let (k, m) = (self.k, self.classes);
        let n = graph.centroids_m.len();
        if n > self.max_nodes {
            return Err(Error::BatchTooLarge {
                batch: n,
                capacity: self.max_nodes,
            });
        }
        let sizes = [
            ("crf neighbours", n * k, graph.neighbours.len()),
            ("crf colours", n, graph.colours.len()),
            ("crf normals", n, graph.normals.len()),
            ("crf probabilities", n * m, probabilities.len()),
            ("crf output", n * m, out.len()),
        ];
        for (buffer, expected, actual) in sizes {
            if expected != actual {
                return Err(Error::BufferSize {
                    buffer,
                    expected,
                    actual,
                });
            }
        }
        self.weigh_edges(graph);
        for (u, &p) in self.unary.iter_mut().zip(probabilities) {
            *u = libm::logf(p.max(1e-6));
        }
        let [q_a, q_b] = &mut self.q;
        q_a[..n * m].copy_from_slice(probabilities);
        for _ in 0..self.params.iterations {
            iterate(
                graph.neighbours,
                &self.edges,
                &self.unary,
                k,
                m,
                &q_a[..n * m],
                q_b,
            );
            core::mem::swap(q_a, q_b);
        }
        out.copy_from_slice(&q_a[..n * m]);
        Ok(())
    }

    /// Per edge and per self term, `Σ_kernels w · k(i,j) / (1 + Σ_j k(i,j))`, node by node in
    /// parallel.
    fn weigh_edges(&mut self, g: &CrfGraph<'_>) {
        let (p, k) = (self.params, self.k);
        let n = g.centroids_m.len();
        crate::par::for_each_chunk(&mut self.edges[..n * (k + 1)], k + 1, 16, &|i, edges| {
            if let Some(slots) = g.neighbours.get(i * k..(i + 1) * k) {
                weigh_node(g, &p, i, slots, edges);
            }
        });
    }
}

/// [`Crf::weigh_edges`] for node `i`: each kernel value once per slot (5 exponentials), kept
/// for the normalisation and the weights.
fn weigh_node(g: &CrfGraph<'_>, p: &CrfParams, i: usize, slots: &[u32], edges: &mut [f32]) {
    let kernels = |j: usize| -> Option<[f32; 3]> {
        if j == i {
            return None;
        }
        let (x_i, x_j) = (g.centroids_m.get(i)?, g.centroids_m.get(j)?);
        let d2 = dist2(x_i, x_j);
        let c2 = dist2(g.colours.get(i)?, g.colours.get(j)?);
        let n2 = dist2(g.normals.get(i)?, g.normals.get(j)?);
        let spatial = gauss(d2, p.theta_spatial_m);
        Some([
            spatial,
            gauss(d2, p.theta_bilateral_m) * gauss(c2, p.theta_colour),
            spatial * gauss(n2, p.theta_normal),
        ])
    };
    let mut values = [None; MAX_NEIGHBOURS];
    let mut norm = [1.0f32; 3];
    for (v, &j) in values.iter_mut().zip(slots) {
        *v = kernels(j as usize);
        if let Some(kv) = v {
            norm.iter_mut().zip(kv).for_each(|(s, v)| *s += *v);
        }
    }
    let w = [p.weight_spatial, p.weight_bilateral, p.weight_normal];
    let combine = |kv: [f32; 3]| (0..3).map(|t| w[t] * kv[t] / norm[t]).sum::<f32>();
    for (e, v) in edges.iter_mut().zip(&values[..slots.len()]) {
        *e = v.map_or(0.0, combine);
    }
    if let Some(self_edge) = edges.last_mut() {
        *self_edge = combine([1.0; 3]);
    }
}

/// One Jacobi mean-field step from `q` into `next`, parallel over node ranges.
fn iterate(
    neighbours: &[u32],
    edges: &[f32],
    unary: &[f32],
    k: usize,
    m: usize,
    q: &[f32],
    next: &mut [f32],
) {
    let n = q.len() / m.max(1);
    crate::par::for_each_chunk(&mut next[..n * m], m, 64, &|i, q_next| {
        let (Some(u_i), Some(q_i), Some(e_i)) = (
            unary.get(i * m..(i + 1) * m),
            q.get(i * m..(i + 1) * m),
            edges.get(i * (k + 1)..(i + 1) * (k + 1)),
        ) else {
            return;
        };
        let self_weight = e_i.last().copied().unwrap_or(0.0);
        for ((o, &u), &qi) in q_next.iter_mut().zip(u_i).zip(q_i) {
            *o = u + self_weight * qi;
        }
        let slots = neighbours.get(i * k..(i + 1) * k).unwrap_or(&[]);
        for (&j, &e) in slots.iter().zip(e_i) {
            // A zero weight marks a skipped slot (self or padding), so `j < n` below.
            if e == 0.0 {
                continue;
            }
            if let Some(q_j) = q.get(j as usize * m..(j as usize + 1) * m) {
                q_next.iter_mut().zip(q_j).for_each(|(o, &qj)| *o += e * qj);
            }
        }
        let max = q_next.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut sum = 0.0;
        for v in q_next.iter_mut() {
            *v = libm::expf(*v - max);
            sum += *v;
        }
        q_next.iter_mut().for_each(|v| *v /= sum);
    });
}

#[cfg(test)]
mod tests;
