//! The SIMD twins of the voxel update (`apply_*`, `update_*`) and of the allocation march
//! (`march_*`): AVX2 and AVX-512 on x86_64, NEON on aarch64, bit-identical to the scalar code
//! in `update.rs` and `march.rs`.

use super::update::VoxelUpdate;

#[cfg(target_arch = "x86_64")]
pub(super) mod apply_avx2;
#[cfg(target_arch = "x86_64")]
pub(super) mod apply_avx512;
#[cfg(target_arch = "aarch64")]
pub(super) mod apply_neon;
#[cfg(target_arch = "x86_64")]
pub(super) mod march_avx2;
#[cfg(target_arch = "x86_64")]
pub(super) mod march_avx512;
#[cfg(target_arch = "aarch64")]
pub(super) mod march_neon;
#[cfg(target_arch = "x86_64")]
pub(super) mod update_avx2;
#[cfg(target_arch = "x86_64")]
pub(super) mod update_avx512;
#[cfg(target_arch = "aarch64")]
pub(super) mod update_neon;

/// Frame-constant inputs of the SIMD applies (`apply_row`, `apply_row_pair`, `apply_half_row`).
pub(in crate::integrate) struct LaneApply<'f> {
    /// The frame's colour image, if it has one.
    pub(in crate::integrate) colour: Option<&'f [[u8; 3]]>,
    /// `IntegrationConfig::max_weight` as `f32` (caps the depth and colour weights).
    pub(in crate::integrate) max_w: f32,
    /// `IntegrationConfig::colour_band`: colour is averaged only where |f| is within it.
    pub(in crate::integrate) colour_band: f32,
}

impl<'f> LaneApply<'f> {
    /// The apply constants of one frame's update.
    pub(in crate::integrate) fn of(update: &VoxelUpdate<'_, 'f>) -> Self {
        LaneApply {
            colour: update.frame.colour,
            max_w: update.config.max_weight as f32,
            colour_band: update.config.colour_band,
        }
    }
}
