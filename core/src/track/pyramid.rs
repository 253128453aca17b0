//! The input depth pyramid: metres at full resolution, then each level a 2×2 reduction, and
//! per level the camera-frame points and normals (KinectFusion's vertex and normal maps),
//! computed once per frame rather than in every ICP iteration.

use super::level_intrinsics;
use crate::camera::{Frame, Intrinsics};
use alloc::vec::Vec;

/// Pyramid levels (the length of `TrackingConfig::iterations`).
pub(super) const LEVELS: usize = 3;

/// Pixels between a point and the neighbours its normal is taken from, per level: 2 at full
/// resolution, so the two finest levels' normals span the same 4 full-resolution pixels (a
/// 1-pixel stencil there follows the sensor noise and rejects good correspondences).
const NORMAL_STEP_PX: [usize; LEVELS] = [2, 1, 1];

/// Samples of a 2×2 cell farther than this from its first valid sample are left out of the
/// reduction, metres: they lie across a depth edge (KinectFusion's 3σ gate).
const EDGE_GATE_M: f32 = 0.03;

/// Depth per level, metres, row-major; 0 = no measurement.
#[derive(Default)]
pub(super) struct Pyramid {
    pub(super) levels: [Vec<f32>; LEVELS],
    /// Camera-frame point of each pixel per level, metres; the origin where there is no depth.
    pub(super) points_C: [Vec<[f32; 3]>; LEVELS],
    /// Unit camera-frame normal of each pixel per level, facing the camera; zero within
    /// `NORMAL_STEP_PX` of the border and where a neighbour lacks depth or lies across a depth
    /// edge.
    pub(super) normals_C: [Vec<[f32; 3]>; LEVELS],
    /// Pixels with depth per level.
    pub(super) valid: [usize; LEVELS],
    /// Luma (Rec. 601, 0..1) per level, 2 × 2 means; −1 where the frame has no colour.
    pub(super) intensity: [Vec<f32>; LEVELS],
    pub(super) intrinsics: [Option<Intrinsics>; LEVELS],
}

impl Pyramid {
    /// Fills the levels from `frame` (depths outside [min, max] are no measurement), and the
    /// intensity levels when `with_intensity` (else they are only sized).
    pub(super) fn build(
        &mut self,
        frame: &Frame<'_>,
        min_depth_m: f32,
        max_depth_m: f32,
        with_intensity: bool,
    ) {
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
        self.build_intensity(frame, with_intensity);
        for (l, &step) in NORMAL_STEP_PX.iter().enumerate() {
            let kl = level_intrinsics(&k, l);
            let w = kl.width as usize;
            self.points_C[l].resize(kl.pixel_count(), [0.0; 3]);
            let (fx_inv, fy_inv) = (1.0 / kl.fx, 1.0 / kl.fy);
            let pixels = self.points_C[l].iter_mut().zip(&self.levels[l]);
            for (i, (p, &d)) in pixels.enumerate() {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                *p = [(x - kl.cx) * fx_inv * d, (y - kl.cy) * fy_inv * d, d];
            }
            self.valid[l] = self.levels[l].iter().filter(|&&d| d > 0.0).count();
            self.normals_C[l].resize(kl.pixel_count(), [0.0; 3]);
            super::icp::normals(&self.points_C[l], w, step, &mut self.normals_C[l]);
        }
    }

    /// Sizes the intensity levels and, when `fill`, fills them from `frame`'s colour (−1
    /// everywhere without colour).
    fn build_intensity(&mut self, frame: &Frame<'_>, fill: bool) {
        let k = frame.intrinsics;
        for l in 0..LEVELS {
            self.intensity[l].resize(level_intrinsics(&k, l).pixel_count(), -1.0);
        }
        if !fill {
            return;
        }
        let Some(colour) = frame.colour else {
            self.intensity.iter_mut().for_each(|i| i.fill(-1.0));
            return;
        };
        for (i, &rgb) in self.intensity[0].iter_mut().zip(colour) {
            *i = crate::camera::luma(rgb);
        }
        for l in 1..LEVELS {
            let (fine, coarse) = self.intensity.split_at_mut(l);
            let fine = &fine[l - 1];
            let fine_w = (k.width >> (l - 1)) as usize;
            let w = (k.width >> l) as usize;
            for (i, out) in coarse[0].iter_mut().enumerate() {
                let (x, y) = (2 * (i % w), 2 * (i / w));
                let at = |cx: usize, cy: usize| fine[cy * fine_w + cx];
                *out = 0.25 * (at(x, y) + at(x + 1, y) + at(x, y + 1) + at(x + 1, y + 1));
            }
        }
    }

    /// Writes into `starts_m` (one per pixel of `level`) the nearest depth of each pixel's
    /// 3 × 3 neighbourhood less `margin_m`, or 0 where the neighbourhood has no depth or the
    /// start would not be in front of the camera.
    pub(super) fn ray_starts(&self, level: usize, margin_m: f32, starts_m: &mut [f32]) {
        let Some(k) = self.intrinsics[level] else {
            starts_m.fill(0.0);
            return;
        };
        let (w, h) = (k.width as usize, k.height as usize);
        let depth = &self.levels[level];
        for (i, start) in starts_m.iter_mut().enumerate().take(w * h) {
            let (x, y) = (i % w, i / w);
            let mut nearest = f32::INFINITY;
            for ny in y.saturating_sub(1)..(y + 2).min(h) {
                for nx in x.saturating_sub(1)..(x + 2).min(w) {
                    let d = depth[ny * w + nx];
                    if d > 0.0 && d < nearest {
                        nearest = d;
                    }
                }
            }
            let s = nearest - margin_m;
            *start = if s.is_finite() && s > 0.0 { s } else { 0.0 };
        }
    }
}
