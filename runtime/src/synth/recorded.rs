//! The simulated 2D segmenter on a recorded frame (real or previously written), for
//! `svseg run --simulate PROFILE`: it needs what the renderer knows per pixel, so it is rebuilt
//! from the frame's depth, pose and per-pixel GT labels.
//!
//! Approximations (rendered streams have the exact values): range is the measured depth;
//! incidence comes from the normal of the back-projected depth image (central differences);
//! instances are the splat renderer's pseudo-instances, (class, 1 m world cell) groups, which
//! stay the same from view to view as real instances do.

use super::segmenter::{simulate_segmenter, Prediction, Profile};
use super::splat::pseudo_instance;
use super::RenderedFrame;
use svseg_core::Frame;

/// Fills `scratch` from `frame` and `labels_gt` and runs the segmenter into `out`.
/// `labels_gt` must have one NYU40 id per depth pixel.
pub fn simulate_on_recorded(
    frame: &Frame<'_>,
    labels_gt: &[u8],
    profile: Profile,
    seed: u64,
    frame_index: u64,
    scratch: &mut RenderedFrame,
    out: &mut Prediction,
) {
    let k = frame.intrinsics;
    scratch.resize(&k);
    let (w, h) = (k.width as usize, k.height as usize);
    let point_C = |u: usize, v: usize| -> Option<nalgebra::Vector3<f32>> {
        let d = frame.depth[v * w + u] as f32 * frame.depth_unit_m;
        (d > 0.0).then(|| k.ray_C(u as f32, v as f32) * d)
    };
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            scratch.depth_mm[i] = (frame.depth[i] as f32 * frame.depth_unit_m * 1000.0)
                .round()
                .min(u16::MAX as f32) as u16;
            scratch.label[i] = labels_gt[i];
            if let Some(c) = frame.colour {
                scratch.colour[i] = c[i];
            }
            let Some(p) = point_C(u, v) else {
                continue;
            };
            scratch.range_m[i] = p.z;
            let p_W = frame.T_W_C * nalgebra::Point3::from(p);
            scratch.instance[i] = pseudo_instance(labels_gt[i], [p_W.x, p_W.y, p_W.z]);
            let neighbours = (
                point_C(u.saturating_sub(1), v),
                point_C((u + 1).min(w - 1), v),
                point_C(u, v.saturating_sub(1)),
                point_C(u, (v + 1).min(h - 1)),
            );
            scratch.cos_incidence[i] = match neighbours {
                (Some(l), Some(r), Some(t), Some(b)) => {
                    let n = (r - l).cross(&(b - t));
                    let denom = n.norm() * p.norm();
                    if denom > 0.0 {
                        (n.dot(&p) / denom).abs()
                    } else {
                        1.0
                    }
                }
                _ => 1.0,
            };
        }
    }
    simulate_segmenter(scratch, profile, seed, frame_index, out);
}
