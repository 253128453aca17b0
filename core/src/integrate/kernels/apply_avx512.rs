//! The AVX-512 TSDF and colour update of the accepted voxels of two x-rows, 16 voxels at once,
//! and the depth and colour gathers it reads its samples with.
//!
//! Why: [`super::apply_avx2`] with twice the lanes, so a block's 64 rows take 32 passes instead
//! of 64. It matches the scalar [`crate::integrate::update::VoxelUpdate`] apply bit for bit the same way:
//! the two rows (256 bytes) are loaded as four 64-byte vectors and transposed to four vectors of
//! 32-bit voxel words, each field is updated with the scalar path's IEEE operations in the same
//! order (`vdivps`/`vmulps`/`vaddps` round as their scalar forms; no FMA, no reciprocal
//! approximation; the same ±1e9 bound then `floor` (`vrndscaleps` toward −∞) as `floor_i32`;
//! the same truncating `as i16`/`as u8` conversions), and the untouched lanes and fields are
//! blended back under the accept mask before the rows are transposed back and stored whole.
//! Only AVX-512F is used (mask registers replace the AVX2 blend vectors).
//!
//! The transpose leaves lanes in the order voxel = [`LANE_VOXEL`] (voxel `8 · row + x` of the
//! pair); the caller samples in that order too, so no lane is permuted here.

use super::LaneApply;
use crate::map::{Voxel, BLOCK_SIDE, TSDF_SCALE};
use core::arch::x86_64::*;

/// Voxel (`8 · row + x` within the row pair) of each lane after [`transpose`].
pub(in crate::integrate) const LANE_VOXEL: [i32; 16] =
    [0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15];

impl LaneApply<'_> {
    /// Updates the voxels of the two rows `rows` whose lane is set in `accept` with the
    /// truncated normalised SDF `f` (already clamped to ≤ 1) and colour pixel `pixels`, lanes in
    /// [`LANE_VOXEL`] order; returns the TSDF sign bits afterwards, in lane order.
    ///
    /// # Safety
    /// The CPU must support AVX-512F and every accepted lane of `pixels` must index the colour
    /// image.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(in crate::integrate) unsafe fn apply_row_pair(
        &self,
        rows: &mut [Voxel; 2 * BLOCK_SIDE],
        accept: __mmask16,
        f: __m512,
        pixels: __m512i,
    ) -> __mmask16 {
        let byte = _mm512_set1_epi32(0xff);
        let one = _mm512_set1_ps(1.0);
        let half = _mm512_set1_ps(0.5);
        let scale = _mm512_set1_ps(TSDF_SCALE);
        let max_w = _mm512_set1_ps(self.max_w);
        let p = rows.as_mut_ptr() as *mut __m512i;
        // SAFETY: `rows` is 16 voxels of 16 bytes: four unaligned 64-byte loads.
        let loaded: [__m512i; 4] =
            core::array::from_fn(|q| unsafe { _mm512_loadu_si512(p.add(q)) });
        // Words as in `apply_avx2`: k1 tsdf | label_confidence << 16, k2 weight |
        // colour_weight << 8 | r << 16 | g << 24, k3 b | label << 8 | ...
        let [k0, k1, k2, k3] = transpose(loaded);

        // `sdf = (tsdf / TSDF_SCALE * w + f) / (w + 1)`, `tsdf = floor(sdf * TSDF_SCALE + 0.5)`.
        let tsdf_old = _mm512_cvtepi32_ps(_mm512_srai_epi32::<16>(_mm512_slli_epi32::<16>(k1)));
        let w_old = _mm512_cvtepi32_ps(_mm512_and_si512(k2, byte));
        let w_next = _mm512_add_ps(w_old, one);
        let sdf = _mm512_div_ps(
            _mm512_add_ps(_mm512_mul_ps(_mm512_div_ps(tsdf_old, scale), w_old), f),
            w_next,
        );
        let tsdf = floor_epi32(_mm512_add_ps(_mm512_mul_ps(sdf, scale), half));
        let low16 = _mm512_set1_epi32(0xffff);
        let k1_new = _mm512_or_si512(
            _mm512_andnot_si512(low16, k1),
            _mm512_and_si512(tsdf, low16),
        );
        // `min(w + 1, max_w) as u8`: in 0..=255 since max_w is a u8.
        let w_new = _mm512_cvttps_epi32(_mm512_min_ps(w_next, max_w));
        let mut k2_new = _mm512_or_si512(_mm512_andnot_si512(byte, k2), w_new);
        let mut k3_new = k3;

        let in_band =
            _mm512_cmp_ps_mask::<_CMP_LE_OQ>(_mm512_abs_ps(f), _mm512_set1_ps(self.colour_band));
        let coloured = accept & in_band;
        if let Some(colour) = self.colour.filter(|_| coloured != 0) {
            // SAFETY: AVX-512F as this function; the accepted pixels index the colour image.
            let s = unsafe { gather_colour(colour, coloured, pixels) };
            let wc = _mm512_cvtepi32_ps(_mm512_and_si512(_mm512_srli_epi32::<8>(k2), byte));
            let wc_next = _mm512_add_ps(wc, one);
            let (r_old, g_old) = (
                _mm512_and_si512(_mm512_srli_epi32::<16>(k2), byte),
                _mm512_srli_epi32::<24>(k2),
            );
            let r = average(r_old, _mm512_and_si512(s, byte), wc, wc_next);
            let g_sample = _mm512_and_si512(_mm512_srli_epi32::<8>(s), byte);
            let g = average(g_old, g_sample, wc, wc_next);
            let b_sample = _mm512_and_si512(_mm512_srli_epi32::<16>(s), byte);
            let b = average(_mm512_and_si512(k3, byte), b_sample, wc, wc_next);
            let wc_new = _mm512_cvttps_epi32(_mm512_min_ps(wc_next, max_w));
            let k2_col = _mm512_or_si512(
                _mm512_or_si512(w_new, _mm512_slli_epi32::<8>(wc_new)),
                _mm512_or_si512(_mm512_slli_epi32::<16>(r), _mm512_slli_epi32::<24>(g)),
            );
            k2_new = _mm512_mask_mov_epi32(k2_new, coloured, k2_col);
            let k3_col = _mm512_or_si512(_mm512_andnot_si512(byte, k3), b);
            k3_new = _mm512_mask_mov_epi32(k3, coloured, k3_col);
        }
        let k1 = _mm512_mask_mov_epi32(k1, accept, k1_new);
        let k2 = _mm512_mask_mov_epi32(k2, accept, k2_new);
        let stored = transpose([k0, k1, k2, k3_new]);
        for (q, v) in stored.into_iter().enumerate() {
            // SAFETY: as the loads above.
            unsafe { _mm512_storeu_si512(p.add(q), v) };
        }
        // Sign of each voxel's tsdf: bit 15 of its word k1.
        _mm512_test_epi32_mask(k1, _mm512_set1_epi32(0x8000))
    }
}

