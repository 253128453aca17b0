//! The NEON per-voxel update of one block: half an x-row (4 voxels) per pass, bit-identical to
//! the scalar `update_block`.
//!
//! Each lane's camera-frame position is built with the scalar expressions
//! (`(pz + e1 · y) + e0 · x`, per component), projected, range-checked and converted with the
//! same IEEE operations and comparisons as the scalar `sample` and the x86 kernels; NEON has no
//! gather, so the accepted lanes' depth samples are read one by one. The accepted lanes are
//! then applied by [`LaneApply::apply_half_row`], which matches the scalar apply.

use super::apply_neon::{lane_bits, LANES};
use super::LaneApply;
use crate::integrate::update::VoxelUpdate;
use crate::map::{Block, RowMasks, BLOCK_SIDE};
use core::arch::aarch64::*;
use nalgebra::Point3;

impl VoxelUpdate<'_, '_> {
    /// The NEON form of `update_block`, lanes in voxel order; keeps `masks` current for every
    /// row written.
    ///
    /// # Safety
    /// The CPU must support NEON.
    #[target_feature(enable = "neon")]
    pub(in crate::integrate) unsafe fn update_block_neon(
        &self,
        block: &mut Block,
        masks: &mut RowMasks,
        origin_C: Point3<f32>,
    ) -> u32 {
        let k = &self.frame.intrinsics;
        let cfg = self.config;
        let apply = LaneApply::of(self);
        let (quads, _) = block.voxels.as_chunks_mut::<LANES>();
        let zero = vdupq_n_f32(0.0);
        let one = vdupq_n_f32(1.0);
        let half = vdupq_n_f32(0.5);
        let (fx, fy) = (vdupq_n_f32(k.fx), vdupq_n_f32(k.fy));
        let (cx, cy) = (vdupq_n_f32(k.cx), vdupq_n_f32(k.cy));
        let (w, h) = (vdupq_n_f32(k.width as f32), vdupq_n_f32(k.height as f32));
        let width = k.width as usize;
        let unit = vdupq_n_f32(self.frame.depth_unit_m);
        let (d_min, d_max) = (vdupq_n_f32(cfg.min_depth_m), vdupq_n_f32(cfg.max_depth_m));
        let inv_mu = vdupq_n_f32(self.inv_mu);
        let minus_one = vdupq_n_f32(-1.0);
        // `e0 · x` of each lane, for the two halves of a row.
        let steps: [[float32x4_t; 3]; 2] = core::array::from_fn(|part| {
            let xs: [f32; LANES] = core::array::from_fn(|l| (LANES * part + l) as f32);
            // SAFETY: `xs` is 4 f32.
            let xs = unsafe { vld1q_f32(xs.as_ptr()) };
            [self.e[0].x, self.e[0].y, self.e[0].z].map(|e| vmulq_f32(vdupq_n_f32(e), xs))
        });
        let mut n = 0;
        for z in 0..BLOCK_SIDE {
            let pz = origin_C + self.e[2] * z as f32;
            for y in 0..BLOCK_SIDE {
                let py = pz + self.e[1] * y as f32;
                let row = z * BLOCK_SIDE + y;
                let (mut updated, mut negative) = (0u8, 0u8);
                for (part, [dx, dy, dz]) in steps.iter().enumerate() {
                    let px_ = vaddq_f32(vdupq_n_f32(py.x), *dx);
                    let py_ = vaddq_f32(vdupq_n_f32(py.y), *dy);
                    let pz_ = vaddq_f32(vdupq_n_f32(py.z), *dz);
                    let in_front = vcgtq_f32(pz_, zero);
                    let inv_z = vdivq_f32(one, pz_);
                    let uf = vaddq_f32(vaddq_f32(vmulq_f32(vmulq_f32(fx, px_), inv_z), cx), half);
                    let vf = vaddq_f32(vaddq_f32(vmulq_f32(vmulq_f32(fy, py_), inv_z), cy), half);
                    let inside = vandq_u32(
                        vandq_u32(vcgeq_f32(uf, zero), vcgeq_f32(vf, zero)),
                        vandq_u32(vcltq_f32(uf, w), vcltq_f32(vf, h)),
                    );
                    let mut mask = vandq_u32(in_front, inside);
                    if vmaxvq_u32(mask) == 0 {
                        continue;
                    }
                    // Rejected lanes read pixel 0, which is always in bounds.
                    let u = vcvtq_u32_f32(vreinterpretq_f32_u32(vandq_u32(
                        vreinterpretq_u32_f32(uf),
                        mask,
                    )));
                    let v = vcvtq_u32_f32(vreinterpretq_f32_u32(vandq_u32(
                        vreinterpretq_u32_f32(vf),
                        mask,
                    )));
                    let (mut us, mut vs) = ([0u32; LANES], [0u32; LANES]);
                    // SAFETY: `us` and `vs` are 4 u32.
                    unsafe { (vst1q_u32(us.as_mut_ptr(), u), vst1q_u32(vs.as_mut_ptr(), v)) };
                    let pixels: [usize; LANES] =
                        core::array::from_fn(|l| vs[l] as usize * width + us[l] as usize);
                    let samples = pixels.map(|p| u32::from(self.frame.depth[p]));
                    // SAFETY: `samples` is 4 u32.
                    let raw = unsafe { vld1q_u32(samples.as_ptr()) };
                    let d = vmulq_f32(vcvtq_f32_u32(raw), unit);
                    let has_depth = vtstq_u32(raw, raw);
                    // The negations of the scalar rejections `d < min || d > max` and
                    // `f < -1`, so NaN passes as there.
                    let in_range = vmvnq_u32(vorrq_u32(vcltq_f32(d, d_min), vcgtq_f32(d, d_max)));
                    let f = vmulq_f32(vsubq_f32(d, pz_), inv_mu);
                    let near = vmvnq_u32(vcltq_f32(f, minus_one));
                    mask = vandq_u32(mask, vandq_u32(has_depth, vandq_u32(in_range, near)));
                    let bits = lane_bits(mask);
                    if bits == 0 {
                        continue;
                    }
                    // SAFETY: NEON as this function; every lane is a pixel inside the image
                    // (`inside`, or pixel 0), whose colour image (if any) has as many pixels
                    // (`Frame::validate`).
                    let signs = unsafe {
                        apply.apply_half_row(
                            &mut quads[2 * row + part],
                            mask,
                            vminnmq_f32(f, one),
                            &pixels,
                        )
                    };
                    updated |= (bits as u8) << (LANES * part);
                    negative |= signs << (LANES * part);
                    n += bits.count_ones();
                }
                if updated != 0 {
                    masks.note_row(row, updated, negative);
                }
            }
        }
        n
    }
}
