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
//! Label distribution P(s), by the model's [`LabelWeighting`]: each labelled member voxel adds
//! one (`VoxelCount`, from the arena's histogram, O(1)) or `1 + max(W(v), 0)` (`FusionWeight`,
//! algorithms.md §3.2 with a guard for just-flipped voxels, from the map's current labels and
//! confidences, O(members)). All zeros when no member carries a label.

use super::label_path::LabelWeighting;
use crate::error::{Error, Result};
use crate::map::VoxelMap;
use crate::supervoxel::{SupervoxelArena, Supervoxels};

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

/// Which inputs a model takes: its mode's neighbourhood and feature groups, and the label
/// weighting it was trained with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputSpec {
    /// Entries 1..K.
    pub neighbourhood: Neighbourhood,
    /// Feature groups filled.
    pub mask: FeatureMask,
    /// Weighting of P(s).
    pub weighting: LabelWeighting,
}

/// Writes the inputs of the supervoxels `slots` (all live) into `displacements_m`
/// (`n × K × 3`) and `features` (`n × K × (9 + M)`), M = the arena's class count. `map` is the
/// map the supervoxels were clustered on (read for [`LabelWeighting::FusionWeight`]).
pub fn build_inputs(
    supervoxels: &Supervoxels,
    map: &VoxelMap,
    slots: &[u32],
    spec: InputSpec,
    displacements_m: &mut [f32],
    features: &mut [f32],
) -> Result<()> {
    let arena = supervoxels.arena();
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
        let others = match spec.neighbourhood {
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
            write_features(supervoxels, map, sk, spec, x);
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
fn write_features(
    supervoxels: &Supervoxels,
    map: &VoxelMap,
    slot: u32,
    spec: InputSpec,
    out: &mut [f32],
) {
    let arena = supervoxels.arena();
    let (geometry, labels) = out.split_at_mut(super::architecture::GEOMETRY_CHANNELS);
    if spec.mask.geometry {
        let rgb = arena.rgb(slot);
        geometry[0..3].copy_from_slice(&arena.centroid_m(slot));
        geometry[3..6].copy_from_slice(&rgb.map(|c| c / 255.0));
        geometry[6..9].copy_from_slice(&arena.normal(slot));
    } else {
        geometry.fill(0.0);
    }
    labels.fill(0.0);
    if !spec.mask.labels {
        return;
    }
    let total = match spec.weighting {
        LabelWeighting::VoxelCount => {
            for (o, &h) in labels.iter_mut().zip(arena.histogram(slot)) {
                *o = h as f32;
            }
            arena.histogram(slot).iter().map(|&h| h as u64).sum::<u64>()
        }
        LabelWeighting::FusionWeight => fusion_weights(supervoxels, map, slot, labels),
    };
    if total > 0 {
        let scale = 1.0 / total as f32;
        labels.iter_mut().for_each(|o| *o *= scale);
    }
}

/// Writes `Σ (1 + max(W, 0))` over the labelled member voxels of each class into `weights`;
/// returns the total. Summed as integers, so exact and independent of the members' order.
fn fusion_weights(
    supervoxels: &Supervoxels,
    map: &VoxelMap,
    slot: u32,
    weights: &mut [f32],
) -> u64 {
    let (arena, surface) = (supervoxels.arena(), supervoxels.surface());
    let classes = supervoxels.classes();
    let mut sums = [0u64; 256];
    for member in arena.members(slot) {
        let (block, local) = surface.map_position(member);
        let voxel = &map.block(block).voxels[local];
        if let Some(c) = classes.index(voxel.label) {
            sums[c] += 1 + i64::from(voxel.label_confidence).max(0) as u64;
        }
    }
    for (w, &s) in weights.iter_mut().zip(&sums) {
        *w = s as f32;
    }
    sums.iter().sum()
}
