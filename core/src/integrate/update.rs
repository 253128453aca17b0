//! The per-voxel projective TSDF and colour update of one block.

use crate::camera::Frame;
use crate::config::IntegrationConfig;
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
    pub(super) kernel: Kernel,
}

impl VoxelUpdate<'_, '_> {
    /// Updates the 512 voxels of one block whose voxel (0,0,0) sits at `origin_C` in the camera
    /// frame; returns how many were updated. All kernels give bit-identical results: the AVX2,
    /// AVX-512 and NEON ones evaluate the same operations in the same order, 8 voxels along x
    /// (16: two rows; 4: half a row) at a time. The block's `masks` are kept current for every
    /// row written.
    #[inline]
    pub(super) fn update_block(
        &self,
        block: &mut Block,
        masks: &mut RowMasks,
        origin_C: Point3<f32>,
    ) -> u32 {
        match self.kernel.0 {
            // SAFETY: a `Kernel` exists only for instruction sets this CPU has.
            #[cfg(target_arch = "x86_64")]
            Kind::Avx512 => unsafe { self.update_block_avx512(block, masks, origin_C) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Kind::Avx2 => unsafe { self.update_block_avx2(block, masks, origin_C) },
            // SAFETY: as above.
            #[cfg(target_arch = "aarch64")]
            Kind::Neon => unsafe { self.update_block_neon(block, masks, origin_C) },
            Kind::Scalar => self.update_block_scalar(block, masks, origin_C),
        }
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
}
