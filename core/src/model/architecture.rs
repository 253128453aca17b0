//! Layer widths of the Supervoxel-CNN as data, so one forward runs any K, M and widths.

use super::format::WeightsError;
use alloc::vec;
use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

/// Geometry channels per neighbour before the label distribution: position, colour, normal.
pub const GEOMETRY_CHANNELS: usize = 9;

/// Widest layer accepted; keeps every size product inside `usize` on 32-bit targets.
const MAX_WIDTH: u32 = 1 << 16;

/// Sizes of one Supervoxel-CNN.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq, Eq)]
pub struct Architecture {
    /// Neighbours per supervoxel, the supervoxel itself first (K).
    pub k_neighbours: u32,
    /// Output classes (M).
    pub classes: u32,
    /// Weight-net widths, first 3 (a displacement), last C (the paper: 3, 8, 16, 32, 64).
    pub weight_net_widths: Vec<u32>,
    /// MLP widths, first F·C with F = 9 + M, last M (the paper: F·64, 1024, 256, 128, 64, M).
    pub mlp_widths: Vec<u32>,
}

impl Architecture {
    /// The paper's network for `classes` outputs and K = `k_neighbours`.
    pub fn paper(k_neighbours: u32, classes: u32) -> Self {
        let f = GEOMETRY_CHANNELS as u32 + classes;
        Self {
            k_neighbours,
            classes,
            weight_net_widths: vec![3, 8, 16, 32, 64],
            mlp_widths: vec![f * 64, 1024, 256, 128, 64, classes],
        }
    }

    /// K.
    pub fn k(&self) -> usize {
        self.k_neighbours as usize
    }

    /// M.
    pub fn classes(&self) -> usize {
        self.classes as usize
    }

    /// Feature channels per neighbour, F = 9 + M.
    pub fn features(&self) -> usize {
        GEOMETRY_CHANNELS + self.classes()
    }

    /// Output width of the weight net, C.
    pub fn weight_channels(&self) -> usize {
        self.weight_net_widths.last().copied().unwrap_or(0) as usize
    }

    /// Widest hidden activation of the weight net.
    pub fn max_weight_net_width(&self) -> usize {
        self.weight_net_widths
            .iter()
            .skip(1)
            .copied()
            .max()
            .unwrap_or(0) as usize
    }

    /// Widest hidden activation of the MLP.
    pub fn max_mlp_width(&self) -> usize {
        self.mlp_widths.iter().skip(1).copied().max().unwrap_or(0) as usize
    }

    /// Weights and biases over all layers.
    pub fn parameter_count(&self) -> usize {
        let count = |w: &[u32]| -> usize {
            w.windows(2)
                .map(|p| (p[0] as usize) * (p[1] as usize) + p[1] as usize)
                .sum()
        };
        count(&self.weight_net_widths) + count(&self.mlp_widths)
    }

    /// Multiply-adds of one supervoxel's forward (weight net, product, MLP).
    pub fn macs_per_supervoxel(&self) -> usize {
        let macs = |w: &[u32]| -> usize { w.windows(2).map(|p| (p[0] * p[1]) as usize).sum() };
        self.k() * macs(&self.weight_net_widths)
            + self.k() * self.features() * self.weight_channels()
            + macs(&self.mlp_widths)
    }

    /// Checks the chain of widths: weight net from 3, MLP from F·C to M, all in range.
    pub fn validate(&self) -> Result<(), WeightsError> {
        let wn = &self.weight_net_widths;
        let mlp = &self.mlp_widths;
        if wn.len() < 2 || mlp.len() < 2 {
            return Err(WeightsError::Malformed("fewer than one layer per stage"));
        }
        let all = wn
            .iter()
            .chain(mlp)
            .chain([&self.k_neighbours, &self.classes]);
        if all.clone().any(|&w| w == 0) || all.clone().any(|&w| w > MAX_WIDTH) {
            return Err(WeightsError::Malformed("width, K or M is 0 or above 65536"));
        }
        if self.classes > 255 {
            return Err(WeightsError::Malformed("more than 255 classes"));
        }
        let check = |what, expected: usize, actual: u32| {
            if expected == actual as usize {
                Ok(())
            } else {
                Err(WeightsError::ShapeMismatch {
                    what,
                    expected,
                    actual: actual as usize,
                })
            }
        };
        check("weight_net input width", 3, wn[0])?;
        let block = self.features() * self.weight_channels();
        check("mlp input width (F·C)", block, mlp[0])?;
        check("mlp output width (M)", self.classes(), mlp[mlp.len() - 1])?;
        let mut params = wn.windows(2).chain(mlp.windows(2));
        let total = params.try_fold(0usize, |acc, p| {
            acc.checked_add((p[0] as usize).checked_mul(p[1] as usize + 1)?)
        });
        match total {
            Some(t) if t <= (isize::MAX as usize) / 8 => Ok(()),
            _ => Err(WeightsError::Malformed("architecture too large")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_sizes_match_the_issue() {
        let arch = Architecture::paper(10, 20);
        assert_eq!(arch.mlp_widths[0], 1856);
        assert_eq!(Architecture::paper(10, 21).mlp_widths[0], 1920);
        // 3·8+8 + 8·16+16 + 16·32+32 + 32·64+64 = 2872 weight-net parameters.
        let wn = 32 + 144 + 544 + 2112;
        let mlp = 1856 * 1024 + 1024 + 1024 * 256 + 256 + 256 * 128 + 128 + 128 * 64 + 64;
        assert_eq!(arch.parameter_count(), wn + mlp + 64 * 20 + 20);
        assert_eq!(arch.validate(), Ok(()));
    }

    #[test]
    fn broken_chains_are_rejected() {
        let mut arch = Architecture::paper(10, 20);
        arch.mlp_widths[0] = 1855;
        assert!(matches!(
            arch.validate(),
            Err(WeightsError::ShapeMismatch {
                expected: 1856,
                actual: 1855,
                ..
            })
        ));
        let mut arch = Architecture::paper(10, 20);
        arch.k_neighbours = 0;
        assert!(matches!(arch.validate(), Err(WeightsError::Malformed(_))));
    }
}
