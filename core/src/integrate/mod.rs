//! Stage 1, `integrate_depth`: projective, voxel-centric TSDF fusion into the blocks a frame
//! touches (InfiniTAM's scheme: allocate along each valid pixel's ray within ±truncation, then
//! update every voxel of those blocks by projecting it into the depth image).

use crate::camera::{Frame, Pose};
use crate::config::IntegrationConfig;
use crate::error::Result;
use crate::kernel::Kernel;
use crate::map::{BlockCoord, BlockSlot, VoxelMap, BLOCK_SIDE};
use crate::mem::{bytes, filled, reserved};
use crate::par;
use alloc::vec;
use alloc::vec::Vec;
use nalgebra::{Point3, Vector3};

#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
mod kernels;
mod march;
mod update;

use march::RayMarch;
use update::VoxelUpdate;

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

/// Called by integration for every block it allocates, before any voxel update: eviction
/// reads an evicted block back there ([`crate::evict::Evictor::reload_block`]).
pub trait OnAllocate {
    /// Block `index` of `map` was just allocated. An error stops the frame's integration
    /// before any voxel is updated.
    fn allocated(&mut self, map: &mut VoxelMap, index: u32) -> Result<()>;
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
    kernel: Kernel,
    /// The voxel update on the GPU, when the engine moved it there.
    #[cfg(feature = "gpu")]
    gpu: Option<crate::gpu::integrate::GpuIntegration>,
}

/// Image rows per allocation band: the unit of parallel work, fixed so results never depend on
/// the thread count.
const ROWS_PER_BAND: usize = 16;

/// Longest ray segment, in half-block steps, that allocation marches (2·truncation / half block,
/// rounded up). Segments are short: 4 steps at the default settings.
const MAX_RAY_STEPS: usize = 64;

impl Integrator {
    /// State for a map with `capacity` blocks.
    pub fn new(capacity: usize) -> Result<Self> {
        Ok(Integrator {
            touched: reserved(capacity)?,
            stamp: filled(capacity, 0)?,
            frame_stamp: 0,
            updates: filled(capacity, 0)?,
            candidates: Vec::new(),
            band_counts: Vec::new(),
            kernel: Kernel::best(),
            #[cfg(feature = "gpu")]
            gpu: None,
        })
    }

    /// Bytes [`Integrator::new`] allocates (the per-frame candidate lists grow with the image
    /// at the first frames and are not counted).
    pub fn memory_bytes(capacity: usize) -> usize {
        3 * bytes::<u32>(capacity)
    }

    /// Selects the kernel (default [`Kernel::best`]); all give identical maps.
    pub fn set_kernel(&mut self, kernel: Kernel) {
        self.kernel = kernel;
    }

    /// Updates the voxels on the GPU from now on (allocation stays here); the map's voxels must
    /// be what `gpu` holds (both all zero when the map is new).
    #[cfg(feature = "gpu")]
    pub fn use_gpu(&mut self, gpu: crate::gpu::integrate::GpuIntegration) {
        self.gpu = Some(gpu);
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
        self.integrate_depth_with(map, frame, config, None)
    }

    /// [`Integrator::integrate_depth`] that calls `on_allocate` for each block it allocates.
    pub fn integrate_depth_with(
        &mut self,
        map: &mut VoxelMap,
        frame: &Frame<'_>,
        config: &IntegrationConfig,
        on_allocate: Option<&mut (dyn OnAllocate + Send)>,
    ) -> Result<IntegrationReport> {
        let mut report = self.allocate_touched(map, frame, config, on_allocate)?;
        #[cfg(feature = "gpu")]
        if let Some(gpu) = &mut self.gpu {
            report.voxel_updates = gpu.update_voxels(map, &self.touched, frame, config)?;
            return Ok(report);
        }
        report.voxel_updates = self.update_voxels(map, frame, config);
        Ok(report)
    }

