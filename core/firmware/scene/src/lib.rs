//! The firmware example's workload, shared by the Cortex-M4 firmware
//! (`core/firmware/mps2-an386`) and the host (`tests/host.rs`, `examples/host.rs`), so both
//! integrate the same frames with the same configuration and print the same summary line;
//! CI has the host test compare the two (`.ci/run`).
//!
//! The scene is a floor plane with a box on it, seen by an 80×60 depth camera pitched down
//! that slides sideways over [`FRAMES`] frames; depth, colour and 2D labels (with a sprinkle of
//! wrong labels) are computed analytically per pixel. Every value comes from IEEE f32
//! arithmetic and `libm`, which round alike on both targets.
#![no_std]
// Frame names such as `T_W_C` carry the coordinate frame in capitals on purpose.
#![allow(non_snake_case)]

extern crate alloc;

use alloc::vec;
use alloc::vec::Vec;
use core::fmt;
use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use svseg_core::{
    Clock, Config, Engine, Frame, Intrinsics, LabelImage, MemoryBudget, Mode, Pose, Result,
};

/// Frames integrated.
pub const FRAMES: u32 = 5;

/// NYU40 ids of the scene's classes: the floor, the box, and the class of the wrong labels.
const FLOOR: u8 = 2;
const BOX: u8 = 3;
const WRONG: u8 = 5;

/// The floor plane `y = FLOOR_Y_M` (world axes as the first camera's, y down).
const FLOOR_Y_M: f32 = 0.5;
/// The box, an axis-aligned cuboid standing on the floor: its lower and upper corners.
const BOX_MIN_M: [f32; 3] = [-0.12, 0.26, 0.9];
const BOX_MAX_M: [f32; 3] = [0.12, FLOOR_Y_M, 1.14];

/// The microcontroller configuration: 2 cm voxels, room for 160 blocks (1.25 MiB of voxels),
/// depth to 1.2 m, four classes, and the `psf` mode, which runs label fusion, supervoxels,
/// their Bayes fusion and the CRF without a network. Every capacity is sized to the scene
/// (1.4-2.3 times what it uses).
pub fn config() -> Config {
    let mut c = Config::with_voxel_size(0.02);
    c.segment.mode = Mode::Psf;
    c.map.max_blocks = 160;
    c.integration.max_depth_m = 1.2;
    c.labels.class_ids = vec![1, FLOOR, BOX, WRONG];
    c.labels.keyframes.every_n_frames = 2;
    c.labels.sf_max_voxels = 8192;
    c.supervoxel.supervoxel_size_m = 0.12;
    c.supervoxel.max_surface_voxels = 8192;
    c.supervoxel.max_changed_voxels = 4096;
    c.supervoxel.max_working_voxels = 2048;
    c.supervoxel.max_supervoxels = 256;
    c.segment.max_predicted = 256;
    c.segment.batch = 64;
    c
}

/// The depth camera: 80×60 pixels, about 60° across.
pub fn intrinsics() -> Intrinsics {
    Intrinsics {
        fx: 70.0,
        fy: 70.0,
        cx: 39.5,
        cy: 29.5,
        width: 80,
        height: 60,
    }
}

/// Camera-to-world pose of frame `i`: pitched down 30°, sliding 2 cm a frame along x and
/// turning 2° a frame about the vertical. The quaternion is built from `libm`'s sines, not
/// nalgebra's (which are std's on the host), so both targets see the same bits.
pub fn pose(i: u32) -> Pose {
    let step = i as f32 - (FRAMES / 2) as f32;
    let (pitch_rad, yaw_rad) = (-30f32.to_radians(), (2.0 * step).to_radians());
    let (sp, cp) = (libm::sinf(0.5 * pitch_rad), libm::cosf(0.5 * pitch_rad));
    let (sy, cy) = (libm::sinf(0.5 * yaw_rad), libm::cosf(0.5 * yaw_rad));
    // q_yaw (about y) · q_pitch (about x).
    let q = Quaternion::new(cy * cp, cy * sp, sy * cp, -sy * sp);
    Pose::from_parts(
        Translation3::new(0.02 * step, 0.0, 0.0),
        UnitQuaternion::new_unchecked(q),
    )
}

