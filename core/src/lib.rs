#![doc = include_str!("../README.md")]
#![cfg_attr(not(any(test, feature = "std")), no_std)]
#![warn(missing_docs)]
// Every unsafe operation sits in its own block with a `// SAFETY:` note saying why it holds.
#![deny(unsafe_op_in_unsafe_fn, clippy::undocumented_unsafe_blocks)]
// Frame names such as `T_W_C` and `p_C` carry the coordinate frame in capitals on purpose.
#![allow(non_snake_case)]

extern crate alloc;

// One frame's flow (`Engine::process`), every stage on the `map`: `integrate` (TSDF fusion) →
// `labels` (label fusion) → `supervoxel` (surface tracking, clustering) → `segment` (select,
// features, predict, crf, commit); `extract` reads the map out (raycast, marching cubes).
pub mod engine;
pub mod evict;
pub mod extract;
pub mod integrate;
pub mod labels;
pub mod map;
pub mod segment;
pub mod supervoxel;
pub mod track;

// The inputs, settings and the network.
mod budget;
pub mod camera;
pub mod config;
pub mod error;
#[cfg(feature = "gpu")]
pub mod gpu;
mod kernel;
pub mod model;

// Internals: CPU detection, parallel disjoint writes, fallible allocation, number helpers.
mod cpu;
mod mem;
mod num;
mod par;

pub use budget::MemoryBudget;
pub use camera::{Frame, Intrinsics, Pose};
pub use config::{Compute, Config};
#[cfg(feature = "std")]
pub use engine::StdClock;
pub use engine::{Clock, ComputeStatus, Engine, FrameReport, LabelledMap};
pub use error::{Error, Result};
pub use kernel::Kernel;
pub use labels::LabelImage;
pub use map::{Block, BlockCoord, Voxel, VoxelMap, BLOCK_SIDE, VOXELS_PER_BLOCK};
pub use model::{Model, ModelWeights};
pub use segment::Mode;
