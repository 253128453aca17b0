//! The AVX2 allocation march: the blocks crossed by 8 pixels' rays per pass.
//!
//! Why: the march evaluates a few ray steps for every valid pixel of the frame; 8 pixels share
//! each vector operation here. It writes the same list as the scalar `collect_row_scalar`: the
//! same IEEE operations in the same order per pixel (no FMA; `floor` after the same ±1e9
//! bound), the same validity test and the same emission order.

use crate::integrate::march::{LaneBlocks, RayMarch, NONE};
use crate::integrate::MAX_RAY_STEPS;
use crate::map::BlockCoord;
use core::arch::x86_64::*;

impl RayMarch<'_, '_> {
    /// [`Self::collect_row_scalar`] for 8 pixels at a time, the same operations in the same
    /// order; returns the first column it did not process (the tail is left to the scalar path,
    /// with `last` holding the state after the processed pixels).
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(in crate::integrate) unsafe fn collect_row_avx2(
        &self,
        row: usize,
        last: &mut [BlockCoord; MAX_RAY_STEPS],
        scratch: &mut LaneBlocks<8>,
        out: &mut [BlockCoord],
        n: &mut usize,
        valid: &mut u32,
    ) -> usize {
        let k = &self.frame.intrinsics;
        let w = k.width as usize;
        let (cfg, mu) = (self.config, self.config.truncation_m);
        let r = self.row_setup(row);
        let depths = &self.frame.depth[row * w..][..w];
        let lanes = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        let rotate = _mm256_setr_epi32(7, 0, 1, 2, 3, 4, 5, 6);
        let none = _mm256_set1_epi32(NONE[0]);
        let unit = _mm256_set1_ps(self.frame.depth_unit_m);
        let (d_min, d_max) = (
            _mm256_set1_ps(cfg.min_depth_m),
            _mm256_set1_ps(cfg.max_depth_m),
        );
        let (mu_v, zero) = (_mm256_set1_ps(mu), _mm256_setzero_ps());
        let (lo, hi) = (_mm256_set1_ps(-1e9), _mm256_set1_ps(1e9));
        let inv_block = _mm256_set1_ps(self.inv_block);
        let LaneBlocks { coords, emit } = scratch;
        let mut col = 0;
        while col + 8 <= w {
            // SAFETY: col + 8 <= w: 8 depth samples inside the row.
            let raw = _mm256_cvtepu16_epi32(unsafe {
                _mm_loadu_si128(depths.as_ptr().add(col) as *const __m128i)
            });
            let d = _mm256_mul_ps(_mm256_cvtepi32_ps(raw), unit);
            let is_valid = _mm256_andnot_si256(
                _mm256_cmpeq_epi32(raw, _mm256_setzero_si256()),
                _mm256_castps_si256(_mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_NLT_UQ>(d, d_min),
                    _mm256_cmp_ps::<_CMP_NGT_UQ>(d, d_max),
                )),
            );
            let valid_bits = _mm256_movemask_ps(_mm256_castsi256_ps(is_valid)) as u32;
            *valid += valid_bits.count_ones();
            let colf = _mm256_add_ps(_mm256_set1_ps(col as f32), lanes);
            let rx = _mm256_mul_ps(
                _mm256_sub_ps(colf, _mm256_set1_ps(k.cx)),
                _mm256_set1_ps(r.inv_fx),
            );
            let ray: [__m256; 3] = core::array::from_fn(|a| {
                let dir = _mm256_add_ps(
                    _mm256_set1_ps(r.base[a]),
                    _mm256_mul_ps(_mm256_set1_ps(r.col0[a]), rx),
                );
                _mm256_mul_ps(dir, inv_block)
            });
            let near = _mm256_max_ps(_mm256_sub_ps(d, mu_v), zero);
            let step = _mm256_mul_ps(
                _mm256_sub_ps(_mm256_add_ps(d, mu_v), near),
                _mm256_set1_ps(r.step_scale),
            );
            for s in 0..self.steps {
                let z = _mm256_add_ps(near, _mm256_mul_ps(step, _mm256_set1_ps(s as f32)));
                let mut differ = _mm256_setzero_si256();
                for a in 0..3 {
                    let p = _mm256_add_ps(_mm256_set1_ps(r.t[a]), _mm256_mul_ps(ray[a], z));
                    let p = _mm256_min_ps(_mm256_max_ps(p, lo), hi);
                    let c = _mm256_cvttps_epi32(_mm256_floor_ps(p));
                    let c = _mm256_blendv_epi8(none, c, is_valid);
                    let prev = _mm256_permutevar8x32_epi32(c, rotate);
                    let prev = _mm256_blend_epi32::<1>(prev, _mm256_set1_epi32(last[s][a]));
                    differ = _mm256_or_si256(
                        differ,
                        _mm256_xor_si256(_mm256_cmpeq_epi32(c, prev), _mm256_set1_epi32(-1)),
                    );
                    // SAFETY: `coords[s][a]` is 8 i32.
                    unsafe { _mm256_storeu_si256(coords[s][a].as_mut_ptr() as *mut __m256i, c) };
                    last[s][a] = coords[s][a][7];
                }
                emit[s] = _mm256_movemask_ps(_mm256_castsi256_ps(differ)) as u32 & valid_bits;
            }
            if valid_bits != 0 {
                // Pixel-major, step-minor, as the scalar path emits them.
                #[allow(clippy::needless_range_loop)]
                for lane in 0..8 {
                    for s in 0..self.steps {
                        if emit[s] & (1 << lane) != 0 {
                            out[*n] = [coords[s][0][lane], coords[s][1][lane], coords[s][2][lane]];
                            *n += 1;
                        }
                    }
                }
            }
            col += 8;
        }
        col
    }
}