    /// The first half of [`Integrator::integrate_depth`]: validates `frame`, allocates the
    /// blocks it reaches and lists them in [`Integrator::touched_blocks`], without updating a
    /// voxel (`voxel_updates` stays 0).
    fn allocate_touched(
        &mut self,
        map: &mut VoxelMap,
        frame: &Frame<'_>,
        config: &IntegrationConfig,
        on_allocate: Option<&mut (dyn OnAllocate + Send)>,
    ) -> Result<IntegrationReport> {
        frame.validate()?;
        let mut report = IntegrationReport::default();
        self.touched.clear();
        self.frame_stamp = self.frame_stamp.wrapping_add(1);
        if self.frame_stamp == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.frame_stamp = 1;
        }
        self.allocate_blocks(map, frame, config, &mut report, on_allocate)?;
        report.touched_blocks = self.touched.len() as u32;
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
        mut on_allocate: Option<&mut (dyn OnAllocate + Send)>,
    ) -> Result<()> {
        let k = &frame.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let mu = config.truncation_m;
        let half_block = 0.5 * map.block_size_m();
        let steps = (libm::ceilf(2.0 * mu / half_block) as usize + 1).clamp(2, MAX_RAY_STEPS);
        let band_capacity = ROWS_PER_BAND * w * steps;
        let bands = h.div_ceil(ROWS_PER_BAND);
        if self.candidates.len() < bands * band_capacity || self.band_counts.len() < bands {
            self.candidates = vec![[0; 3]; bands * band_capacity];
            self.band_counts = vec![(0, 0); bands];
        }
        let march = RayMarch {
            frame,
            config,
            inv_block: 1.0 / map.block_size_m(),
            steps,
            kernel: self.kernel,
        };
        let outputs = (
            par::Chunks::new(&mut self.candidates[..bands * band_capacity], band_capacity),
            &mut self.band_counts[..bands],
        );
        par::for_each_part(outputs, 1, &|band, (slice, count)| {
            let rows = band * ROWS_PER_BAND..((band + 1) * ROWS_PER_BAND).min(h);
            let (n, valid) = march.collect(rows, slice);
            let kept = march::drop_repeats(&mut slice[..n as usize]);
            *count = (kept as u32, valid);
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
                        if let Some(hook) = on_allocate.as_deref_mut() {
                            hook.allocated(map, i)?;
                        }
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
        Ok(())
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
        let params = VoxelUpdate {
            frame,
            config,
            e: voxel_steps_C(&T_C_W, voxel_size),
            inv_mu: 1.0 / config.truncation_m,
            kernel: self.kernel,
        };
        let (blocks, coords) = map.parallel_blocks();
        let touched = &self.touched;
        let origin_of = |i: usize| block_origin_C(&T_C_W, coords[touched[i] as usize], voxel_size);
        par::fill(&mut self.updates[..touched.len()], 8, &|i| {
            // SAFETY: `touched` holds each block index once (stamp de-duplication), so this
            // task is the only one claiming this block.
            let (block, masks) = unsafe { blocks.block_mut(touched[i]) };
            params.update_block(block, masks, origin_of(i))
        });
        self.updates[..touched.len()]
            .iter()
            .map(|&n| n as u64)
            .sum()
    }
}

/// Camera-frame displacement of one voxel step along world x, y and z.
pub(crate) fn voxel_steps_C(T_C_W: &Pose, voxel_size_m: f32) -> [Vector3<f32>; 3] {
    let R_C_W = T_C_W.rotation.to_rotation_matrix();
    [
        R_C_W * Vector3::x() * voxel_size_m,
        R_C_W * Vector3::y() * voxel_size_m,
        R_C_W * Vector3::z() * voxel_size_m,
    ]
}

/// Camera-frame position of voxel (0, 0, 0) of block `b`.
pub(crate) fn block_origin_C(T_C_W: &Pose, b: BlockCoord, voxel_size_m: f32) -> Point3<f32> {
    let s = BLOCK_SIDE as i32;
    let p_W = Point3::new(
        (b[0] * s) as f32 * voxel_size_m,
        (b[1] * s) as f32 * voxel_size_m,
        (b[2] * s) as f32 * voxel_size_m,
    );
    T_C_W * p_W
}
