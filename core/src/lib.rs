//! svseg-core: every algorithm of the svseg online 3D semantic segmentation engine.
//!
//! `no_std` + `alloc` by default-off `std`; the `rayon` feature runs the per-frame stages on a
//! rayon pool with bit-identical results for any thread count.
//!
//! Conventions used throughout (stated once here):
//! - Frames: `W` world, `C` camera (x right, y down, z forward, OpenCV). `T_W_C` maps camera
//!   coordinates to world coordinates: `p_W = T_W_C * p_C`.
//! - Units: metres unless a name says otherwise (`_mm`, `_vox`, `_px`).
//! - Voxel `i` (integer world index) samples the TSDF at `i * voxel_size_m`.
//! - Blocks are 8×8×8 voxels; block `b` holds voxel indices `8b .. 8b + 7` on each axis.
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![warn(missing_docs)]
// Frame names such as `T_W_C` and `p_C` carry the coordinate frame in capitals on purpose.
#![allow(non_snake_case)]

extern crate alloc;

pub mod camera;
pub mod config;
mod cpu;
pub mod crf;
pub mod engine;
pub mod error;
pub mod integrate;
pub mod labels;
pub mod map;
pub mod model;
mod num;
pub mod par;
pub mod segment;
pub mod supervoxel;
pub mod surface;

pub use camera::{Frame, Intrinsics, Pose};
pub use config::Config;
pub use error::{Error, Result};
pub use map::{Block, BlockCoord, Voxel, VoxelMap, BLOCK_SIDE, VOXELS_PER_BLOCK};
