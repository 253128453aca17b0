//! The AVX-512 allocation march: the blocks crossed by 16 pixels' rays per pass.
//!
//! Why: the AVX2 march handles 8 pixels per pass and then tests every (pixel, step) pair for
//! an emitted block, a branch each; here 16 pixels share each vector operation, and the
//! emitted blocks are visited as the set bits of one 64-bit mask (bit 4 · pixel + step; up to
//! 4 steps, the default settings' 3 included; longer segments visit each emitting pixel). It writes the same list
//! as the scalar `collect_row_scalar`: the same IEEE operations in the same order per pixel
//! (`(base + col0 · rx) · inv_block`, `max(d − μ, 0)`, `near + step · s`, `t + ray · z`, the
//! ±1e9 bound and `floor`), the same validity test, and the same emission order (pixel-major,
//! step-minor, a block skipped when equal to the same step's block of the pixel to its left).

use super::apply_avx512::floor_epi32;
use crate::integrate::march::{LaneBlocks, RayMarch, NONE};
use crate::integrate::MAX_RAY_STEPS;
use crate::map::BlockCoord;
use core::arch::x86_64::*;

impl RayMarch<'_, '_> {
    /// `collect_row_avx2`'s contract with 16 pixels per pass: returns the first column
    /// it did not process, `last` holding the state after the processed pixels.
    ///
    /// # Safety
    /// The CPU must support AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(in crate::integrate) unsafe fn collect_row_avx512(
        &self,
        row: usize,
        last: &mut [BlockCoord; MAX_RAY_STEPS],
        scratch: &mut LaneBlocks<16>,
        out: &mut [BlockCoord],
        n: &mut usize,
        valid: &mut u32,
    ) -> usize {
        let k = &self.frame.intrinsics;
        let w = k.width as usize;
        let (cfg, mu) = (self.config, self.config.truncation_m);
        let r = self.row_setup(row);
        let depths = &self.frame.depth[row * w..][..w];
        let lanes = _mm512_setr_ps(
            0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0,
        );
        let none = _mm512_set1_epi32(NONE[0]);
        let unit = _mm512_set1_ps(self.frame.depth_unit_m);
        let (d_min, d_max) = (
            _mm512_set1_ps(cfg.min_depth_m),
            _mm512_set1_ps(cfg.max_depth_m),
        );
        let (mu_v, zero) = (_mm512_set1_ps(mu), _mm512_setzero_ps());
        let inv_block = _mm512_set1_ps(self.inv_block);
        let LaneBlocks { coords, emit } = scratch;
        let mut col = 0;
        while col + 16 <= w {
            // SAFETY: col + 16 <= w: 16 depth samples inside the row.
            let raw = _mm512_cvtepu16_epi32(unsafe {
                _mm256_loadu_si256(depths.as_ptr().add(col) as *const __m256i)
            });
            let d = _mm512_mul_ps(_mm512_cvtepi32_ps(raw), unit);
            let is_valid = _mm512_test_epi32_mask(raw, raw)
                & _mm512_cmp_ps_mask::<_CMP_NLT_UQ>(d, d_min)
                & _mm512_cmp_ps_mask::<_CMP_NGT_UQ>(d, d_max);
            *valid += is_valid.count_ones();
            let colf = _mm512_add_ps(_mm512_set1_ps(col as f32), lanes);
            let rx = _mm512_mul_ps(
                _mm512_sub_ps(colf, _mm512_set1_ps(k.cx)),
                _mm512_set1_ps(r.inv_fx),
            );
            let ray: [__m512; 3] = core::array::from_fn(|a| {
                let dir = _mm512_add_ps(
                    _mm512_set1_ps(r.base[a]),
                    _mm512_mul_ps(_mm512_set1_ps(r.col0[a]), rx),
                );
                _mm512_mul_ps(dir, inv_block)
            });
            let near = _mm512_max_ps(_mm512_sub_ps(d, mu_v), zero);
            let step = _mm512_mul_ps(
                _mm512_sub_ps(_mm512_add_ps(d, mu_v), near),
                _mm512_set1_ps(r.step_scale),
            );
            let mut emitting = 0u32;
            for s in 0..self.steps {
                let z = _mm512_add_ps(near, _mm512_mul_ps(step, _mm512_set1_ps(s as f32)));
                let mut differ: __mmask16 = 0;
                for a in 0..3 {
                    let p = _mm512_add_ps(_mm512_set1_ps(r.t[a]), _mm512_mul_ps(ray[a], z));
                    let c = _mm512_mask_mov_epi32(none, is_valid, floor_epi32(p));
                    // Lane i's left neighbour: lane i - 1, or the last pixel of the previous
                    // pass for lane 0.
                    let prev = _mm512_alignr_epi32::<15>(c, _mm512_set1_epi32(last[s][a]));
                    differ |= _mm512_cmpneq_epi32_mask(c, prev);
                    // SAFETY: `coords[s][a]` is 16 i32.
                    unsafe { _mm512_storeu_si512(coords[s][a].as_mut_ptr() as *mut __m512i, c) };
                    last[s][a] = coords[s][a][15];
                }
                emit[s] = (differ & is_valid) as u32;
                emitting |= emit[s];
            }
            // Pixel-major, step-minor, as the scalar path emits them.
            if self.steps <= 4 {
                // Bit 4 · lane + s of `pending`: pixel `lane` emits its step `s`; ascending
                // bits are the emission order, one loop pass per emitted block.
                let mut pending = emit[..self.steps]
                    .iter()
                    .enumerate()
                    .fold(0u64, |acc, (s, &bits)| acc | spread_by_4(bits) << s);
                while pending != 0 {
                    let bit = pending.trailing_zeros() as usize;
                    pending &= pending - 1;
                    let (lane, s) = (bit / 4, bit % 4);
                    out[*n] = [coords[s][0][lane], coords[s][1][lane], coords[s][2][lane]];
                    *n += 1;
                }
            } else {
                // Longer segments: each pixel that emits anything, its steps in order.
                while emitting != 0 {
                    let lane = emitting.trailing_zeros() as usize;
                    emitting &= emitting - 1;
                    for (s, bits) in emit.iter().enumerate().take(self.steps) {
                        if bits >> lane & 1 != 0 {
                            let c = [coords[s][0][lane], coords[s][1][lane], coords[s][2][lane]];
                            out[*n] = c;
                            *n += 1;
                        }
                    }
                }
            }
            col += 16;
        }
        col
    }
}

/// Moves bit i of the 16-bit `bits` to bit 4 i.
#[inline]
fn spread_by_4(bits: u32) -> u64 {
    let x = bits as u64 & 0xffff;
    let x = (x | x << 24) & 0x0000_00ff_0000_00ff;
    let x = (x | x << 12) & 0x000f_000f_000f_000f;
    let x = (x | x << 6) & 0x0303_0303_0303_0303;
    (x | x << 3) & 0x1111_1111_1111_1111
}

#[cfg(test)]
mod tests {
    #[test]
    fn spreading_moves_bit_i_to_bit_4i() {
        for bits in 0..=u16::MAX as u32 {
            let expected = (0..16).fold(0u64, |acc, i| acc | ((bits >> i & 1) as u64) << (4 * i));
            assert_eq!(super::spread_by_4(bits), expected, "{bits:#06x}");
        }
    }
}
