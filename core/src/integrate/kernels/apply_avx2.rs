//! The AVX2 TSDF and colour update of the accepted voxels of one x-row, 8 voxels at once, and
//! the depth and colour gathers it reads its samples with.
//!
//! Why: applying a row's accepted lanes one by one with the scalar
//! [`crate::integrate::update::VoxelUpdate`] apply (five divisions per voxel) took most of the kernel's
//! time. Here the row's 8 voxels (128 bytes) are loaded as four 32-byte vectors and transposed
//! to four vectors of 32-bit voxel words; each field is updated in 8 lanes with the scalar
//! path's IEEE operations in the same order (`divps`/`mulps`/`addps` round exactly as their
//! scalar forms; no FMA, no reciprocal approximation; the same `floor(x + 0.5)` with the same
//! ±1e9 bound as `floor_i32`; the same truncating `as i16`/`as u8` conversions), the untouched
//! lanes and fields are blended back and the row is transposed back and stored whole. The maps
//! are therefore bit-identical to the scalar kernel's.
//!
//! The transpose leaves lanes in the order voxel x = [`LANE_X`]; the caller samples in that
//! order too, so no lane is permuted here.

use super::LaneApply;
use crate::map::{Voxel, BLOCK_SIDE, TSDF_SCALE};
use core::arch::x86_64::*;

/// Voxel x of each lane after [`transpose`] (and of each lane the caller samples).
pub(in crate::integrate) const LANE_X: [i32; 8] = [0, 2, 4, 6, 1, 3, 5, 7];
/// Lane holding voxel x, for each x: the inverse of [`LANE_X`].
pub(in crate::integrate) const X_LANE: [i32; 8] = [0, 4, 1, 5, 2, 6, 3, 7];

// The word layout the apply relies on (little-endian x86_64): tsdf in bytes 4-5, weight,
// colour_weight, r, g in bytes 8-11, b in byte 12.
const _: () = {
    use core::mem::offset_of;
    assert!(offset_of!(Voxel, tsdf) == 4 && offset_of!(Voxel, label_confidence) == 6);
    assert!(offset_of!(Voxel, weight) == 8 && offset_of!(Voxel, colour_weight) == 9);
    assert!(offset_of!(Voxel, rgb) == 10 && core::mem::size_of::<Voxel>() == 16);
};

