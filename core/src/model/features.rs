//! Model inputs from the supervoxel arena. This is the one code path that both inference
//! (`segment`) and training-sample collection (`svseg collect`) use, so a trained model sees
//! exactly the inputs it was trained on.
//!
//! Per supervoxel `s_0` and K entries `s_k`: `s_0` itself, then the first K − 1 of its arena
//! neighbours (nearest adjacent first; the arena pads missing ones with `s_0`):
//! - displacement `centroid(s_0) − centroid(s_k)`, metres;
//! - features `[centroid xyz (m, world), mean colour rgb (0..1), mean normal xyz, label
//!   distribution (M)]`, raw (the model normalises).
//!
//! Label distribution: the share of each class among the supervoxel's labelled voxels
//! (algorithms.md §3.2 weights by the max-pooling confidence W(v); we count voxels, the guard
//! the same section allows when Σ W = 0, because confidences restart at 0 whenever a voxel's
//! label flips and would then drop exactly the contested voxels). All zeros when no member
//! carries a label.

use crate::error::{Error, Result};
use crate::supervoxel::SupervoxelArena;

/// Which feature groups are filled; the others are written as zeros. The paper's "w/o 3D"
/// and "w/o 2D" ablations [paper §5.4] train and run with one group off.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeatureMask {
    /// Position, colour and normal (the 3D geometric feature f^s).
    pub geometry: bool,
    /// The label distribution P(s) from the fused 2D labels.
    pub labels: bool,
}

/// Which supervoxels fill entries 1..K of a supervoxel's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Neighbourhood {
    /// The arena's adjacent supervoxels, nearest first (SVConv: on-surface neighbours).
    Adjacent,
    /// The nearest live supervoxels by centroid distance, adjacent or not (the paper's
    /// PointConv-Uniform, §5.3: centroids as uniformly sampled points, Euclidean kNN). Ties go to
    /// the lower slot; when fewer exist the rest repeat the supervoxel itself.
    Nearest,
}

impl FeatureMask {
    /// Both groups (the full model).
    pub const ALL: FeatureMask = FeatureMask {
        geometry: true,
        labels: true,
    };
}

/// Writes the inputs of the supervoxels `slots` (all live) into `displacements_m`
/// (`n × K × 3`) and `features` (`n × K × (9 + M)`), M = the arena's class count.
pub fn build_inputs(
    arena: &SupervoxelArena,
    slots: &[u32],
    neighbourhood: Neighbourhood,
    mask: FeatureMask,
    displacements_m: &mut [f32],
    features: &mut [f32],
) -> Result<()> {
    let k = arena.k();
    let m = arena.classes();
    let f = super::architecture::GEOMETRY_CHANNELS + m;
    let n = slots.len();
    for (buffer, expected, actual) in [
        ("displacements", n * k * 3, displacements_m.len()),
        ("features", n * k * f, features.len()),
    ] {
        if expected != actual {
            return Err(Error::BufferSize {
                buffer,
                expected,
                actual,
            });
        }
    }
    let rows = displacements_m
        .chunks_exact_mut(k * 3)
        .zip(features.chunks_exact_mut(k * f));
    for (&s0, (d_rows, f_rows)) in slots.iter().zip(rows) {
        let c0 = arena.centroid_m(s0);
        // Entry 0 is the supervoxel itself, then K − 1 neighbours.
        let mut nearest = [s0; MAX_K];
        let others = match neighbourhood {
            Neighbourhood::Adjacent => arena.neighbours(s0),
            Neighbourhood::Nearest => nearest_slots(arena, s0, &mut nearest[..k - 1]),
        };
        let entries = core::iter::once(&s0).chain(others.iter().take(k - 1));
        for ((&sk, d), x) in entries
            .zip(d_rows.chunks_exact_mut(3))
            .zip(f_rows.chunks_exact_mut(f))
        {
            let ck = arena.centroid_m(sk);
            for a in 0..3 {
                d[a] = c0[a] - ck[a];
            }
            write_features(arena, sk, mask, x);
        }
    }
    Ok(())
}

/// K is at most this (`SupervoxelConfig::validate`).
const MAX_K: usize = 64;

/// Fills `out` with the live slots nearest to `s0`'s centroid (excluding `s0`), nearest first;
/// unfilled entries keep `s0`. O(live slots · K), no allocation.
fn nearest_slots<'a>(arena: &SupervoxelArena, s0: u32, out: &'a mut [u32]) -> &'a [u32] {
    let c0 = arena.centroid_m(s0);
    let mut d2 = [f32::INFINITY; MAX_K];
    let n = out.len();
    for s in arena.live_slots().filter(|&s| s != s0) {
        let c = arena.centroid_m(s);
        let d: f32 = (0..3).map(|a| (c[a] - c0[a]) * (c[a] - c0[a])).sum();
        if n == 0 || d >= d2[n - 1] {
            continue;
        }
        let mut i = n - 1;
        while i > 0 && d < d2[i - 1] {
            d2[i] = d2[i - 1];
            out[i] = out[i - 1];
            i -= 1;
        }
        d2[i] = d;
        out[i] = s;
    }
    out
}

/// The `9 + M` raw features of one supervoxel.
fn write_features(arena: &SupervoxelArena, slot: u32, mask: FeatureMask, out: &mut [f32]) {
    let (geometry, labels) = out.split_at_mut(super::architecture::GEOMETRY_CHANNELS);
    if mask.geometry {
        let rgb = arena.rgb(slot);
        geometry[0..3].copy_from_slice(&arena.centroid_m(slot));
        geometry[3..6].copy_from_slice(&rgb.map(|c| c / 255.0));
        geometry[6..9].copy_from_slice(&arena.normal(slot));
    } else {
        geometry.fill(0.0);
    }
    let histogram = arena.histogram(slot);
    let labelled: u32 = histogram.iter().sum();
    if mask.labels && labelled > 0 {
        let scale = 1.0 / labelled as f32;
        for (o, &h) in labels.iter_mut().zip(histogram) {
            *o = h as f32 * scale;
        }
    } else {
        labels.fill(0.0);
    }
}
