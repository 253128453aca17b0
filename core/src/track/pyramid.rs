//! The input depth pyramid: metres at full resolution, then each level a 2×2 reduction.

use super::level_intrinsics;
use crate::camera::{Frame, Intrinsics};
use alloc::vec::Vec;

/// Pyramid levels (the length of `TrackingConfig::iterations`).
pub(super) const LEVELS: usize = 3;

/// Samples of a 2×2 cell farther than this from its first valid sample are left out of the
/// reduction, metres: they lie across a depth edge (KinectFusion's 3σ gate).
const EDGE_GATE_M: f32 = 0.03;

/// Depth per level, metres, row-major; 0 = no measurement.
#[derive(Default)]
pub(super) struct Pyramid {
    pub(super) levels: [Vec<f32>; LEVELS],
    pub(super) intrinsics: [Option<Intrinsics>; LEVELS],
}

impl Pyramid {
    /// Fills the levels from `frame` (depths outside [min, max] are no measurement).
    pub(super) fn build(&mut self, frame: &Frame<'_>, min_depth_m: f32, max_depth_m: f32) {
        let k = frame.intrinsics;
        for l in 0..LEVELS {
            let kl = level_intrinsics(&k, l);
            self.levels[l].resize(kl.pixel_count(), 0.0);
            self.intrinsics[l] = Some(kl);
        }
        for (d, &raw) in self.levels[0].iter_mut().zip(frame.depth) {
            let m = raw as f32 * frame.depth_unit_m;
            *d = if raw != 0 && m >= min_depth_m && m <= max_depth_m {
                m
            } else {
                0.0
            };
        }
        for l in 1..LEVELS {
            let (fine, coarse) = self.levels.split_at_mut(l);
            let fine = &fine[l - 1];
            let fine_w = (k.width >> (l - 1)) as usize;
            let w = (k.width >> l) as usize;
            for (i, out) in coarse[0].iter_mut().enumerate() {
                let (x, y) = (2 * (i % w), 2 * (i / w));
                let cell = [(x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1)];
                let samples =
                    cell.map(|(cx, cy)| fine.get(cy * fine_w + cx).copied().unwrap_or(0.0));
                let first = samples.iter().copied().find(|&d| d > 0.0).unwrap_or(0.0);
                let kept = samples
                    .iter()
                    .filter(|&&d| d > 0.0 && (d - first).abs() <= EDGE_GATE_M);
                let (sum, n) = kept.fold((0.0, 0.0), |(s, n), &d| (s + d, n + 1.0));
                *out = if n > 0.0 { sum / n } else { 0.0 };
            }
        }
    }
}
