//! Stage 1, `integrate_depth`: projective, voxel-centric TSDF fusion into the blocks a frame
//! touches (InfiniTAM's scheme: allocate along each valid pixel's ray within ±truncation, then
//! update every voxel of those blocks by projecting it into the depth image).

use crate::camera::Frame;
use crate::config::IntegrationConfig;
use crate::error::Result;
use crate::map::{BlockSlot, VoxelMap, BLOCK_SIDE, TSDF_SCALE};
use crate::par;
use alloc::vec;
use alloc::vec::Vec;
use nalgebra::{Point3, Vector3};

/// What one integration did; copied into the engine's frame report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IntegrationReport {
    /// Pixels with a depth inside the configured range.
    pub valid_pixels: u32,
    /// Blocks visited by this frame (existing and newly allocated).
    pub touched_blocks: u32,
    /// Blocks allocated by this frame.
    pub allocated_blocks: u32,
    /// Blocks this frame needed but the full arena refused (capacity policy: refuse and count).
    pub refused_blocks: u32,
    /// Voxels whose TSDF was updated.
    pub voxel_updates: u64,
}

/// Reusable state of the integration stage: the touched-block list and its de-duplication
/// stamps, sized once for the map's capacity so integration never allocates after construction.
pub struct Integrator {
    touched: Vec<u32>,
    stamp: Vec<u32>,
    frame_stamp: u32,
    updates: Vec<u32>,
}

/// Longest ray segment, in half-block steps, that allocation marches (2·truncation / half block,
/// rounded up). Segments are short: 4 steps at the default settings.
const MAX_RAY_STEPS: usize = 64;

impl Integrator {
    /// State for a map with `capacity` blocks.
    pub fn new(capacity: usize) -> Self {
        Integrator {
            touched: Vec::with_capacity(capacity),
            stamp: vec![0; capacity],
            frame_stamp: 0,
            updates: vec![0; capacity],
        }
    }

    /// Arena indices of the blocks the last frame touched, in first-visit order.
    pub fn touched_blocks(&self) -> &[u32] {
        &self.touched
    }

    /// Fuses `frame` into `map`. A frame with no valid depth integrates nothing and reports
    /// `valid_pixels == 0`; an invalid frame returns an error and leaves the map unchanged.
    pub fn integrate_depth(
        &mut self,
        map: &mut VoxelMap,
        frame: &Frame<'_>,
        config: &IntegrationConfig,
    ) -> Result<IntegrationReport> {
        frame.validate()?;
        let mut report = IntegrationReport::default();
        self.touched.clear();
        self.frame_stamp = self.frame_stamp.wrapping_add(1);
        if self.frame_stamp == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.frame_stamp = 1;
        }
        self.allocate_blocks(map, frame, config, &mut report);
        report.touched_blocks = self.touched.len() as u32;
        report.voxel_updates = self.update_voxels(map, frame, config);
        Ok(report)
    }

    /// Marches each valid pixel's ray over [d − μ, d + μ] in half-block steps and records every
    /// block it crosses (allocating the missing ones). Consecutive pixels mostly hit the same
    /// blocks, so each step index remembers its last block and skips the hash when unchanged.
    fn allocate_blocks(
        &mut self,
        map: &mut VoxelMap,
        frame: &Frame<'_>,
        config: &IntegrationConfig,
        report: &mut IntegrationReport,
    ) {
        let k = &frame.intrinsics;
        let mu = config.truncation_m;
        let inv_block = 1.0 / map.block_size_m();
        let half_block = 0.5 * map.block_size_m();
        let steps = (libm::ceilf(2.0 * mu / half_block) as usize + 1).clamp(2, MAX_RAY_STEPS);
        let R = frame.T_W_C.rotation.to_rotation_matrix();
        let t = frame.T_W_C.translation.vector;
        let mut last = [[i32::MIN; 3]; MAX_RAY_STEPS];
        let w = k.width as usize;
        for (row, depths) in frame.depth.chunks_exact(w).enumerate() {
            let v = row as f32;
            for (col, &raw) in depths.iter().enumerate() {
                let d = raw as f32 * frame.depth_unit_m;
                if raw == 0 || d < config.min_depth_m || d > config.max_depth_m {
                    continue;
                }
                report.valid_pixels += 1;
                let ray_C = k.ray_C(col as f32, v);
                let ray_W = R * ray_C;
                let near = (d - mu).max(0.0);
                let far = d + mu;
                let step = (far - near) / (steps - 1) as f32;
                for (s, last_s) in last.iter_mut().enumerate().take(steps) {
                    let z = near + step * s as f32;
                    let p = t + ray_W * z;
                    let c = [
                        libm::floorf(p.x * inv_block) as i32,
                        libm::floorf(p.y * inv_block) as i32,
                        libm::floorf(p.z * inv_block) as i32,
                    ];
                    if c == *last_s {
                        continue;
                    }
                    *last_s = c;
                    let index = match map.find_or_allocate(c) {
                        BlockSlot::Existing(i) => i,
                        BlockSlot::Allocated(i) => {
                            report.allocated_blocks += 1;
                            i
                        }
                        BlockSlot::Refused => {
                            report.refused_blocks += 1;
                            continue;
                        }
                    };
                    let mark = &mut self.stamp[index as usize];
                    if *mark != self.frame_stamp {
                        *mark = self.frame_stamp;
                        self.touched.push(index);
                    }
                }
            }
        }
    }

    /// Updates every voxel of the touched blocks in parallel (one block per task, disjoint
    /// writes) and returns how many voxels changed.
    fn update_voxels(
        &mut self,
        map: &mut VoxelMap,
        frame: &Frame<'_>,
        config: &IntegrationConfig,
    ) -> u64 {
        let voxel_size = map.voxel_size_m();
        let T_C_W = frame.T_W_C.inverse();
        let R_C_W = T_C_W.rotation.to_rotation_matrix();
        let params = VoxelUpdate {
            frame,
            config,
            e: [
                R_C_W * Vector3::x() * voxel_size,
                R_C_W * Vector3::y() * voxel_size,
                R_C_W * Vector3::z() * voxel_size,
            ],
            inv_mu: 1.0 / config.truncation_m,
        };
        let blocks = map.blocks_ptr();
        let coords: &[[i32; 3]] = map.block_coords();
        let origins_C = |b: [i32; 3]| {
            let s = BLOCK_SIDE as i32;
            let p_W = Point3::new(
                (b[0] * s) as f32 * voxel_size,
                (b[1] * s) as f32 * voxel_size,
                (b[2] * s) as f32 * voxel_size,
            );
            T_C_W * p_W
        };
        let touched = &self.touched;
        let updates = UpdateCounts(self.updates.as_mut_ptr());
        let origin_of = |i: usize| origins_C(coords[touched[i] as usize]);
        par::for_each_index(touched.len(), 8, &|i| {
            let index = touched[i];
            // SAFETY: `touched` holds each block index once (stamp de-duplication), so this
            // task is the only one writing this block and this count slot.
            let block = unsafe { blocks.block_mut(index) };
            let n = params.update_block(block, origin_of(i));
            unsafe { updates.set(i, n) };
        });
        self.updates[..touched.len()]
            .iter()
            .map(|&n| n as u64)
            .sum()
    }
}

