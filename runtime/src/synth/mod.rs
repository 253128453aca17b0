//! Labelled RGB-D streams without real sequences (see `evaluation.md`): procedural rooms
//! rendered by ray casting, real labelled scans rendered by surfel splatting, a simulated 2D
//! segmenter with realistic, view-consistent errors, and a writer for the ScanNet
//! exported-frames layout.
//!
//! Stages, one per file: [`primitive`] (shapes, textures, ray casting), [`room`], `furniture`,
//! `clutter` and `palette` (seeded, domain-randomised layouts and appearance), [`sample`]
//! (ground-truth points), [`trajectory`] and [`paths`] (walk, pan, perimeter and lawnmower camera
//! paths), [`raycast`] (room renderer), [`normals`], [`splat`] and [`scan`] (scan renderer),
//! [`noise`] (structured-light sensor and camera response), [`segmenter`] (simulated 2D
//! predictions) and [`write`](mod@write) (the stream on disk). Everything is deterministic for a seed:
//! layout and paths use [`rng::Rng`], per-pixel effects a hash of (seed, frame, pixel).

mod clutter;
mod furniture;
pub mod noise;
pub mod normals;
mod palette;
pub mod paths;
pub mod primitive;
pub mod raycast;
pub mod recorded;
pub mod rng;
pub mod room;
pub mod sample;
pub mod scan;
pub mod segmenter;
pub mod splat;
pub mod stream;
pub mod trajectory;
pub mod write;

use std::path::PathBuf;
use svseg_core::Intrinsics;

/// Why a synthetic stream could not be made or written.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A file or folder could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// An image could not be encoded.
    #[error("{path}: cannot encode image: {message}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// What the encoder said.
        message: String,
    },
    /// The scan to render could not be read.
    #[error(transparent)]
    Points(#[from] crate::points::PointsError),
    /// A pose file that is not a list of 4x4 matrices.
    #[error("{path}: {message}")]
    Poses {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// No free floor space to walk through.
    #[error("{what}: no free floor space for a camera walk")]
    NoFreeSpace {
        /// The scene or scan.
        what: String,
    },
}

/// ScanNet's depth camera: 640 × 480, fx = fy = 577.87, principal point at the image centre.
pub fn scannet_depth_intrinsics() -> Intrinsics {
    Intrinsics {
        fx: 577.87,
        fy: 577.87,
        cx: 319.5,
        cy: 239.5,
        width: 640,
        height: 480,
    }
}

/// ScanNet's depth camera scaled to `width` × `height` (pixel centres at integers, so the
/// principal point maps as `(c + 0.5) · scale − 0.5`); 640 × 480 gives it unchanged.
pub fn scaled_depth_intrinsics(width: u32, height: u32) -> Intrinsics {
    let k = scannet_depth_intrinsics();
    let (sx, sy) = (
        width as f32 / k.width as f32,
        height as f32 / k.height as f32,
    );
    Intrinsics {
        fx: k.fx * sx,
        fy: k.fy * sy,
        cx: (k.cx + 0.5) * sx - 0.5,
        cy: (k.cy + 0.5) * sy - 0.5,
        width,
        height,
    }
}

/// One rendered frame, row-major buffers of `width * height` pixels.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RenderedFrame {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Clean depth along the optical axis, metres (0 = nothing rendered).
    pub range_m: Vec<f32>,
    /// Cosine of the angle between the viewing ray and the surface normal.
    pub cos_incidence: Vec<f32>,
    /// Sensor depth after noise and dropout, millimetres (0 = no measurement).
    pub depth_mm: Vec<u16>,
    /// Colour registered to depth.
    pub colour: Vec<[u8; 3]>,
    /// Ground-truth NYU40 id (0 = unannotated or nothing).
    pub label: Vec<u8>,
    /// Object instance (0 = none); the simulated segmenter errs per instance.
    pub instance: Vec<u16>,
}

impl RenderedFrame {
    /// Sizes every buffer for `intrinsics` and clears it.
    pub fn resize(&mut self, intrinsics: &Intrinsics) {
        let n = intrinsics.pixel_count();
        self.width = intrinsics.width;
        self.height = intrinsics.height;
        reset(&mut self.range_m, n);
        reset(&mut self.cos_incidence, n);
        reset(&mut self.depth_mm, n);
        reset(&mut self.colour, n);
        reset(&mut self.label, n);
        reset(&mut self.instance, n);
    }
}

fn reset<T: Clone + Default>(buffer: &mut Vec<T>, n: usize) {
    buffer.clear();
    buffer.resize(n, T::default());
}
