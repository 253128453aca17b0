//! The NEON TSDF and colour update of the accepted voxels of one half x-row, 4 voxels at once.
//!
//! It matches the scalar [`crate::integrate::update::VoxelUpdate`] apply bit for bit as the
//! x86 kernels do: the 4 voxels (64 bytes) are loaded with `ld4`, which de-interleaves them into
//! four vectors of 32-bit voxel words with the lanes in voxel order; each field is updated with
//! the scalar path's IEEE operations in the same order (`fdiv`/`fmul`/`fadd` round as their
//! scalar forms; no fused multiply-add, no reciprocal estimate; `fmaxnm`/`fminnm` bound to ±1e9
//! and map NaN to the bound as `f32::max`/`min` do, then `frintm` floors as `floor_i32`; the
//! same `as i16`/`as u8` results, on values in range); the untouched lanes and fields are selected back
//! under the accept mask before `st4` stores the voxels whole.

use super::LaneApply;
use crate::map::{Voxel, TSDF_SCALE};
use core::arch::aarch64::*;

/// Voxels of one NEON pass: half of an x-row.
pub(in crate::integrate) const LANES: usize = 4;

// The word layout the apply relies on (little-endian aarch64): tsdf in bytes 4-5, weight,
// colour_weight, r, g in bytes 8-11, b in byte 12.
const _: () = {
    use core::mem::offset_of;
    assert!(offset_of!(Voxel, tsdf) == 4 && offset_of!(Voxel, label_confidence) == 6);
    assert!(offset_of!(Voxel, weight) == 8 && offset_of!(Voxel, colour_weight) == 9);
    assert!(offset_of!(Voxel, rgb) == 10 && core::mem::size_of::<Voxel>() == 16);
};

impl LaneApply<'_> {
    /// Updates the voxels of `voxels` whose lane is set in `accept` (all ones or all zeros per
    /// lane) with the truncated normalised SDF `f` (already clamped to ≤ 1) and colour pixel
    /// `pixels`; returns the voxels' TSDF sign bits afterwards (bit x: voxel x negative).
    ///
    /// # Safety
    /// The CPU must support NEON and every accepted lane of `pixels` must index the colour
    /// image.
    #[target_feature(enable = "neon")]
    #[inline]
    pub(in crate::integrate) unsafe fn apply_half_row(
        &self,
        voxels: &mut [Voxel; LANES],
        accept: uint32x4_t,
        f: float32x4_t,
        pixels: &[usize; LANES],
    ) -> u8 {
        let byte = vdupq_n_u32(0xff);
        let one = vdupq_n_f32(1.0);
        let half = vdupq_n_f32(0.5);
        let scale = vdupq_n_f32(TSDF_SCALE);
        let max_w = vdupq_n_f32(self.max_w);
        let p = voxels.as_mut_ptr() as *mut u32;
        // SAFETY: `voxels` is 4 voxels of 16 bytes, 4-byte aligned.
        let words = unsafe { vld4q_u32(p) };
        // Words: k0 supervoxel, k1 tsdf | label_confidence << 16, k2 weight | colour_weight << 8
        // | r << 16 | g << 24, k3 b | label << 8 | flags << 16 | output_label << 24.
        let (k0, k1, k2, k3) = (words.0, words.1, words.2, words.3);

        // `sdf = (tsdf / TSDF_SCALE * w + f) / (w + 1)`, `tsdf = floor(sdf * TSDF_SCALE + 0.5)`.
        let tsdf_old = vcvtq_f32_s32(vshrq_n_s32::<16>(vshlq_n_s32::<16>(vreinterpretq_s32_u32(
            k1,
        ))));
        let w_old = vcvtq_f32_u32(vandq_u32(k2, byte));
        let w_next = vaddq_f32(w_old, one);
        let sdf = vdivq_f32(
            vaddq_f32(vmulq_f32(vdivq_f32(tsdf_old, scale), w_old), f),
            w_next,
        );
        let tsdf = floor_u32(vaddq_f32(vmulq_f32(sdf, scale), half));
        let k1_new = vbslq_u32(vdupq_n_u32(0xffff), tsdf, k1);
        // `min(w + 1, max_w) as u8`: in 0..=255 since max_w is a u8.
        let w_new = vcvtq_u32_f32(vminnmq_f32(w_next, max_w));
        let mut k2_new = vbslq_u32(byte, w_new, k2);
        let mut k3_new = k3;

        let in_band = vcleq_f32(vabsq_f32(f), vdupq_n_f32(self.colour_band));
        let coloured = vandq_u32(accept, in_band);
        if let Some(colour) = self.colour.filter(|_| vmaxvq_u32(coloured) != 0) {
            let mut rgb = [0u32; LANES];
            let coloured_bits = lane_bits(coloured);
            for (lane, (out, &pixel)) in rgb.iter_mut().zip(pixels).enumerate() {
                if coloured_bits >> lane & 1 != 0 {
                    let [r, g, b] = colour[pixel];
                    *out = u32::from_le_bytes([r, g, b, 0]);
                }
            }
            // SAFETY: `rgb` is 4 u32.
            let s = unsafe { vld1q_u32(rgb.as_ptr()) };
            let wc = vcvtq_f32_u32(vandq_u32(vshrq_n_u32::<8>(k2), byte));
            let wc_next = vaddq_f32(wc, one);
            let r = average(
                vandq_u32(vshrq_n_u32::<16>(k2), byte),
                vandq_u32(s, byte),
                wc,
                wc_next,
            );
            let g_sample = vandq_u32(vshrq_n_u32::<8>(s), byte);
            let g = average(vshrq_n_u32::<24>(k2), g_sample, wc, wc_next);
            let b_sample = vandq_u32(vshrq_n_u32::<16>(s), byte);
            let b = average(vandq_u32(k3, byte), b_sample, wc, wc_next);
            let wc_new = vcvtq_u32_f32(vminnmq_f32(wc_next, max_w));
            let k2_col = vorrq_u32(
                vorrq_u32(w_new, vshlq_n_u32::<8>(wc_new)),
                vorrq_u32(vshlq_n_u32::<16>(r), vshlq_n_u32::<24>(g)),
            );
            k2_new = vbslq_u32(coloured, k2_col, k2_new);
            k3_new = vbslq_u32(coloured, vbslq_u32(byte, b, k3), k3);
        }
        let k1 = vbslq_u32(accept, k1_new, k1);
        let k2 = vbslq_u32(accept, k2_new, k2);
        // SAFETY: as the load above.
        unsafe { vst4q_u32(p, uint32x4x4_t(k0, k1, k2, k3_new)) };
        // Sign of each voxel's tsdf: bit 15 of word 1.
        lane_bits(vtstq_u32(k1, vdupq_n_u32(0x8000))) as u8
    }
}