/// Per-slot update counts written by the parallel block tasks.
#[derive(Clone, Copy)]
struct UpdateCounts(*mut u32);
// SAFETY: each task writes only its own index.
unsafe impl Send for UpdateCounts {}
unsafe impl Sync for UpdateCounts {}
impl UpdateCounts {
    /// # Safety
    /// `i` must be in bounds and written by one task only.
    unsafe fn set(&self, i: usize, n: u32) {
        unsafe { *self.0.add(i) = n }
    }
}

/// Frame-constant values of the per-voxel update.
struct VoxelUpdate<'a, 'f> {
    frame: &'a Frame<'f>,
    config: &'a IntegrationConfig,
    /// Camera-frame displacement of one voxel step along world x, y, z.
    e: [Vector3<f32>; 3],
    inv_mu: f32,
}

impl VoxelUpdate<'_, '_> {
    /// Updates the 512 voxels of one block whose voxel (0,0,0) sits at `origin_C` in the camera
    /// frame; returns how many were updated.
    #[inline]
    fn update_block(&self, block: &mut crate::map::Block, origin_C: Point3<f32>) -> u32 {
        let k = &self.frame.intrinsics;
        let (w, h) = (k.width as i32, k.height as i32);
        let cfg = self.config;
        let max_w = cfg.max_weight as f32;
        let mut n = 0;
        let mut i = 0;
        for z in 0..BLOCK_SIDE {
            let pz = origin_C + self.e[2] * z as f32;
            for y in 0..BLOCK_SIDE {
                let py = pz + self.e[1] * y as f32;
                for x in 0..BLOCK_SIDE {
                    let p = py + self.e[0] * x as f32;
                    let voxel = &mut block.voxels[i];
                    i += 1;
                    if p.z <= 0.0 {
                        continue;
                    }
                    let inv_z = 1.0 / p.z;
                    let u = (k.fx * p.x * inv_z + k.cx + 0.5) as i32;
                    let v = (k.fy * p.y * inv_z + k.cy + 0.5) as i32;
                    // `as i32` truncates toward zero, so reject -0.x explicitly via the float.
                    if u < 0 || v < 0 || u >= w || v >= h || k.fx * p.x * inv_z + k.cx < -0.5 {
                        continue;
                    }
                    let pixel = v as usize * w as usize + u as usize;
                    let raw = self.frame.depth[pixel];
                    let d = raw as f32 * self.frame.depth_unit_m;
                    if raw == 0 || d < cfg.min_depth_m || d > cfg.max_depth_m {
                        continue;
                    }
                    let eta = d - p.z;
                    let f = eta * self.inv_mu;
                    if f < -1.0 {
                        continue;
                    }
                    let f = f.min(1.0);
                    let w_old = voxel.weight as f32;
                    let sdf = (voxel.sdf() * w_old + f) / (w_old + 1.0);
                    voxel.tsdf = libm::roundf(sdf * TSDF_SCALE) as i16;
                    voxel.weight = (w_old + 1.0).min(max_w) as u8;
                    n += 1;
                    if let Some(colour) = self.frame.colour {
                        if f.abs() <= cfg.colour_band {
                            let c = colour[pixel];
                            let wc = voxel.colour_weight as f32;
                            for (rgb, &new) in voxel.rgb.iter_mut().zip(&c) {
                                let avg = (*rgb as f32 * wc + new as f32) / (wc + 1.0);
                                *rgb = libm::roundf(avg) as u8;
                            }
                            voxel.colour_weight = (wc + 1.0).min(max_w) as u8;
                        }
                    }
                }
            }
        }
        n
    }
}