/// One frame's images, reused from frame to frame.
pub struct Images {
    /// Depth, millimetres (0 = no reading).
    pub depth_mm: Vec<u16>,
    /// RGB colour.
    pub colour: Vec<[u8; 3]>,
    /// 2D label per pixel (NYU40 id, 0 = none).
    pub labels: Vec<u8>,
    /// The 2D segmenter's confidence per pixel.
    pub confidence: Vec<u8>,
}

impl Images {
    /// Buffers for [`intrinsics`]' pixel count.
    pub fn new() -> Self {
        let n = intrinsics().pixel_count();
        Images {
            depth_mm: vec![0; n],
            colour: vec![[0; 3]; n],
            labels: vec![0; n],
            confidence: vec![0; n],
        }
    }

    /// Renders frame `i`: per pixel, the nearer of the floor and the box along its ray.
    pub fn render(&mut self, i: u32) {
        let (k, T_W_C) = (intrinsics(), pose(i));
        let o_W = T_W_C.translation.vector;
        for v in 0..k.height {
            for u in 0..k.width {
                let p = (v * k.width + u) as usize;
                let d_W = T_W_C.rotation * k.ray_C(u as f32, v as f32);
                let o = [o_W.x, o_W.y, o_W.z];
                let d = [d_W.x, d_W.y, d_W.z];
                // The ray's z in the camera is 1, so its parameter at a hit is the depth.
                let floor = (d[1] > 0.0).then(|| (FLOOR_Y_M - o[1]) / d[1]);
                let hit = match (floor, box_hit(o, d)) {
                    (Some(f), Some(b)) if b <= f => Some((b, BOX)),
                    (Some(f), _) => Some((f, FLOOR)),
                    (None, b) => b.map(|b| (b, BOX)),
                };
                let noise = pixel_hash(u, v, i);
                // Readings beyond u16 millimetres are dropped, as a sensor's would be.
                let (t, class) = hit.filter(|&(t, _)| t < 65.0).unwrap_or((0.0, 0));
                self.depth_mm[p] = (t * 1000.0 + 0.5) as u16;
                self.colour[p] = colour(class, [o[0] + t * d[0], o[2] + t * d[2]]);
                // About one label in 16 is wrong, and every one is a little unsure.
                self.labels[p] = match (class, noise % 16) {
                    (0, _) => 0,
                    (_, 0) => WRONG,
                    (c, _) => c,
                };
                self.confidence[p] = 160 + (noise >> 8) as u8 % 80;
            }
        }
    }
}

impl Default for Images {
    fn default() -> Self {
        Images::new()
    }
}

/// Ray parameter of the first hit of `o + t·d` with the box (slab test), if any in front.
fn box_hit(o: [f32; 3], d: [f32; 3]) -> Option<f32> {
    let (mut near, mut far) = (0.0f32, f32::INFINITY);
    for a in 0..3 {
        if d[a].abs() < 1e-9 {
            if o[a] < BOX_MIN_M[a] || o[a] > BOX_MAX_M[a] {
                return None;
            }
            continue;
        }
        let (t0, t1) = ((BOX_MIN_M[a] - o[a]) / d[a], (BOX_MAX_M[a] - o[a]) / d[a]);
        near = near.max(t0.min(t1));
        far = far.min(t0.max(t1));
    }
    (near <= far && near > 0.0).then_some(near)
}

/// Colour of a surface point at world (x, z): a 10 cm checkerboard on the floor, a flat red
/// box.
fn colour(class: u8, xz_m: [f32; 2]) -> [u8; 3] {
    match class {
        FLOOR => {
            let cell = libm::floorf(xz_m[0] * 10.0) + libm::floorf(xz_m[1] * 10.0);
            match libm::fmodf(cell, 2.0) == 0.0 {
                true => [150, 140, 120],
                false => [90, 85, 80],
            }
        }
        BOX => [180, 40, 30],
        _ => [0; 3],
    }
}

