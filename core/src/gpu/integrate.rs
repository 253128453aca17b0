//! TSDF integration on the device: the voxel update of the blocks a frame touches
//! (`integrate.wgsl`). Allocation stays on the CPU ([`crate::integrate::Integrator`]); the
//! integration fields of every voxel (TSDF, weights, colour) live on the device, one slot per
//! arena block, and only the touched blocks' records come back for the CPU stages after it.

use super::{grid, GpuDevice};
use crate::camera::Frame;
use crate::config::IntegrationConfig;
use crate::error::{Error, Result};
use crate::integrate::{block_origin_C, voxel_steps_C};
use crate::map::{VoxelMap, ROWS_PER_BLOCK, VOXELS_PER_BLOCK};
use crate::mem::filled;
use alloc::vec::Vec;

/// Touched blocks per submission: bounds the record and read-back buffers (4.25 MiB each).
pub const CHUNK_BLOCKS: usize = 1024;
/// u32 words of one block's record: row masks, then state, then colour (`integrate.wgsl`).
const RECORD_WORDS: usize = ROWS_PER_BLOCK + 2 * VOXELS_PER_BLOCK;
/// u32 words of the uniform `Params`, and the positions of the two set per chunk.
const PARAM_WORDS: usize = 28;
const PARAM_BLOCKS: usize = 18;
const PARAM_GRID_X: usize = 19;

/// The device-resident integration fields of a map and the buffers of one frame.
pub struct GpuIntegration {
    gpu: GpuDevice,
    pipeline: wgpu::ComputePipeline,
    params: wgpu::Buffer,
    blocks: wgpu::Buffer,
    state: wgpu::Buffer,
    rgb: wgpu::Buffer,
    out: wgpu::Buffer,
    readback: wgpu::Buffer,
    images: Option<Images>,
    /// Host copy of one chunk's block records (origin xyz as f32 bits, slot).
    records: Vec<[u32; 4]>,
    /// Voxels updated per block of a chunk.
    updates: Vec<u32>,
}

/// The frame's depth and colour on the device, sized for `pixels` (grown with the image).
struct Images {
    pixels: usize,
    depth: wgpu::Buffer,
    colour: wgpu::Buffer,
    bind: wgpu::BindGroup,
}

impl GpuIntegration {
    /// Device buffers for a map of `capacity` blocks, all zero: the state of unobserved voxels,
    /// as the CPU arena's. `Err` when the adapter's limits cannot hold them.
    pub fn new(gpu: &GpuDevice, capacity: usize) -> Result<Self> {
        let voxel_words = (capacity * VOXELS_PER_BLOCK * 4) as u64;
        let record_bytes = (CHUNK_BLOCKS * RECORD_WORDS * 4) as u64;
        let integration = GpuIntegration {
            pipeline: gpu.pipeline(include_str!("integrate.wgsl"), "integrate"),
            params: gpu.uniform("integrate params", (PARAM_WORDS * 4) as u64),
            blocks: gpu.storage("touched blocks", (CHUNK_BLOCKS * 16) as u64)?,
            state: gpu.storage("voxel state", voxel_words)?,
            rgb: gpu.storage("voxel colour", voxel_words)?,
            out: gpu.storage("block records", record_bytes)?,
            readback: gpu.readback("block records read-back", record_bytes),
            images: None,
            records: filled(CHUNK_BLOCKS, [0; 4])?,
            updates: filled(CHUNK_BLOCKS, 0)?,
            gpu: gpu.clone(),
        };
        gpu.check("creating the integration pipeline and buffers")?;
        Ok(integration)
    }

    /// Updates every voxel of the blocks `touched` (arena indices, each once) from `frame`, on
    /// the device, and writes the new TSDF, weights and colour of the updated voxels back into
    /// `map` with their row masks. Returns the voxels updated: the count the CPU path gives.
    pub fn update_voxels(
        &mut self,
        map: &mut VoxelMap,
        touched: &[u32],
        frame: &Frame<'_>,
        config: &IntegrationConfig,
    ) -> Result<u64> {
        self.upload_images(frame)?;
        let voxel_size = map.voxel_size_m();
        let T_C_W = frame.T_W_C.inverse();
        let mut params = params(frame, config, voxel_steps_C(&T_C_W, voxel_size));
        let mut total = 0;
        for chunk in touched.chunks(CHUNK_BLOCKS) {
            let coords = map.block_coords();
            for (record, &index) in self.records.iter_mut().zip(chunk) {
                let coord = coords
                    .get(index as usize)
                    .ok_or(Error::Gpu("block index"))?;
                let o = block_origin_C(&T_C_W, *coord, voxel_size);
                *record = [o.x.to_bits(), o.y.to_bits(), o.z.to_bits(), index];
            }
            let n = chunk.len();
            let (gx, gy) = grid(n as u32);
            params[PARAM_BLOCKS] = n as u32;
            params[PARAM_GRID_X] = gx;
            let q = &self.gpu.queue;
            q.write_buffer(&self.params, 0, bytemuck::cast_slice(&params));
            q.write_buffer(&self.blocks, 0, bytemuck::cast_slice(&self.records[..n]));
            let images = self
                .images
                .as_ref()
                .ok_or(Error::Gpu("images not uploaded"))?;
            let record_bytes = (n * RECORD_WORDS * 4) as u64;
            let mut encoder = self.gpu.device.create_command_encoder(&Default::default());
            {
                let mut pass = encoder.begin_compute_pass(&Default::default());
                pass.set_pipeline(&self.pipeline);
                pass.set_bind_group(0, &images.bind, &[]);
                pass.dispatch_workgroups(gx, gy, 1);
            }
            encoder.copy_buffer_to_buffer(&self.out, 0, &self.readback, 0, record_bytes);
            q.submit([encoder.finish()]);
            let updates = &mut self.updates[..n];
            self.gpu.read_back(&self.readback, record_bytes, |bytes| {
                merge_records(map, chunk, bytes, updates)
            })??;
            total += updates.iter().map(|&u| u as u64).sum::<u64>();
        }
        Ok(total)
    }