/// `depth[pixel]` of each lane of `lanes` (0 in the others). A 4-byte gather at `2 · pixel`
/// reads the sample and the next one, so lanes at the image's last pixel (whose next sample
/// would be out of bounds) are left out of the gather and filled alone.
///
/// # Safety
/// The CPU must support AVX-512F and every lane of `pixel` in `lanes` must be in
/// `0..depth.len()`.
#[target_feature(enable = "avx512f")]
#[inline]
pub(in crate::integrate) unsafe fn gather_depth(
    depth: &[u16],
    lanes: __mmask16,
    pixel: __m512i,
) -> __m512i {
    let Some(&last_depth) = depth.last() else {
        return _mm512_setzero_si512();
    };
    let at_last = _mm512_cmpeq_epi32_mask(pixel, _mm512_set1_epi32(depth.len() as i32 - 1));
    // SAFETY: the gathered lanes have pixel + 1 < depth.len(), so both samples they read are
    // inside `depth`.
    let pairs = unsafe {
        _mm512_mask_i32gather_epi32::<2>(
            _mm512_setzero_si512(),
            lanes & !at_last,
            pixel,
            depth.as_ptr() as *const i32,
        )
    };
    let raw = _mm512_and_si512(pairs, _mm512_set1_epi32(0xffff));
    _mm512_mask_mov_epi32(raw, lanes & at_last, _mm512_set1_epi32(last_depth as i32))
}

/// `colour[pixel]` of each lane of `lanes` as `r | g << 8 | b << 16` (the top byte is not
/// cleared; other lanes 0). A 4-byte gather at `3 · pixel` reads the pixel and one byte more,
/// so lanes at the image's last pixel are left out of the gather and filled alone.
///
/// # Safety
/// The CPU must support AVX-512F and every lane of `pixel` in `lanes` must be in
/// `0..colour.len()`.
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn gather_colour(colour: &[[u8; 3]], lanes: __mmask16, pixel: __m512i) -> __m512i {
    let Some(&[r, g, b]) = colour.last() else {
        return _mm512_setzero_si512();
    };
    let at_last = _mm512_cmpeq_epi32_mask(pixel, _mm512_set1_epi32(colour.len() as i32 - 1));
    let offset = _mm512_add_epi32(_mm512_add_epi32(pixel, pixel), pixel);
    // SAFETY: the gathered lanes have pixel + 1 < colour.len(), so the 4 bytes they read at
    // 3 · pixel are inside `colour`.
    let rgbx = unsafe {
        _mm512_mask_i32gather_epi32::<1>(
            _mm512_setzero_si512(),
            lanes & !at_last,
            offset,
            colour.as_ptr() as *const i32,
        )
    };
    let last = i32::from_le_bytes([r, g, b, 0]);
    _mm512_mask_mov_epi32(rgbx, lanes & at_last, _mm512_set1_epi32(last))
}

