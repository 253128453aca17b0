//! Surfaces of the fused TSDF: trilinear sampling, raycast to depth and normal images, and
//! marching-cubes meshes for export.

pub mod interpolate;
pub mod marching_cubes;
pub mod mc_tables;
pub mod ray_range;
pub mod raycast;
#[cfg(test)]
mod scene_tests;
#[cfg(test)]
mod test_scenes;

pub use marching_cubes::{marching_cubes, Mesh};
pub use mc_tables::EDGE_TABLE;
pub use raycast::{raycast, RaycastImage};