    /// Writes the frame's depth and colour into the image buffers, (re)creating them and the
    /// bind group when the image is larger than any before.
    fn upload_images(&mut self, frame: &Frame<'_>) -> Result<()> {
        let pixels = frame.depth.len();
        if self.images.as_ref().is_none_or(|i| i.pixels < pixels) {
            let depth = self.gpu.storage("depth", (pixels * 2) as u64)?;
            let colour = self.gpu.storage("colour", (pixels * 3) as u64)?;
            let buffers = [
                &self.params,
                &depth,
                &colour,
                &self.blocks,
                &self.state,
                &self.rgb,
                &self.out,
            ];
            let bind = self.gpu.bind(&self.pipeline, &buffers);
            self.images = Some(Images {
                pixels,
                depth,
                colour,
                bind,
            });
        }
        let images = self
            .images
            .as_ref()
            .ok_or(Error::Gpu("images not uploaded"))?;
        write_padded(
            &self.gpu.queue,
            &images.depth,
            bytemuck::cast_slice(frame.depth),
        );
        if let Some(colour) = frame.colour {
            write_padded(
                &self.gpu.queue,
                &images.colour,
                bytemuck::cast_slice(colour),
            );
        }
        Ok(())
    }
}

/// Writes `bytes` at offset 0 of `buffer`: the 4-byte-aligned part directly, the last 1-3
/// bytes zero padded (copies must be multiples of 4 bytes).
fn write_padded(queue: &wgpu::Queue, buffer: &wgpu::Buffer, bytes: &[u8]) {
    let aligned = bytes.len() / 4 * 4;
    if aligned > 0 {
        queue.write_buffer(buffer, 0, &bytes[..aligned]);
    }
    if aligned < bytes.len() {
        let mut tail = [0u8; 4];
        tail[..bytes.len() - aligned].copy_from_slice(&bytes[aligned..]);
        queue.write_buffer(buffer, aligned as u64, &tail);
    }
}

/// The uniform `Params` of `integrate.wgsl` (the block count and grid width set per chunk).
fn params(
    frame: &Frame<'_>,
    config: &IntegrationConfig,
    e: [nalgebra::Vector3<f32>; 3],
) -> [u32; PARAM_WORDS] {
    let k = &frame.intrinsics;
    let f = |v: f32| v.to_bits();
    let mut p = [0u32; PARAM_WORDS];
    for (axis, e) in e.iter().enumerate() {
        p[4 * axis..4 * axis + 3].copy_from_slice(&[f(e.x), f(e.y), f(e.z)]);
    }
    p[12..16].copy_from_slice(&[f(k.fx), f(k.fy), f(k.cx), f(k.cy)]);
    p[16..18].copy_from_slice(&[k.width, k.height]);
    p[20..24].copy_from_slice(&[
        f(frame.depth_unit_m),
        f(config.min_depth_m),
        f(config.max_depth_m),
        f(1.0 / config.truncation_m),
    ]);
    p[24..27].copy_from_slice(&[
        f(config.max_weight as f32),
        f(config.colour_band),
        u32::from(frame.colour.is_some()),
    ]);
    p
}

/// Copies the updated voxels of each block record of `bytes` into `map`'s blocks `chunk` and
/// brings their row masks up to date; `updates` gets each block's count.
fn merge_records(
    map: &mut VoxelMap,
    chunk: &[u32],
    bytes: &[u8],
    updates: &mut [u32],
) -> Result<()> {
    let words: &[u32] = bytemuck::try_cast_slice(bytes)
        .map_err(|_| Error::Gpu("read-back buffer is not word aligned"))?;
    if words.len() < chunk.len() * RECORD_WORDS {
        return Err(Error::Gpu("read-back buffer is short"));
    }
    let (blocks, _) = map.parallel_blocks();
    crate::par::fill(updates, 8, &|j| {
        let record = &words[j * RECORD_WORDS..(j + 1) * RECORD_WORDS];
        let (rows, voxels) = record.split_at(ROWS_PER_BLOCK);
        let (state, rgb) = voxels.split_at(VOXELS_PER_BLOCK);
        // SAFETY: `chunk` holds each block index once (the integrator's de-duplication), so
        // this task is the only one claiming this block.
        let (block, masks) = unsafe { blocks.block_mut(chunk[j]) };
        let mut n = 0;
        for (row, &bits) in rows.iter().enumerate() {
            let (updated, negative) = (bits as u8, (bits >> 8) as u8);
            if updated == 0 {
                continue;
            }
            for x in (0..8).filter(|x| updated & (1 << x) != 0) {
                let i = row * 8 + x;
                let (s, c) = (state[i], rgb[i]);
                let v = &mut block.voxels[i];
                v.tsdf = s as u16 as i16;
                v.weight = (s >> 16) as u8;
                v.colour_weight = (s >> 24) as u8;
                v.rgb = [c as u8, (c >> 8) as u8, (c >> 16) as u8];
            }
            masks.note_row(row, updated, negative);
            n += updated.count_ones();
        }
        n
    });
    Ok(())
}