impl LaneApply<'_> {
    /// Updates the voxels of `row` whose lane is set in `accept` with the truncated normalised
    /// SDF `f` (already clamped to ≤ 1) and colour pixel `pixels`, lanes in [`LANE_X`] order;
    /// returns the row's TSDF sign bits afterwards (bit x: voxel x negative).
    ///
    /// # Safety
    /// The CPU must support AVX2 and every lane of `pixels` must index the colour image.
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(in crate::integrate) unsafe fn apply_row(
        &self,
        row: &mut [Voxel; BLOCK_SIDE],
        accept: __m256,
        f: __m256,
        pixels: __m256i,
    ) -> u8 {
        let byte = _mm256_set1_epi32(0xff);
        let one = _mm256_set1_ps(1.0);
        let half = _mm256_set1_ps(0.5);
        let scale = _mm256_set1_ps(TSDF_SCALE);
        let max_w = _mm256_set1_ps(self.max_w);
        let p = row.as_mut_ptr() as *mut __m256i;
        // SAFETY: `row` is 8 voxels of 16 bytes: four unaligned 32-byte loads.
        let loaded: [__m256i; 4] =
            core::array::from_fn(|q| unsafe { _mm256_loadu_si256(p.add(q)) });
        // Words: k0 supervoxel, k1 tsdf | label_confidence << 16, k2 weight | colour_weight << 8
        // | r << 16 | g << 24, k3 b | label << 8 | flags << 16 | output_label << 24.
        let [k0, k1, k2, k3] = transpose(loaded);

        // `sdf = (tsdf / TSDF_SCALE * w + f) / (w + 1)`, `tsdf = floor(sdf * TSDF_SCALE + 0.5)`.
        let tsdf_old = _mm256_cvtepi32_ps(_mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(k1)));
        let w_old = _mm256_cvtepi32_ps(_mm256_and_si256(k2, byte));
        let w_next = _mm256_add_ps(w_old, one);
        let sdf = _mm256_div_ps(
            _mm256_add_ps(_mm256_mul_ps(_mm256_div_ps(tsdf_old, scale), w_old), f),
            w_next,
        );
        let tsdf = floor_epi32(_mm256_add_ps(_mm256_mul_ps(sdf, scale), half));
        let low16 = _mm256_set1_epi32(0xffff);
        let k1_new = _mm256_or_si256(
            _mm256_andnot_si256(low16, k1),
            _mm256_and_si256(tsdf, low16),
        );
        // `min(w + 1, max_w) as u8`: in 0..=255 since max_w is a u8.
        let w_new = _mm256_cvttps_epi32(_mm256_min_ps(w_next, max_w));
        let mut k2_new = _mm256_or_si256(_mm256_andnot_si256(byte, k2), w_new);
        let mut k3_new = k3;

        let abs_f = _mm256_andnot_ps(_mm256_set1_ps(-0.0), f);
        let in_band = _mm256_cmp_ps::<_CMP_LE_OQ>(abs_f, _mm256_set1_ps(self.colour_band));
        let coloured = _mm256_castps_si256(_mm256_and_ps(accept, in_band));
        let any_coloured = _mm256_testz_si256(coloured, coloured) == 0;
        if let Some(colour) = self.colour.filter(|_| any_coloured) {
            // SAFETY: AVX2 as this function; the caller's pixels index the colour image.
            let s = unsafe { gather_colour(colour, pixels) };
            let wc = _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srli_epi32::<8>(k2), byte));
            let wc_next = _mm256_add_ps(wc, one);
            let (r_old, g_old) = (
                _mm256_and_si256(_mm256_srli_epi32::<16>(k2), byte),
                _mm256_srli_epi32::<24>(k2),
            );
            let r = average(r_old, _mm256_and_si256(s, byte), wc, wc_next);
            let g_sample = _mm256_and_si256(_mm256_srli_epi32::<8>(s), byte);
            let g = average(g_old, g_sample, wc, wc_next);
            let b = average(
                _mm256_and_si256(k3, byte),
                _mm256_and_si256(_mm256_srli_epi32::<16>(s), byte),
                wc,
                wc_next,
            );
            let wc_new = _mm256_cvttps_epi32(_mm256_min_ps(wc_next, max_w));
            let k2_col = _mm256_or_si256(
                _mm256_or_si256(w_new, _mm256_slli_epi32::<8>(wc_new)),
                _mm256_or_si256(_mm256_slli_epi32::<16>(r), _mm256_slli_epi32::<24>(g)),
            );
            k2_new = _mm256_blendv_epi8(k2_new, k2_col, coloured);
            let k3_col = _mm256_or_si256(_mm256_andnot_si256(byte, k3), b);
            k3_new = _mm256_blendv_epi8(k3, k3_col, coloured);
        }
        let accept = _mm256_castps_si256(accept);
        let k1 = _mm256_blendv_epi8(k1, k1_new, accept);
        let k2 = _mm256_blendv_epi8(k2, k2_new, accept);
        let stored = transpose([k0, k1, k2, k3_new]);
        let mut negative = 0u32;
        for (q, v) in stored.into_iter().enumerate() {
            // SAFETY: as the loads above.
            unsafe { _mm256_storeu_si256(p.add(q), v) };
            // Sign of each voxel's tsdf: the top bit of byte 5 of each 16-byte voxel.
            let m = _mm256_movemask_epi8(v) as u32;
            negative |= ((m >> 5) & 1 | (m >> 20) & 2) << (2 * q);
        }
        negative as u8
    }
}

/// `depth[pixel]` of each lane. A 4-byte gather at `2 · pixel` reads the sample and the next
/// one, so lanes at the image's last pixel (whose next sample would be out of bounds) are left
/// out of the gather and filled alone.
///
/// # Safety
/// The CPU must support AVX2 and every lane of `pixel` must be in `0..depth.len()`.
#[target_feature(enable = "avx2")]
#[inline]
pub(in crate::integrate) unsafe fn gather_depth(depth: &[u16], pixel: __m256i) -> __m256i {
    let Some(&last_depth) = depth.last() else {
        return _mm256_setzero_si256();
    };
    let at_last = _mm256_cmpeq_epi32(pixel, _mm256_set1_epi32(depth.len() as i32 - 1));
    let others = _mm256_xor_si256(at_last, _mm256_set1_epi32(-1));
    // SAFETY: the gathered lanes have pixel + 1 < depth.len(), so both samples they read are
    // inside `depth`.
    let pairs = unsafe {
        _mm256_mask_i32gather_epi32::<2>(
            _mm256_setzero_si256(),
            depth.as_ptr() as *const i32,
            pixel,
            others,
        )
    };
    let raw = _mm256_and_si256(pairs, _mm256_set1_epi32(0xffff));
    _mm256_blendv_epi8(raw, _mm256_set1_epi32(last_depth as i32), at_last)
}

