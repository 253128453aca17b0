//! The x86_64 SIMD twins of the voxel update (`apply_*`, `update_*`) and of the allocation
//! march (`march_*`), bit-identical to the scalar code in `update.rs` and `march.rs`.

pub(super) mod apply_avx2;
pub(super) mod apply_avx512;
pub(super) mod march_avx2;
pub(super) mod march_avx512;
pub(super) mod update_avx2;
pub(super) mod update_avx512;
