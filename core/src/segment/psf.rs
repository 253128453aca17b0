//! Stage 6 (mode `psf`): ProgressiveFusion-style supervoxel probabilities.
//!
//! Our reading of Pham et al. 2019, whose method details are not public (algorithms.md §5.2):
//! a supervoxel's class distribution is the Bayesian fusion of every 2D prediction that hit
//! one of its voxels. With per-voxel SemanticFusion distributions `p_v` (each already the
//! normalised product of that voxel's pixel likelihoods), the product over all members would
//! let one voxel veto a class; we take the normalised geometric mean of the members'
//! distributions, i.e. the product of their likelihoods tempered by the member count, which is
//! the supervoxel-level Bayes update under the assumption that members see the same object.
//! The engine then runs the CRF over the supervoxel graph and copies labels to voxels.
//!
//! The per-voxel normalisers cancel in the final normalisation, so the mean is taken over the
//! stored fixed-point negative logs (integer sums: exact and order-free, no transcendental per
//! member). Each member's contribution to a class is capped at 27.6 nats (a probability ratio
//! of 1e-12 to its most likely class), so one confident voxel cannot veto a class either.

use crate::labels::bayes::{SemanticArena, STEPS_PER_NAT};
use crate::supervoxel::Supervoxels;

/// Cap on one member's contribution to a class, fixed-point steps (27.6 nats = ln 1e12).
const MAX_STEPS: u32 = (27.631 * STEPS_PER_NAT) as u32;

/// Most classes a supervoxel distribution is fused over (the stack buffer of the sums).
pub const MAX_CLASSES: usize = 64;

/// Writes each selected supervoxel's fused distribution (`slots.len() × M`) and whether any
/// member had one (`evidence`); rows without evidence are uniform. `classes` is M, at most
/// [`MAX_CLASSES`] (the engine checks it at construction).
pub fn fuse_supervoxel_probabilities(
    supervoxels: &Supervoxels,
    semantic: &SemanticArena,
    slots: &[u32],
    classes: usize,
    probabilities: &mut [f32],
    evidence: &mut [bool],
) {
    let rows = probabilities.chunks_exact_mut(classes.max(1));
    for ((&s, row), has) in slots.iter().zip(rows).zip(evidence.iter_mut()) {
        *has = fuse_supervoxel(supervoxels, semantic, s, row);
    }
}

/// Writes one supervoxel's fused distribution into `row` (M = `row.len()` ≤ [`MAX_CLASSES`]
/// values; uniform without evidence) and returns whether any member had a distribution.
pub fn fuse_supervoxel(
    supervoxels: &Supervoxels,
    semantic: &SemanticArena,
    slot: u32,
    row: &mut [f32],
) -> bool {
    let m = row.len().min(MAX_CLASSES);
    let surface = supervoxels.surface();
    let mut sums = [0u64; MAX_CLASSES];
    let mut members = 0u32;
    for member in supervoxels.arena().members(slot) {
        let (block, local) = surface.map_position(member);
        if let Some(steps) = semantic.neg_log_steps(block, local as u16) {
            add_member(steps, &mut sums);
            members += 1;
        }
    }
    normalise(&sums[..m], members, &mut row[..m]);
    members > 0
}

/// Adds one member's stored negative logs, relative to its most likely class and capped at
/// [`MAX_STEPS`], to the per-class sums.
fn add_member(steps: &[u16], sums: &mut [u64]) {
    let best = steps.iter().copied().min().unwrap_or(0);
    for (sum, &v) in sums.iter_mut().zip(steps) {
        *sum += u64::from((u32::from(v) - u32::from(best)).min(MAX_STEPS));
    }
}

/// `row ∝ exp(−sums / (members · STEPS_PER_NAT))`, normalised; uniform without members.
fn normalise(sums: &[u64], members: u32, row: &mut [f32]) {
    if members == 0 {
        row.fill(1.0 / row.len() as f32);
        return;
    }
    // Mean negative log in nats per class; the smallest becomes probability e^0 before
    // normalising, so exp never underflows for the most likely class.
    let scale = 1.0 / (members as f32 * STEPS_PER_NAT);
    let least = sums.iter().copied().min().unwrap_or(0);
    let mut total = 0.0;
    for (r, &sum) in row.iter_mut().zip(sums) {
        *r = libm::expf(-((sum - least) as f32) * scale);
        total += *r;
    }
    row.iter_mut().for_each(|r| *r /= total);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fused_distribution_is_the_normalised_geometric_mean_of_the_members() {
        // Two members over 3 classes, stored as −ln p · 256 up to a per-voxel constant:
        // p1 ∝ (1, e^-1, e^-2) (stored with an offset of 100), p2 ∝ (e^-3, 1, e^-1).
        let mut sums = [0u64; 3];
        add_member(&[100, 356, 612], &mut sums);
        add_member(&[768, 0, 256], &mut sums);
        assert_eq!(sums, [768, 256, 768]);
        // Geometric mean ∝ exp(−(0+3)/2, −(1+0)/2, −(2+1)/2) ∝ (e^-1, 1, e^-1).
        let mut row = [0.0f32; 3];
        normalise(&sums, 2, &mut row);
        let z = 1.0 + 2.0 * (-1.0f32).exp();
        let expected = [(-1.0f32).exp() / z, 1.0 / z, (-1.0f32).exp() / z];
        for (r, e) in row.iter().zip(expected) {
            assert!((r - e).abs() < 1e-6, "{row:?} vs {expected:?}");
        }
    }

    #[test]
    fn one_confident_member_cannot_veto_a_class_and_no_members_is_uniform() {
        // A member that all but rules out class 0 (250 nats) counts only 27.6 nats against it.
        let mut sums = [0u64; 2];
        add_member(&[64_000, 0], &mut sums);
        assert_eq!(sums, [u64::from(MAX_STEPS), 0]);
        add_member(&[0, 2_560], &mut sums);
        let mut row = [0.0f32; 2];
        normalise(&sums, 2, &mut row);
        // Mean: class 0 → 27.63 / 2 nats, class 1 → 10 / 2: class 1 wins but class 0 keeps
        // e^-(13.8 - 5) ≈ 1.5e-4 of its mass instead of e^-120.
        let ratio = row[0] / row[1];
        let expected = (-((MAX_STEPS - 2_560) as f32) / 512.0).exp();
        assert!(
            (ratio - expected).abs() < 1e-6 * expected.max(1e-6) + 1e-9,
            "{ratio} vs {expected}"
        );
        assert!(ratio > 1e-4, "{ratio}");
        normalise(&[5, 9, 1, 0], 0, &mut row);
        assert_eq!(row, [0.5, 0.5]);
    }
}
