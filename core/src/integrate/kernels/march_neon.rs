//! The NEON allocation march: the blocks crossed by 4 pixels' rays per pass.
//!
//! It writes the same list as the scalar `collect_row_scalar`: the same IEEE operations in the
//! same order per pixel (`(base + col0 · rx) · inv_block`, `max(d − μ, 0)`, `near + step · s`,
//! `t + ray · z`, no fused multiply-add, the ±1e9 bound and `floor`), the same validity test,
//! and the same emission order (pixel-major, step-minor, a block skipped when equal to the same
//! step's block of the pixel to its left).

use super::apply_neon::{floor_s32, lane_bits, LANES};
use crate::integrate::march::{LaneBlocks, RayMarch, NONE};
use crate::integrate::MAX_RAY_STEPS;
use crate::map::BlockCoord;
use core::arch::aarch64::*;

impl RayMarch<'_, '_> {
    /// `collect_row_scalar` for 4 pixels at a time, the same operations in the same order;
    /// returns the first column it did not process (the tail is left to the scalar path, with
    /// `last` holding the state after the processed pixels).
    ///
    /// # Safety
    /// The CPU must support NEON.
    #[target_feature(enable = "neon")]
    pub(in crate::integrate) unsafe fn collect_row_neon(
        &self,
        row: usize,
        last: &mut [BlockCoord; MAX_RAY_STEPS],
        scratch: &mut LaneBlocks<LANES>,
        out: &mut [BlockCoord],
        n: &mut usize,
        valid: &mut u32,
    ) -> usize {
        let k = &self.frame.intrinsics;
        let w = k.width as usize;
        let (cfg, mu) = (self.config, self.config.truncation_m);
        let r = self.row_setup(row);
        let depths = &self.frame.depth[row * w..][..w];
        const LANE: [f32; LANES] = [0.0, 1.0, 2.0, 3.0];
        // SAFETY: `LANE` is 4 f32.
        let lanes = unsafe { vld1q_f32(LANE.as_ptr()) };
        let none = vdupq_n_s32(NONE[0]);
        let unit = vdupq_n_f32(self.frame.depth_unit_m);
        let (d_min, d_max) = (vdupq_n_f32(cfg.min_depth_m), vdupq_n_f32(cfg.max_depth_m));
        let (mu_v, zero) = (vdupq_n_f32(mu), vdupq_n_f32(0.0));
        let inv_block = vdupq_n_f32(self.inv_block);
        let LaneBlocks { coords, emit } = scratch;
        let mut col = 0;
        while col + LANES <= w {
            // SAFETY: col + 4 <= w: 4 depth samples inside the row.
            let raw = vmovl_u16(unsafe { vld1_u16(depths.as_ptr().add(col)) });
            let d = vmulq_f32(vcvtq_f32_u32(raw), unit);
            // Invalid as in the scalar path: `raw == 0 || d < min || d > max`.
            let invalid = vorrq_u32(
                vceqzq_u32(raw),
                vorrq_u32(vcltq_f32(d, d_min), vcgtq_f32(d, d_max)),
            );
            let is_valid = vmvnq_u32(invalid);
            let valid_bits = lane_bits(is_valid);
            *valid += valid_bits.count_ones();
            let colf = vaddq_f32(vdupq_n_f32(col as f32), lanes);
            let rx = vmulq_f32(vsubq_f32(colf, vdupq_n_f32(k.cx)), vdupq_n_f32(r.inv_fx));
            let ray: [float32x4_t; 3] = core::array::from_fn(|a| {
                let dir = vaddq_f32(
                    vdupq_n_f32(r.base[a]),
                    vmulq_f32(vdupq_n_f32(r.col0[a]), rx),
                );
                vmulq_f32(dir, inv_block)
            });
            let near = vmaxnmq_f32(vsubq_f32(d, mu_v), zero);
            let step = vmulq_f32(
                vsubq_f32(vaddq_f32(d, mu_v), near),
                vdupq_n_f32(r.step_scale),
            );
            for s in 0..self.steps {
                let z = vaddq_f32(near, vmulq_f32(step, vdupq_n_f32(s as f32)));
                let mut differ = vdupq_n_u32(0);
                for a in 0..3 {
                    let p = vaddq_f32(vdupq_n_f32(r.t[a]), vmulq_f32(ray[a], z));
                    let c = vbslq_s32(is_valid, floor_s32(p), none);
                    // Lane i's left neighbour: lane i - 1, or the last pixel of the previous
                    // pass for lane 0.
                    let prev = vextq_s32::<3>(vdupq_n_s32(last[s][a]), c);
                    differ = vorrq_u32(differ, vmvnq_u32(vceqq_s32(c, prev)));
                    // SAFETY: `coords[s][a]` is 4 i32.
                    unsafe { vst1q_s32(coords[s][a].as_mut_ptr(), c) };
                    last[s][a] = coords[s][a][LANES - 1];
                }
                emit[s] = lane_bits(differ) & valid_bits;
            }
            if valid_bits != 0 {
                // Pixel-major, step-minor, as the scalar path emits them.
                #[allow(clippy::needless_range_loop)]
                for lane in 0..LANES {
                    for s in 0..self.steps {
                        if emit[s] & (1 << lane) != 0 {
                            out[*n] = [coords[s][0][lane], coords[s][1][lane], coords[s][2][lane]];
                            *n += 1;
                        }
                    }
                }
            }
            col += LANES;
        }
        col
    }
}
