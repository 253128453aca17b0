//! How the fused 2D labels reach the network: the weighting of the member voxels in a
//! supervoxel's label distribution P(s), and the residual label path on the logits.
//!
//! Residual path (a deviation from the paper, which feeds P(s) only as input features): the
//! classifier's logits get `α · ln(P_0 + ε)` added, `P_0` the supervoxel's own label
//! distribution. With a zero classifier the output is P_0 sharpened by α, so an untrained or
//! out-of-distribution network returns its label input instead of inventing classes; the
//! network learns corrections to the labels, not the labels themselves. A supervoxel without
//! labels (P_0 all zero) gets the same offset on every class, which the softmax ignores.

use serde::{Deserialize, Serialize};

/// ε of the residual path: a class absent from P_0 starts ln(0.01) ≈ −4.6 below a sure one.
pub const RESIDUAL_EPSILON: f32 = 0.01;

/// What one member voxel adds to its supervoxel's label distribution P(s).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LabelWeighting {
    /// One per labelled voxel (the rule of format version 2 and earlier models).
    #[default]
    VoxelCount,
    /// The paper's W(v) (algorithms.md §3.2), taken as `1 + max(W, 0)`: the max-pooling
    /// confidence restarts at 0 when a voxel's label flips, and the `+ 1` keeps such contested
    /// voxels in P(s) instead of dropping exactly them.
    FusionWeight,
    /// The supervoxel's Bayes posterior: the normalised geometric mean of its members'
    /// SemanticFusion distributions, the `psf` rule (`segment::psf`). A model with this
    /// weighting makes the engine fuse 2D labels by Bayes instead of max-pooling, so the
    /// segmenter's per-pixel confidences reach the network [DESIGN: the paper max-pools]. The
    /// Bayes side arena (`labels.sf_max_voxels`, 2 M voxels ≈ 80 MB at 20 classes) then caps
    /// the labelled voxels; votes beyond it are refused and counted, as in `sf`.
    Posterior,
}

impl LabelWeighting {
    /// The per-voxel label fusion the weighting reads: Bayes for [`Self::Posterior`], the
    /// paper's max-pooling otherwise.
    pub fn label_fusion(self) -> crate::labels::LabelFusionMode {
        match self {
            LabelWeighting::Posterior => crate::labels::LabelFusionMode::Bayes,
            _ => crate::labels::LabelFusionMode::MaxPool,
        }
    }
}

/// The label path settings a model was trained with (stored in its weights file).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct LabelPath {
    /// Weighting of P(s).
    pub weighting: LabelWeighting,
    /// α of the residual path (finite, ≥ 0); 0 turns it off (the paper's network).
    pub residual_alpha: f32,
}

impl Default for LabelPath {
    /// The paper's network: voxel counts, no residual path.
    fn default() -> Self {
        Self {
            weighting: LabelWeighting::VoxelCount,
            residual_alpha: 0.0,
        }
    }
}

impl LabelPath {
    /// Adds `α · ln(P_0 + ε)` to each row of `logits` (`n × M`); `features` holds the rows'
    /// raw inputs (`n × K × F`), whose entry 0 ends with P_0. No-op for α = 0.
    pub fn add_residual(&self, features: &[f32], k: usize, f: usize, logits: &mut [f32]) {
        let alpha = self.residual_alpha;
        let m = f - super::architecture::GEOMETRY_CHANNELS;
        if alpha == 0.0 || m == 0 {
            return;
        }
        for (row, x) in logits.chunks_exact_mut(m).zip(features.chunks_exact(k * f)) {
            let p0 = &x[f - m..f];
            for (l, &p) in row.iter_mut().zip(p0) {
                *l += alpha * libm::logf(p + RESIDUAL_EPSILON);
            }
        }
    }

    /// α must be finite and non-negative.
    pub fn validate(&self) -> Result<(), super::WeightsError> {
        match self.residual_alpha.is_finite() && self.residual_alpha >= 0.0 {
            true => Ok(()),
            false => Err(super::WeightsError::Malformed(
                "label_path.residual_alpha not finite and >= 0",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn residual_adds_alpha_log_of_the_own_distribution_only() {
        // K = 2, M = 2, F = 11: entry 0's P_0 = (0.75, 0.25), entry 1's P = (0, 1) is ignored.
        let mut x = [0.0f32; 22];
        x[9] = 0.75;
        x[10] = 0.25;
        x[21] = 1.0;
        let path = LabelPath {
            weighting: LabelWeighting::VoxelCount,
            residual_alpha: 2.0,
        };
        let mut logits = [1.0f32, -1.0];
        path.add_residual(&x, 2, 11, &mut logits);
        let expected = [1.0 + 2.0 * libm::logf(0.76), -1.0 + 2.0 * libm::logf(0.26)];
        assert_eq!(logits, expected);
        let mut off = [1.0f32, -1.0];
        LabelPath::default().add_residual(&x, 2, 11, &mut off);
        assert_eq!(off, [1.0, -1.0]);
    }

    #[test]
    fn negative_or_nan_alpha_is_malformed() {
        for alpha in [-0.5, f32::NAN, f32::INFINITY] {
            let path = LabelPath {
                weighting: LabelWeighting::FusionWeight,
                residual_alpha: alpha,
            };
            assert!(path.validate().is_err());
        }
    }
}