/// Bit `lane` set for each lane of `mask` that is all ones (lanes are all ones or all zeros).
#[target_feature(enable = "neon")]
#[inline]
pub(in crate::integrate) fn lane_bits(mask: uint32x4_t) -> u32 {
    const BIT: [u32; LANES] = [1, 2, 4, 8];
    // SAFETY: `BIT` is 4 u32.
    vaddvq_u32(vandq_u32(mask, unsafe { vld1q_u32(BIT.as_ptr()) }))
}

/// `floor_i32(avg + 0.5) as u8` of `avg = (stored * wc + sample) / wc_next`, the scalar colour
/// average, in 4 lanes.
#[target_feature(enable = "neon")]
#[inline]
fn average(
    stored: uint32x4_t,
    sample: uint32x4_t,
    wc: float32x4_t,
    wc_next: float32x4_t,
) -> uint32x4_t {
    let sum = vaddq_f32(vmulq_f32(vcvtq_f32_u32(stored), wc), vcvtq_f32_u32(sample));
    let avg = vdivq_f32(sum, wc_next);
    vandq_u32(
        floor_u32(vaddq_f32(avg, vdupq_n_f32(0.5))),
        vdupq_n_u32(0xff),
    )
}

/// `crate::num::floor_i32` in 4 lanes, as the bits of a `u32` vector: bounded to ±1e9 first
/// (`fmaxnm` returns the bound for NaN, as `f32::max` does), then floored and converted exactly.
#[target_feature(enable = "neon")]
#[inline]
pub(in crate::integrate) fn floor_u32(x: float32x4_t) -> uint32x4_t {
    vreinterpretq_u32_s32(floor_s32(x))
}

/// [`floor_u32`] as signed lanes.
#[target_feature(enable = "neon")]
#[inline]
pub(in crate::integrate) fn floor_s32(x: float32x4_t) -> int32x4_t {
    let x = vminnmq_f32(vmaxnmq_f32(x, vdupq_n_f32(-1e9)), vdupq_n_f32(1e9));
    vcvtq_s32_f32(vrndmq_f32(x))
}
