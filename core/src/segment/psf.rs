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

use crate::labels::bayes::SemanticArena;
use crate::supervoxel::Supervoxels;

/// Writes each selected supervoxel's fused distribution (`slots.len() × M`) and whether any
/// member had one (`evidence`); rows without evidence are uniform.
pub fn fuse_supervoxel_probabilities(
    supervoxels: &Supervoxels,
    semantic: &SemanticArena,
    slots: &[u32],
    scratch: &mut [f32],
    probabilities: &mut [f32],
    evidence: &mut [bool],
) {
    let m = scratch.len();
    let surface = supervoxels.surface();
    for ((&s, row), has) in slots
        .iter()
        .zip(probabilities.chunks_exact_mut(m))
        .zip(evidence.iter_mut())
    {
        row.fill(0.0);
        let mut members = 0u32;
        for member in supervoxels.arena().members(s) {
            let (block, local) = surface.map_position(member);
            if semantic
                .probabilities(block, local as u16, scratch)
                .is_some()
            {
                for (r, &p) in row.iter_mut().zip(scratch.iter()) {
                    *r += libm::logf(p.max(1e-12));
                }
                members += 1;
            }
        }
        *has = members > 0;
        if members == 0 {
            row.fill(1.0 / m as f32);
            continue;
        }
        let scale = 1.0 / members as f32;
        let max = row.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b * scale));
        let mut sum = 0.0;
        for r in row.iter_mut() {
            *r = libm::expf(*r * scale - max);
            sum += *r;
        }
        row.iter_mut().for_each(|r| *r /= sum);
    }
}
