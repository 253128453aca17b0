//! Stage 1, `integrate_depth`: projective, voxel-centric TSDF fusion into the blocks a frame
//! touches (InfiniTAM's scheme: allocate along each valid pixel's ray within ±truncation, then
//! update every voxel of those blocks by projecting it into the depth image).

use crate::camera::Frame;
use crate::config::IntegrationConfig;
use crate::error::Result;
use crate::map::{BlockCoord, BlockSlot, VoxelMap, BLOCK_SIDE, TSDF_SCALE};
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
    /// Requests for new blocks the full arena refused (capacity policy: refuse and count; one
    /// block can be requested by several rays, so this counts requests, not distinct blocks).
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
    candidates: Vec<BlockCoord>,
    band_counts: Vec<(u32, u32)>,
}

/// Image rows per allocation band: the unit of parallel work, fixed so results never depend on
/// the thread count.
const ROWS_PER_BAND: usize = 16;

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
            candidates: Vec::new(),
            band_counts: Vec::new(),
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
    /// block it crosses, allocating the missing ones. Row bands collect candidate blocks in
    /// parallel (consecutive pixels mostly hit the same blocks, so each step index remembers its
    /// last block and emits only changes); one sequential pass then merges the bands in order,
    /// so block indices never depend on the thread count.
    fn allocate_blocks(
        &mut self,
        map: &mut VoxelMap,
        frame: &Frame<'_>,
        config: &IntegrationConfig,
        report: &mut IntegrationReport,
    ) {
        let k = &frame.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let mu = config.truncation_m;
        let half_block = 0.5 * map.block_size_m();
        let steps = (libm::ceilf(2.0 * mu / half_block) as usize + 1).clamp(2, MAX_RAY_STEPS);
        let band_capacity = ROWS_PER_BAND * w * steps;
        let bands = h.div_ceil(ROWS_PER_BAND);
        if self.candidates.len() < bands * band_capacity {
            self.candidates = vec![[0; 3]; bands * band_capacity];
            self.band_counts = vec![(0, 0); bands];
        }
        let march = RayMarch {
            frame,
            config,
            inv_block: 1.0 / map.block_size_m(),
            steps,
        };
        let out = BandOutput {
            candidates: self.candidates.as_mut_ptr(),
            counts: self.band_counts.as_mut_ptr(),
        };
        par::for_each_index(bands, 1, &|band| {
            let rows = band * ROWS_PER_BAND..((band + 1) * ROWS_PER_BAND).min(h);
            // SAFETY: band `band` owns candidates[band * band_capacity ..][..band_capacity] and
            // counts[band]; every band index is visited by exactly one task.
            let slice = unsafe { out.band(band, band_capacity) };
            let counts = march.collect(rows, slice);
            unsafe { out.set_count(band, counts) };
        });
        let mut last = [i32::MIN; 3];
        for (band, &(n, valid)) in self.band_counts[..bands].iter().enumerate() {
            report.valid_pixels += valid;
            for &c in &self.candidates[band * band_capacity..][..n as usize] {
                if c == last {
                    continue;
                }
                last = c;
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

/// Frame-constant values of the allocation march.
struct RayMarch<'a, 'f> {
    frame: &'a Frame<'f>,
    config: &'a IntegrationConfig,
    inv_block: f32,
    steps: usize,
}

impl RayMarch<'_, '_> {
    /// Writes the blocks crossed by the rays of `rows` into `out` (only where the block differs
    /// from the same step's block of the previous pixel); returns (written, valid pixels).
    fn collect(&self, rows: core::ops::Range<usize>, out: &mut [BlockCoord]) -> (u32, u32) {
        let k = &self.frame.intrinsics;
        let w = k.width as usize;
        let (cfg, mu) = (self.config, self.config.truncation_m);
        let R = self.frame.T_W_C.rotation.to_rotation_matrix();
        let R = R.matrix();
        let t = self.frame.T_W_C.translation.vector * self.inv_block;
        let (col0, col1, col2) = (R.column(0), R.column(1), R.column(2));
        let (inv_fx, inv_fy) = (1.0 / k.fx, 1.0 / k.fy);
        let step_scale = 1.0 / (self.steps - 1) as f32;
        let mut last = [[i32::MIN; 3]; MAX_RAY_STEPS];
        let (mut n, mut valid) = (0usize, 0u32);
        for row in rows {
            let ry = (row as f32 - k.cy) * inv_fy;
            let base = col1 * ry + col2;
            let depths = &self.frame.depth[row * w..][..w];
            for (col, &raw) in depths.iter().enumerate() {
                let d = raw as f32 * self.frame.depth_unit_m;
                if raw == 0 || d < cfg.min_depth_m || d > cfg.max_depth_m {
                    continue;
                }
                valid += 1;
                let rx = (col as f32 - k.cx) * inv_fx;
                // Ray direction in block units per metre of camera depth.
                let ray = (base + col0 * rx) * self.inv_block;
                let near = (d - mu).max(0.0);
                let step = (d + mu - near) * step_scale;
                for (s, last_s) in last.iter_mut().enumerate().take(self.steps) {
                    let z = near + step * s as f32;
                    let c = [
                        floor_i32(t.x + ray.x * z),
                        floor_i32(t.y + ray.y * z),
                        floor_i32(t.z + ray.z * z),
                    ];
                    if c != *last_s {
                        *last_s = c;
                        out[n] = c;
                        n += 1;
                    }
                }
            }
        }
        (n as u32, valid)
    }
}

/// `floor` as an integer without libm (which is a software routine on every target).
#[inline]
fn floor_i32(x: f32) -> i32 {
    let i = x as i32;
    i - ((x < i as f32) as i32)
}

/// Per-band outputs of the parallel allocation march.
#[derive(Clone, Copy)]
struct BandOutput {
    candidates: *mut BlockCoord,
    counts: *mut (u32, u32),
}
// SAFETY: each band task touches only its own region and count slot.
unsafe impl Send for BandOutput {}
unsafe impl Sync for BandOutput {}
impl BandOutput {
    /// # Safety
    /// `band` in bounds, written by one task only.
    #[allow(clippy::mut_from_ref)]
    unsafe fn band(&self, band: usize, capacity: usize) -> &mut [BlockCoord] {
        unsafe { core::slice::from_raw_parts_mut(self.candidates.add(band * capacity), capacity) }
    }
    /// # Safety
    /// As [`Self::band`].
    unsafe fn set_count(&self, band: usize, counts: (u32, u32)) {
        unsafe { *self.counts.add(band) = counts }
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
        let (w, h) = (k.width as f32, k.height as f32);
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
                    // Nearest pixel, range-checked as floats so the integer conversion below
                    // is exact.
                    let uf = k.fx * p.x * inv_z + k.cx + 0.5;
                    let vf = k.fy * p.y * inv_z + k.cy + 0.5;
                    if !(uf >= 0.0 && vf >= 0.0 && uf < w && vf < h) {
                        continue;
                    }
                    // SAFETY: 0 <= uf < w and 0 <= vf < h, both far inside i32 and not NaN.
                    let (u, v): (usize, usize) =
                        unsafe { (uf.to_int_unchecked(), vf.to_int_unchecked()) };
                    let pixel = v * k.width as usize + u;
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
                    voxel.tsdf = floor_i32(sdf * TSDF_SCALE + 0.5) as i16;
                    voxel.weight = (w_old + 1.0).min(max_w) as u8;
                    n += 1;
                    if let Some(colour) = self.frame.colour {
                        if f.abs() <= cfg.colour_band {
                            let c = colour[pixel];
                            let wc = voxel.colour_weight as f32;
                            for (stored, &sample) in voxel.rgb.iter_mut().zip(&c) {
                                let avg = (*stored as f32 * wc + sample as f32) / (wc + 1.0);
                                *stored = floor_i32(avg + 0.5) as u8;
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
