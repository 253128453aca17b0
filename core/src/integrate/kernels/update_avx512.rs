//! The AVX-512 per-voxel update of one block: two x-rows (16 voxels) per pass.
//!
//! Why: the AVX2 kernel samples and applies one 8-voxel row per pass; with 16 lanes a block
//! takes 32 passes. It gives the same bits as the scalar [`VoxelUpdate::update_block`] path:
//! each lane's camera-frame position is built with the scalar expressions
//! (`(pz + e1 · y) + e0 · x`, per component), projected, range-checked and converted with the
//! same IEEE operations and comparisons as the AVX2 kernel, and the accepted lanes are applied
//! by [`LaneApply::apply_row_pair`], which matches the scalar apply.

use super::apply_avx512::{gather_depth, LANE_VOXEL};
use super::LaneApply;
use crate::integrate::update::VoxelUpdate;
use crate::map::{Block, RowMasks, BLOCK_SIDE};
use core::arch::x86_64::*;
use nalgebra::Point3;

impl VoxelUpdate<'_, '_> {
    /// The AVX-512 form of `update_block`: samples the rows (y, y + 1) of each z together,
    /// lanes in [`LANE_VOXEL`] order, and keeps `masks` current for both rows.
    ///
    /// # Safety
    /// The CPU must support AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(in crate::integrate) unsafe fn update_block_avx512(
        &self,
        block: &mut Block,
        masks: &mut RowMasks,
        origin_C: Point3<f32>,
    ) -> u32 {
        let k = &self.frame.intrinsics;
        let cfg = self.config;
        // SAFETY: `LANE_VOXEL` is 16 i32.
        let lane_voxel = unsafe { _mm512_loadu_si512(LANE_VOXEL.as_ptr() as *const __m512i) };
        let xs = _mm512_cvtepi32_ps(_mm512_and_si512(lane_voxel, _mm512_set1_epi32(7)));
        let row_of_lane = _mm512_cvtepi32_ps(_mm512_srli_epi32::<3>(lane_voxel));
        let apply = LaneApply::of(self);
        let (pairs, _) = block.voxels.as_chunks_mut::<{ 2 * BLOCK_SIDE }>();
        let [e0x, e0y, e0z] = [self.e[0].x, self.e[0].y, self.e[0].z].map(|v| _mm512_set1_ps(v));
        let [e1x, e1y, e1z] = [self.e[1].x, self.e[1].y, self.e[1].z].map(|v| _mm512_set1_ps(v));
        let (dx, dy, dz) = (
            _mm512_mul_ps(e0x, xs),
            _mm512_mul_ps(e0y, xs),
            _mm512_mul_ps(e0z, xs),
        );
        let zero = _mm512_setzero_ps();
        let one = _mm512_set1_ps(1.0);
        let half = _mm512_set1_ps(0.5);
        let (fx, fy) = (_mm512_set1_ps(k.fx), _mm512_set1_ps(k.fy));
        let (cx, cy) = (_mm512_set1_ps(k.cx), _mm512_set1_ps(k.cy));
        let (w, h) = (
            _mm512_set1_ps(k.width as f32),
            _mm512_set1_ps(k.height as f32),
        );
        let width_i = _mm512_set1_epi32(k.width as i32);
        let unit = _mm512_set1_ps(self.frame.depth_unit_m);
        let (d_min, d_max) = (
            _mm512_set1_ps(cfg.min_depth_m),
            _mm512_set1_ps(cfg.max_depth_m),
        );
        let inv_mu = _mm512_set1_ps(self.inv_mu);
        let minus_one = _mm512_set1_ps(-1.0);
        let mut n = 0;
        for z in 0..BLOCK_SIDE {
            let pz = origin_C + self.e[2] * z as f32;
            for y in (0..BLOCK_SIDE).step_by(2) {
                // y or y + 1 per lane, exact; then `py = pz + e1 · y` and `p = py + e0 · x`.
                let ys = _mm512_add_ps(_mm512_set1_ps(y as f32), row_of_lane);
                let py_x = _mm512_add_ps(_mm512_set1_ps(pz.x), _mm512_mul_ps(e1x, ys));
                let py_y = _mm512_add_ps(_mm512_set1_ps(pz.y), _mm512_mul_ps(e1y, ys));
                let py_z = _mm512_add_ps(_mm512_set1_ps(pz.z), _mm512_mul_ps(e1z, ys));
                let px_ = _mm512_add_ps(py_x, dx);
                let py_ = _mm512_add_ps(py_y, dy);
                let pz_ = _mm512_add_ps(py_z, dz);
                let in_front = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(pz_, zero);
                let inv_z = _mm512_div_ps(one, pz_);
                let uf = _mm512_add_ps(
                    _mm512_add_ps(_mm512_mul_ps(_mm512_mul_ps(fx, px_), inv_z), cx),
                    half,
                );
                let vf = _mm512_add_ps(
                    _mm512_add_ps(_mm512_mul_ps(_mm512_mul_ps(fy, py_), inv_z), cy),
                    half,
                );
                let inside = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(uf, zero)
                    & _mm512_cmp_ps_mask::<_CMP_GE_OQ>(vf, zero)
                    & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(uf, w)
                    & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(vf, h);
                let mut mask = in_front & inside;
                if mask == 0 {
                    continue;
                }
                // Rejected lanes get pixel 0 and are left out of the gathers.
                let u = _mm512_maskz_cvttps_epi32(mask, uf);
                let v = _mm512_maskz_cvttps_epi32(mask, vf);
                let pixel = _mm512_add_epi32(_mm512_mullo_epi32(v, width_i), u);
                // SAFETY: every lane in `mask` is a pixel inside the image (`inside`).
                let raw = unsafe { gather_depth(self.frame.depth, mask, pixel) };
                let d = _mm512_mul_ps(_mm512_cvtepi32_ps(raw), unit);
                let has_depth = _mm512_test_epi32_mask(raw, raw);
                // The negations of the scalar rejections (unordered: NaN passes), as AVX2's.
                let in_range = _mm512_cmp_ps_mask::<_CMP_NLT_UQ>(d, d_min)
                    & _mm512_cmp_ps_mask::<_CMP_NGT_UQ>(d, d_max);
                let f = _mm512_mul_ps(_mm512_sub_ps(d, pz_), inv_mu);
                let near = _mm512_cmp_ps_mask::<_CMP_NLT_UQ>(f, minus_one);
                mask &= has_depth & in_range & near;
                if mask == 0 {
                    continue;
                }
                let row = z * BLOCK_SIDE + y;
                // SAFETY: AVX-512F as this function; the accepted lanes index the image, whose
                // colour image (if any) has as many pixels (`Frame::validate`).
                let negative = unsafe {
                    apply.apply_row_pair(&mut pairs[row / 2], mask, _mm512_min_ps(f, one), pixel)
                };
                let (updated, negative) = (lanes_to_voxels(mask), lanes_to_voxels(negative));
                masks.note_row(row, updated as u8, negative as u8);
                masks.note_row(row + 1, (updated >> 8) as u8, (negative >> 8) as u8);
                n += mask.count_ones();
            }
        }
        n
    }
}

/// Reorders a lane mask to voxel order (bit `8 · row + x`). Lane `4 a + b` holds voxel
/// `4 b + a` ([`LANE_VOXEL`]), so this is a 4×4 bit-matrix transpose (its own inverse), done
/// with two delta swaps.
#[inline]
fn lanes_to_voxels(lanes: __mmask16) -> u16 {
    let x = lanes as u32;
    let t = (x ^ (x >> 3)) & 0x0a0a;
    let x = x ^ t ^ (t << 3);
    let t = (x ^ (x >> 6)) & 0x00cc;
    (x ^ t ^ (t << 6)) as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_masks_reorder_to_voxel_order() {
        for lanes in 0..=u16::MAX {
            let mut expected = 0u16;
            for (lane, &voxel) in LANE_VOXEL.iter().enumerate() {
                expected |= ((lanes >> lane) & 1) << voxel;
            }
            assert_eq!(lanes_to_voxels(lanes), expected, "lanes {lanes:#06x}");
        }
        assert_eq!(lanes_to_voxels(0b10), 1 << 4);
    }
}