/// `floor_i32(avg + 0.5) as u8` of `avg = (stored * wc + sample) / wc_next`, the scalar colour
/// average, in 16 lanes.
#[target_feature(enable = "avx512f")]
#[inline]
fn average(stored: __m512i, sample: __m512i, wc: __m512, wc_next: __m512) -> __m512i {
    let sum = _mm512_add_ps(
        _mm512_mul_ps(_mm512_cvtepi32_ps(stored), wc),
        _mm512_cvtepi32_ps(sample),
    );
    let avg = _mm512_div_ps(sum, wc_next);
    let rounded = floor_epi32(_mm512_add_ps(avg, _mm512_set1_ps(0.5)));
    _mm512_and_si512(rounded, _mm512_set1_epi32(0xff))
}

/// `crate::num::floor_i32` in 16 lanes: bounded to ±1e9 first (`vmaxps` returns the bound
/// for NaN, as `f32::max` does), then rounded toward −∞ and converted exactly.
#[target_feature(enable = "avx512f")]
#[inline]
pub(in crate::integrate) fn floor_epi32(x: __m512) -> __m512i {
    let x = _mm512_min_ps(_mm512_max_ps(x, _mm512_set1_ps(-1e9)), _mm512_set1_ps(1e9));
    _mm512_cvttps_epi32(_mm512_roundscale_ps::<
        { _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC },
    >(x))
}

/// 4×4 transpose of 32-bit words within each 128-bit quarter: four vectors holding voxels
/// 0-3, 4-7, 8-11, 12-15 become the four words of the voxels in [`LANE_VOXEL`] order, and back
/// (it is its own inverse).
#[target_feature(enable = "avx512f")]
#[inline]
fn transpose([a, b, c, d]: [__m512i; 4]) -> [__m512i; 4] {
    let ab_lo = _mm512_unpacklo_epi32(a, b);
    let ab_hi = _mm512_unpackhi_epi32(a, b);
    let cd_lo = _mm512_unpacklo_epi32(c, d);
    let cd_hi = _mm512_unpackhi_epi32(c, d);
    [
        _mm512_unpacklo_epi64(ab_lo, cd_lo),
        _mm512_unpackhi_epi64(ab_lo, cd_lo),
        _mm512_unpacklo_epi64(ab_hi, cd_hi),
        _mm512_unpackhi_epi64(ab_hi, cd_hi),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    const PIXELS: [i32; 16] = [0, 19, 5, 18, 19, 1, 7, 12, 3, 19, 0, 11, 2, 17, 16, 9];

    #[test]
    fn gathers_read_every_selected_pixel_including_the_last() {
        if !std::is_x86_feature_detected!("avx512f") {
            eprintln!("AVX-512F not available: the gathers are not used here");
            return;
        }
        let mut depth: Vec<u16> = (0..20u16).map(|i| 1000 + 37 * i).collect();
        depth[18] = 40000;
        depth[19] = 65535;
        let colour: Vec<[u8; 3]> = (0..20u8).map(|i| [i, 200 - i, 255 - 3 * i]).collect();
        // Lanes 2 and 9 (a last pixel) left out.
        let lanes: __mmask16 = !(1 << 2 | 1 << 9);
        let mut out = [[0i32; 16]; 2];
        // SAFETY: AVX-512F was detected; every pixel is below 20; `out` is 2 × 16 i32.
        unsafe {
            let p = _mm512_loadu_si512(PIXELS.as_ptr() as *const __m512i);
            let d = gather_depth(&depth, lanes, p);
            let c = gather_colour(&colour, lanes, p);
            _mm512_storeu_si512(out[0].as_mut_ptr() as *mut __m512i, d);
            _mm512_storeu_si512(out[1].as_mut_ptr() as *mut __m512i, c);
        }
        let selected = |lane: usize, v: i32| if lanes >> lane & 1 == 1 { v } else { 0 };
        let expected_depth: Vec<i32> = (0..16)
            .map(|l| selected(l, depth[PIXELS[l] as usize] as i32))
            .collect();
        assert_eq!(out[0].to_vec(), expected_depth);
        let expected_rgb: Vec<i32> = (0..16)
            .map(|l| {
                let [r, g, b] = colour[PIXELS[l] as usize];
                selected(l, i32::from_le_bytes([r, g, b, 0]))
            })
            .collect();
        let rgb: Vec<i32> = out[1].iter().map(|v| v & 0xff_ffff).collect();
        assert_eq!(rgb, expected_rgb);
        assert_eq!(
            (expected_depth[4], expected_rgb[1]),
            (65535, 19 | 181 << 8 | 198 << 16)
        );
    }
}