/// `colour[pixel]` of each lane as `r | g << 8 | b << 16` (the top byte is not cleared). A
/// 4-byte gather at `3 · pixel` reads the pixel and one byte more, so lanes at the image's last
/// pixel are left out of the gather and filled alone.
///
/// # Safety
/// The CPU must support AVX2 and every lane of `pixel` must be in `0..colour.len()`.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn gather_colour(colour: &[[u8; 3]], pixel: __m256i) -> __m256i {
    let Some(&[r, g, b]) = colour.last() else {
        return _mm256_setzero_si256();
    };
    let at_last = _mm256_cmpeq_epi32(pixel, _mm256_set1_epi32(colour.len() as i32 - 1));
    let others = _mm256_xor_si256(at_last, _mm256_set1_epi32(-1));
    let offset = _mm256_add_epi32(_mm256_add_epi32(pixel, pixel), pixel);
    // SAFETY: the gathered lanes have pixel + 1 < colour.len(), so the 4 bytes they read at
    // 3 · pixel are inside `colour`.
    let rgbx = unsafe {
        _mm256_mask_i32gather_epi32::<1>(
            _mm256_setzero_si256(),
            colour.as_ptr() as *const i32,
            offset,
            others,
        )
    };
    let last = i32::from_le_bytes([r, g, b, 0]);
    _mm256_blendv_epi8(rgbx, _mm256_set1_epi32(last), at_last)
}

/// `floor_i32(avg + 0.5) as u8` of `avg = (stored * wc + sample) / wc_next`, the scalar colour
/// average, in 8 lanes.
#[target_feature(enable = "avx2")]
#[inline]
fn average(stored: __m256i, sample: __m256i, wc: __m256, wc_next: __m256) -> __m256i {
    let sum = _mm256_add_ps(
        _mm256_mul_ps(_mm256_cvtepi32_ps(stored), wc),
        _mm256_cvtepi32_ps(sample),
    );
    let avg = _mm256_div_ps(sum, wc_next);
    let rounded = floor_epi32(_mm256_add_ps(avg, _mm256_set1_ps(0.5)));
    _mm256_and_si256(rounded, _mm256_set1_epi32(0xff))
}

/// `crate::num::floor_i32` in 8 lanes: bounded to ±1e9 first (`maxps` returns the bound for
/// NaN, as `f32::max` does), then floored and converted exactly.
#[target_feature(enable = "avx2")]
#[inline]
fn floor_epi32(x: __m256) -> __m256i {
    let x = _mm256_min_ps(_mm256_max_ps(x, _mm256_set1_ps(-1e9)), _mm256_set1_ps(1e9));
    _mm256_cvttps_epi32(_mm256_floor_ps(x))
}

/// 4×4 transpose of 32-bit words within each 128-bit half: four vectors holding voxels
/// (0, 1), (2, 3), (4, 5), (6, 7) become the four words of the voxels in [`LANE_X`] order, and
/// back (it is its own inverse).
#[target_feature(enable = "avx2")]
#[inline]
fn transpose([a, b, c, d]: [__m256i; 4]) -> [__m256i; 4] {
    let ab_lo = _mm256_unpacklo_epi32(a, b);
    let ab_hi = _mm256_unpackhi_epi32(a, b);
    let cd_lo = _mm256_unpacklo_epi32(c, d);
    let cd_hi = _mm256_unpackhi_epi32(c, d);
    [
        _mm256_unpacklo_epi64(ab_lo, cd_lo),
        _mm256_unpackhi_epi64(ab_lo, cd_lo),
        _mm256_unpacklo_epi64(ab_hi, cd_hi),
        _mm256_unpackhi_epi64(ab_hi, cd_hi),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lanes(v: __m256i) -> [i32; 8] {
        let mut out = [0i32; 8];
        // SAFETY: `out` is 8 i32.
        unsafe { _mm256_storeu_si256(out.as_mut_ptr() as *mut __m256i, v) };
        out
    }

    const PIXELS: [i32; 8] = [0, 19, 5, 18, 19, 1, 7, 12];

    #[test]
    fn gathers_read_every_pixel_including_the_last() {
        if !std::is_x86_feature_detected!("avx2") {
            eprintln!("AVX2 not available: the gathers are not used here");
            return;
        }
        let mut depth: Vec<u16> = (0..20u16).map(|i| 1000 + 37 * i).collect();
        depth[18] = 40000;
        depth[19] = 65535;
        let colour: Vec<[u8; 3]> = (0..20u8).map(|i| [i, 200 - i, 255 - 3 * i]).collect();
        // SAFETY: AVX2 was detected; every pixel is below 20.
        let (d, c) = unsafe {
            let p = _mm256_loadu_si256(PIXELS.as_ptr() as *const __m256i);
            (gather_depth(&depth, p), gather_colour(&colour, p))
        };
        assert_eq!(lanes(d), PIXELS.map(|p| depth[p as usize] as i32));
        let rgb = PIXELS.map(|p| {
            let [r, g, b] = colour[p as usize];
            i32::from_le_bytes([r, g, b, 0])
        });
        assert_eq!(lanes(c).map(|v| v & 0xff_ffff), rgb);
        assert_eq!(rgb[1], 19 | 181 << 8 | 198 << 16);
    }
}
