//! The per-voxel projective TSDF and colour update of one block.

#[cfg(target_arch = "x86_64")]
use super::kernels::apply_avx2::{gather_depth, RowApply, LANE_X, X_LANE};
use crate::camera::Frame;
use crate::config::IntegrationConfig;
#[cfg(target_arch = "x86_64")]
use crate::kernel::{Kernel, Kind};
use crate::map::{Block, RowMasks, BLOCK_SIDE, TSDF_SCALE};
use crate::num::floor_i32;
use nalgebra::{Point3, Vector3};

/// Frame-constant values of the per-voxel update.
pub(super) struct VoxelUpdate<'a, 'f> {
    pub(super) frame: &'a Frame<'f>,
    pub(super) config: &'a IntegrationConfig,
    /// Camera-frame displacement of one voxel step along world x, y, z.
    pub(super) e: [Vector3<f32>; 3],
    pub(super) inv_mu: f32,
    #[cfg(target_arch = "x86_64")]
    pub(super) kernel: Kernel,
}

impl VoxelUpdate<'_, '_> {
    /// Updates the 512 voxels of one block whose voxel (0,0,0) sits at `origin_C` in the camera
    /// frame; returns how many were updated. All kernels give bit-identical results: the AVX2
    /// and AVX-512 ones evaluate the same operations in the same order, 8 voxels along x (16:
    /// two rows) at a time. The block's `masks` are kept current for every row written.
    #[inline]
    pub(super) fn update_block(
        &self,
        block: &mut Block,
        masks: &mut RowMasks,
        origin_C: Point3<f32>,
    ) -> u32 {
        #[cfg(target_arch = "x86_64")]
        match self.kernel.0 {
            // SAFETY: a `Kernel` exists only for instruction sets this CPU has.
            Kind::Avx512 => return unsafe { self.update_block_avx512(block, masks, origin_C) },
            // SAFETY: as above.
            Kind::Avx2 => return unsafe { self.update_block_avx2(block, masks, origin_C) },
            Kind::Scalar => {}
        }
        self.update_block_scalar(block, masks, origin_C)
    }

    fn update_block_scalar(
        &self,
        block: &mut Block,
        masks: &mut RowMasks,
        origin_C: Point3<f32>,
    ) -> u32 {
        let mut n = 0;
        let mut i = 0;
        for z in 0..BLOCK_SIDE {
            let pz = origin_C + self.e[2] * z as f32;
            for y in 0..BLOCK_SIDE {
                let py = pz + self.e[1] * y as f32;
                let (mut updated, mut negative) = (0u8, 0u8);
                for x in 0..BLOCK_SIDE {
                    let p = py + self.e[0] * x as f32;
                    if let Some((pixel, f)) = self.sample(&p) {
                        let tsdf = self.apply(&mut block.voxels[i], pixel, f);
                        updated |= 1 << x;
                        negative |= u8::from(tsdf < 0) << x;
                        n += 1;
                    }
                    i += 1;
                }
                if updated != 0 {
                    masks.note_row(y + BLOCK_SIDE * z, updated, negative);
                }
            }
        }
        n
    }

    /// The depth pixel a camera-frame voxel position projects to and its truncated,
    /// normalised signed distance, or `None` when the voxel gets no update.
    #[inline]
    fn sample(&self, p: &Point3<f32>) -> Option<(usize, f32)> {
        let k = &self.frame.intrinsics;
        let cfg = self.config;
        if p.z <= 0.0 {
            return None;
        }
        let inv_z = 1.0 / p.z;
        // Nearest pixel, range-checked as floats so the integer conversion is exact.
        let uf = k.fx * p.x * inv_z + k.cx + 0.5;
        let vf = k.fy * p.y * inv_z + k.cy + 0.5;
        if !(uf >= 0.0 && vf >= 0.0 && uf < k.width as f32 && vf < k.height as f32) {
            return None;
        }
        // SAFETY: 0 <= uf < width and 0 <= vf < height, both far inside i32 and not NaN.
        let (u, v): (usize, usize) = unsafe { (uf.to_int_unchecked(), vf.to_int_unchecked()) };
        let pixel = v * k.width as usize + u;
        let raw = self.frame.depth[pixel];
        let d = raw as f32 * self.frame.depth_unit_m;
        if raw == 0 || d < cfg.min_depth_m || d > cfg.max_depth_m {
            return None;
        }
        let f = (d - p.z) * self.inv_mu;
        if f < -1.0 {
            return None;
        }
        Some((pixel, f.min(1.0)))
    }

    /// InfiniTAM's running average with weight 1 per sample, capped; colour only near the
    /// surface (|f| within the colour band). Returns the new TSDF (for the row masks).
    #[inline]
    fn apply(&self, voxel: &mut crate::map::Voxel, pixel: usize, f: f32) -> i16 {
        let max_w = self.config.max_weight as f32;
        let w_old = voxel.weight as f32;
        let sdf = (voxel.sdf() * w_old + f) / (w_old + 1.0);
        voxel.tsdf = floor_i32(sdf * TSDF_SCALE + 0.5) as i16;
        voxel.weight = (w_old + 1.0).min(max_w) as u8;
        if let Some(colour) = self.frame.colour {
            if f.abs() <= self.config.colour_band {
                let c = colour[pixel];
                let wc = voxel.colour_weight as f32;
                for (stored, &sample) in voxel.rgb.iter_mut().zip(&c) {
                    let avg = (*stored as f32 * wc + sample as f32) / (wc + 1.0);
                    *stored = floor_i32(avg + 0.5) as u8;
                }
                voxel.colour_weight = (wc + 1.0).min(max_w) as u8;
            }
        }
        voxel.tsdf
    }

    /// [`Self::sample`] for the 8 voxels of each x-row at once, lanes in the voxel order of
    /// [`LANE_X`]; the accepted lanes are then applied together by [`RowApply::apply`], which
    /// gives the same bits as [`Self::apply`].
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn update_block_avx2(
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
        let apply = RowApply {
            colour: self.frame.colour,
            max_w: cfg.max_weight as f32,
            colour_band: cfg.colour_band,
        };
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
                let in_range = _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(d, d_min),
                    _mm256_cmp_ps::<_CMP_LE_OQ>(d, d_max),
                );
                let f = _mm256_mul_ps(_mm256_sub_ps(d, pz_), inv_mu);
                let near = _mm256_cmp_ps::<_CMP_GE_OQ>(f, minus_one);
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
                    unsafe { apply.apply(&mut rows[row], mask, _mm256_min_ps(f, one), pixel) };
                let updated = _mm256_movemask_ps(_mm256_permutevar8x32_ps(mask, x_lane)) as u8;
                masks.note_row(row, updated, negative);
                n += bits.count_ones();
            }
        }
        n
    }
}
