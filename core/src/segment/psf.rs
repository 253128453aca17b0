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
    let m = classes.min(MAX_CLASSES);
    let surface = supervoxels.surface();
    for ((&s, row), has) in slots
        .iter()
        .zip(probabilities.chunks_exact_mut(classes.max(1)))
        .zip(evidence.iter_mut())
    {
        let mut sums = [0u64; MAX_CLASSES];
        let mut members = 0u32;
        for member in supervoxels.arena().members(s) {
            let (block, local) = surface.map_position(member);
            let Some(steps) = semantic.neg_log_steps(block, local as u16) else {
                continue;
            };
            let best = steps.iter().copied().min().unwrap_or(0);
            for (sum, &v) in sums.iter_mut().zip(steps) {
                *sum += u64::from((u32::from(v) - u32::from(best)).min(MAX_STEPS));
            }
            members += 1;
        }
        *has = members > 0;
        if members == 0 {
            row.fill(1.0 / row.len() as f32);
            continue;
        }
        // Mean negative log in nats per class; the smallest becomes probability e^0 before
        // normalising, so exp never underflows for the most likely class.
        let scale = 1.0 / (members as f32 * STEPS_PER_NAT);
        let least = sums[..m].iter().copied().min().unwrap_or(0);
        let mut total = 0.0;
        for (r, &sum) in row.iter_mut().zip(&sums[..m]) {
            *r = libm::expf(-((sum - least) as f32) * scale);
            total += *r;
        }
        row.iter_mut().for_each(|r| *r /= total);
    }
}