/// A fixed pseudo-random value per pixel and frame (a 32-bit integer mix).
fn pixel_hash(u: u32, v: u32, i: u32) -> u32 {
    let mut h =
        u.wrapping_mul(0x9E37_79B1) ^ v.wrapping_mul(0x85EB_CA77) ^ i.wrapping_mul(0xC2B2_AE3D);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^ (h >> 12)
}

/// What the engine holds after the frames: the line both targets print and CI compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Summary {
    /// Blocks allocated.
    pub blocks: u32,
    /// Blocks refused because the map was full (0 when the capacity fits the scene).
    pub refused_blocks: u32,
    /// Tracked surface voxels.
    pub surface_voxels: u32,
    /// Live supervoxels.
    pub supervoxels: u32,
    /// Observed voxels whose committed label is the floor's or the box's.
    pub labelled_voxels: u32,
    /// `VoxelMap::content_hash`: FNV-1a over every block's coordinates and every voxel's
    /// fields (TSDF, weights, colour, fused and committed labels, supervoxel) in arena order.
    pub checksum: u64,
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "map blocks={} refused={} surface_voxels={} supervoxels={} labelled_voxels={} checksum={:#018x}",
            self.blocks,
            self.refused_blocks,
            self.surface_voxels,
            self.supervoxels,
            self.labelled_voxels,
            self.checksum
        )
    }
}

/// A [`MemoryBudget`] as one line of `field=bytes` pairs, as both targets print it (sizes of
/// pointer-sized fields differ between 32- and 64-bit targets).
pub struct BudgetLine(pub MemoryBudget);

impl fmt::Display for BudgetLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let b = &self.0;
        write!(
            f,
            "budget total={} map={} integration={} labels={} supervoxel={} segment={}",
            b.total_bytes(),
            b.map_bytes,
            b.integration_bytes,
            b.labels_bytes,
            b.supervoxel_bytes,
            b.segment_bytes
        )
    }
}

/// Renders frame `i` into `images` and runs the engine on it with its 2D labels; returns the
/// blocks integration refused.
pub fn process_frame<C: Clock>(engine: &mut Engine<C>, images: &mut Images, i: u32) -> Result<u32> {
    images.render(i);
    let frame = Frame {
        depth: &images.depth_mm,
        depth_unit_m: 0.001,
        colour: Some(&images.colour),
        T_W_C: pose(i),
        intrinsics: intrinsics(),
    };
    let labels = LabelImage {
        ids: &images.labels,
        confidence: Some(&images.confidence),
    };
    let report = engine.process(&frame, Some(&labels))?;
    Ok(report.integration.refused_blocks)
}

/// Integrates the [`FRAMES`] frames into `engine` (built from [`config`]) and summarises the
/// map.
pub fn run<C: Clock>(engine: &mut Engine<C>, images: &mut Images) -> Result<Summary> {
    let mut refused_blocks = 0;
    for i in 0..FRAMES {
        refused_blocks += process_frame(engine, images, i)?;
    }
    Ok(summarise(engine, refused_blocks))
}

/// The [`Summary`] of `engine`'s map.
pub fn summarise<C: Clock>(engine: &Engine<C>, refused_blocks: u32) -> Summary {
    let map = engine.map();
    let labelled_voxels = map
        .blocks()
        .iter()
        .flat_map(|b| b.voxels.iter())
        .filter(|v| v.is_observed() && matches!(v.output_label, FLOOR | BOX))
        .count() as u32;
    let supervoxels = engine.supervoxels();
    Summary {
        blocks: map.block_count() as u32,
        refused_blocks,
        surface_voxels: supervoxels.map_or(0, |s| s.surface().len() as u32),
        supervoxels: supervoxels.map_or(0, |s| s.arena().live_count() as u32),
        labelled_voxels,
        checksum: map.content_hash(),
    }
}
