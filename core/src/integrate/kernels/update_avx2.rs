//! The AVX2 per-voxel update of one block: one x-row (8 voxels) per pass, bit-identical to the
//! scalar `update_block`.

use super::apply_avx2::{gather_depth, LANE_X, X_LANE};
use super::LaneApply;
use crate::integrate::update::VoxelUpdate;
use crate::map::{Block, RowMasks, BLOCK_SIDE};
use nalgebra::Point3;

impl VoxelUpdate<'_, '_> {
    /// [`VoxelUpdate::sample`] for the 8 voxels of each x-row at once, lanes in the voxel order of
    /// [`LANE_X`]; the accepted lanes are then applied together by [`LaneApply::apply_row`], which
    /// gives the same bits as [`VoxelUpdate::apply`].
    #[target_feature(enable = "avx2")]
    pub(in crate::integrate) unsafe fn update_block_avx2(
        &self,
        block: &mut Block,
        masks: &mut RowMasks,
        origin_C: Point3<f32>,
    ) -> u32 {
        use core::arch::x86_64::*;
        let k = &self.frame.intrinsics;
        let cfg = self.config;
        // SAFETY: `LANE_X` is 8 i32.
        let xs =
            _mm256_cvtepi32_ps(unsafe { _mm256_loadu_si256(LANE_X.as_ptr() as *const __m256i) });
        // SAFETY: `X_LANE` is 8 i32.
        let x_lane = unsafe { _mm256_loadu_si256(X_LANE.as_ptr() as *const __m256i) };
        let apply = LaneApply::of(self);
        let (rows, _) = block.voxels.as_chunks_mut::<BLOCK_SIDE>();
        let [e0x, e0y, e0z] = [self.e[0].x, self.e[0].y, self.e[0].z].map(|v| _mm256_set1_ps(v));
        let (dx, dy, dz) = (
            _mm256_mul_ps(e0x, xs),
            _mm256_mul_ps(e0y, xs),
            _mm256_mul_ps(e0z, xs),
        );
        let zero = _mm256_setzero_ps();
        let one = _mm256_set1_ps(1.0);
        let half = _mm256_set1_ps(0.5);
        let (fx, fy) = (_mm256_set1_ps(k.fx), _mm256_set1_ps(k.fy));
        let (cx, cy) = (_mm256_set1_ps(k.cx), _mm256_set1_ps(k.cy));
        let (w, h) = (
            _mm256_set1_ps(k.width as f32),
            _mm256_set1_ps(k.height as f32),
        );
        let width_i = _mm256_set1_epi32(k.width as i32);
        let unit = _mm256_set1_ps(self.frame.depth_unit_m);
        let (d_min, d_max) = (
            _mm256_set1_ps(cfg.min_depth_m),
            _mm256_set1_ps(cfg.max_depth_m),
        );
        let inv_mu = _mm256_set1_ps(self.inv_mu);
        let minus_one = _mm256_set1_ps(-1.0);
        let mut n = 0;
        for z in 0..BLOCK_SIDE {
            let pz = origin_C + self.e[2] * z as f32;
            for y in 0..BLOCK_SIDE {
                let py = pz + self.e[1] * y as f32;
                let px_ = _mm256_add_ps(_mm256_set1_ps(py.x), dx);
                let py_ = _mm256_add_ps(_mm256_set1_ps(py.y), dy);
                let pz_ = _mm256_add_ps(_mm256_set1_ps(py.z), dz);
                let in_front = _mm256_cmp_ps::<_CMP_GT_OQ>(pz_, zero);
                let inv_z = _mm256_div_ps(one, pz_);
                let uf = _mm256_add_ps(
                    _mm256_add_ps(_mm256_mul_ps(_mm256_mul_ps(fx, px_), inv_z), cx),
                    half,
                );
                let vf = _mm256_add_ps(
                    _mm256_add_ps(_mm256_mul_ps(_mm256_mul_ps(fy, py_), inv_z), cy),
                    half,
                );
                let inside = _mm256_and_ps(
                    _mm256_and_ps(
                        _mm256_cmp_ps::<_CMP_GE_OQ>(uf, zero),
                        _mm256_cmp_ps::<_CMP_GE_OQ>(vf, zero),
                    ),
                    _mm256_and_ps(
                        _mm256_cmp_ps::<_CMP_LT_OQ>(uf, w),
                        _mm256_cmp_ps::<_CMP_LT_OQ>(vf, h),
                    ),
                );
                let mut mask = _mm256_and_ps(in_front, inside);
                if _mm256_movemask_ps(mask) == 0 {
                    continue;
                }
                // Rejected lanes read pixel 0, which is always in bounds.
                let u = _mm256_cvttps_epi32(_mm256_and_ps(uf, mask));
                let v = _mm256_cvttps_epi32(_mm256_and_ps(vf, mask));
                let pixel = _mm256_add_epi32(_mm256_mullo_epi32(v, width_i), u);
                // SAFETY: every lane is a pixel inside the image (`inside`, or pixel 0).
                let raw = unsafe { gather_depth(self.frame.depth, pixel) };
                let d = _mm256_mul_ps(_mm256_cvtepi32_ps(raw), unit);
                let has_depth = _mm256_castsi256_ps(_mm256_xor_si256(
                    _mm256_cmpeq_epi32(raw, _mm256_setzero_si256()),
                    _mm256_set1_epi32(-1),
                ));
                // The scalar tests `d < min || d > max` and `f < -1` reject; their negations
                // (unordered: NaN passes) keep the same lanes for any settings.
                let in_range = _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_NLT_UQ>(d, d_min),
                    _mm256_cmp_ps::<_CMP_NGT_UQ>(d, d_max),
                );
                let f = _mm256_mul_ps(_mm256_sub_ps(d, pz_), inv_mu);
                let near = _mm256_cmp_ps::<_CMP_NLT_UQ>(f, minus_one);
                mask = _mm256_and_ps(
                    mask,
                    _mm256_and_ps(has_depth, _mm256_and_ps(in_range, near)),
                );
                let bits = _mm256_movemask_ps(mask) as u32;
                if bits == 0 {
                    continue;
                }
                let row = z * BLOCK_SIDE + y;
                // SAFETY: AVX2 as this function; every lane is a pixel inside the image
                // (`inside`, or pixel 0), whose colour image (if any) has as many pixels
                // (`Frame::validate`).
                let negative =
                    unsafe { apply.apply_row(&mut rows[row], mask, _mm256_min_ps(f, one), pixel) };
                let updated = _mm256_movemask_ps(_mm256_permutevar8x32_ps(mask, x_lane)) as u8;
                masks.note_row(row, updated, negative);
                n += bits.count_ones();
            }
        }
        n
    }
}
