//! The plain C configuration and its mapping onto `svseg_core::Config`.

use crate::status::{guard, status, SvsegStatus};
use svseg_core::{Config, Mode};

/// The segmentation mode (`SvsegConfig::mode`). The SVConv modes need weights.
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(non_camel_case_types)]
pub enum SvsegMode {
    /// The paper's system: supervoxels, Supervoxel-CNN, CRF (needs weights).
    SVSEG_MODE_SVCONV = 0,
    /// Ablation: SVConv on VCCS supervoxels (needs weights).
    SVSEG_MODE_SVCONV_NO_BP = 1,
    /// Ablation: SVConv on geometric features only (needs weights).
    SVSEG_MODE_SVCONV_NO_2D = 2,
    /// Ablation: SVConv on the label distribution only (needs weights).
    SVSEG_MODE_SVCONV_NO_3D = 3,
    /// Ablation: SVConv without the CRF (needs weights).
    SVSEG_MODE_SVCONV_NO_CRF = 4,
    /// PointConv-Uniform baseline (needs weights).
    SVSEG_MODE_POINTCONV_UNIFORM = 5,
    /// Per-voxel max-pooling of the 2D labels (no network).
    SVSEG_MODE_MAXPOOL = 6,
    /// SemanticFusion per-voxel Bayes fusion (no network).
    SVSEG_MODE_SF = 7,
    /// Supervoxel Bayes fusion with CRF (no network).
    SVSEG_MODE_PSF = 8,
}

/// The core modes in `SvsegMode` order.
const MODES: [Mode; 9] = [
    Mode::SvConv,
    Mode::SvConvNoBp,
    Mode::SvConvNo2d,
    Mode::SvConvNo3d,
    Mode::SvConvNoCrf,
    Mode::PointConvUniform,
    Mode::MaxPool,
    Mode::Sf,
    Mode::Psf,
];

/// Engine configuration. Fill it with `svseg_config_default`, then change fields; the engine
/// checks every field at create (`SVSEG_ERR_CONFIG` outside its range). Units are in the names.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct SvsegConfig {
    /// One of `SvsegMode` (an int so that any value is checked, not undefined). Default
    /// `SVSEG_MODE_SVCONV`, which needs weights.
    pub mode: i32,
    /// Voxel edge, metres, 0.001..=0.5. Default 0.01 (the paper's).
    pub voxel_size_m: f32,
    /// TSDF truncation, metres, at least one voxel; 0 means 4 voxels. Default 0 (4 voxels, as
    /// Open3D and InfiniTAM at small voxels).
    pub truncation_m: f32,
    /// Depth readings nearer than this are ignored, metres. Default 0.2.
    pub min_depth_m: f32,
    /// Depth readings farther than this are ignored, metres. Default 3.0.
    pub max_depth_m: f32,
    /// Cap of the per-voxel depth weight, 1..=255. Default 100 (InfiniTAM): keeps the map
    /// responsive.
    pub max_weight: u32,
    /// Capacity of the block arena, 8³ voxels and 8 KiB a block, 1..=2^28. Default 65536. A
    /// full arena refuses new blocks and counts them (`refused_blocks`).
    pub max_blocks: u32,
    /// Capacity of the tracked surface voxel set (supervoxel modes). Default: the core's.
    pub max_surface_voxels: u32,
    /// Capacity of the supervoxel arena (supervoxel modes). Default: the core's.
    pub max_supervoxels: u32,
    /// Target supervoxel size, metres (1..=256 voxels). Default: the core's (0.25).
    pub supervoxel_size_m: f32,
    /// A frame's 2D labels are fused at most every this many frames (keyframes), >= 1.
    /// Default 10.
    pub keyframe_every: u32,
    /// ... and only after the camera moved this far since the last keyframe, metres. Default:
    /// the core's.
    pub keyframe_min_translation_m: f32,
    /// ... or turned this far, radians. Default: the core's.
    pub keyframe_min_rotation_rad: f32,
    /// Capacity of the Bayes side arena, voxels (modes `sf`, `psf` and posterior-input
    /// models). Default: the core's.
    pub sf_max_voxels: u32,
    /// Supervoxels predicted per frame at most. Default 4096.
    pub max_predicted: u32,
    /// Supervoxels per network batch. Default 256.
    pub batch: u32,
    /// Predictions per supervoxel in the temporal vote, 1..=the core's maximum. Default 1 (the
    /// paper's).
    pub temporal_window: u32,
    /// Unlabelled observed voxels take the nearest committed label within this many voxels,
    /// 0..=8. Default 2.
    pub fill_radius_vox: u32,
    /// Largest fixed storage the engine may allocate, bytes; create fails above it with
    /// `SVSEG_ERR_MEMORY_BUDGET` before allocating. Default 8 GiB.
    pub memory_limit_bytes: u64,
    /// Worker threads of the handle's pool, 0..=256, 0 = one per core. Default 0. Results do
    /// not depend on it. Ignored without the `std` feature (single-threaded).
    pub threads: u32,
    /// Quantum of `svseg_engine_process_f32`'s depth, metres (it quantises metres to u16 in
    /// these units; depth at or beyond 65535 units is no measurement). Default 0.0002 (0.2
    /// mm, up to 13.1 m).
    pub depth_f32_unit_m: f32,
    /// A monotonic clock in microseconds for the report's stage times, called from the
    /// handle's threads; NULL: the system clock with `std`, else stage times are 0.
    pub clock_us: Option<unsafe extern "C" fn() -> u64>,
    /// Nonzero: frame-to-model camera tracking. Each frame's pose is estimated against the map
    /// and `SvsegFrame::T_W_C` only anchors the first frame with a surface (later ones must
    /// still be rigid); `svseg_engine_pose` gives the estimate. A frame that cannot be tracked
    /// is not integrated and keeps the last pose (`SvsegFrameReport::track_lost`). Default 0.
    pub track: u32,
    /// With `track`, the weight of a photometric term against the fused colour (0: depth
    /// alone; about 0.033 weighs it as Open3D's hybrid odometry), finite and >= 0. Default 0.
    pub photometric_weight: f32,
    /// Nonzero: when the block arena passes 85 % of `max_blocks`, blocks farther than
    /// `keep_radius_m` from the camera are written to an in-memory store and read back when the
    /// camera returns; the exported surface covers every block. Default 0.
    pub evict: u32,
    /// With `evict`, blocks within this distance of the camera stay, metres; 0: the core's
    /// default (5 m, or just above the least allowed: depth range + truncation + a block
    /// diagonal). Default 0.
    pub keep_radius_m: f32,
}

/// Default of `SvsegConfig::depth_f32_unit_m`.
const DEPTH_F32_UNIT_M: f32 = 0.0002;
/// Largest `SvsegConfig::threads`, as the command line's `--threads`.
pub(crate) const MAX_THREADS: u32 = 256;

impl SvsegConfig {
    /// The C view of a core configuration (truncation 0 when it is 4 voxels).
    pub(crate) fn from_core(c: &Config) -> Self {
        let four_voxels = 4.0 * c.map.voxel_size_m;
        let mode = MODES
            .iter()
            .position(|&m| m == c.segment.mode)
            .map_or(0, |i| i as i32);
        SvsegConfig {
            mode,
            voxel_size_m: c.map.voxel_size_m,
            truncation_m: match c.integration.truncation_m == four_voxels {
                true => 0.0,
                false => c.integration.truncation_m,
            },
            min_depth_m: c.integration.min_depth_m,
            max_depth_m: c.integration.max_depth_m,
            max_weight: u32::from(c.integration.max_weight),
            max_blocks: c.map.max_blocks,
            max_surface_voxels: c.supervoxel.max_surface_voxels,
            max_supervoxels: c.supervoxel.max_supervoxels,
            supervoxel_size_m: c.supervoxel.supervoxel_size_m,
            keyframe_every: c.labels.keyframes.every_n_frames,
            keyframe_min_translation_m: c.labels.keyframes.min_translation_m,
            keyframe_min_rotation_rad: c.labels.keyframes.min_rotation_rad,
            sf_max_voxels: c.labels.sf_max_voxels,
            max_predicted: c.segment.max_predicted,
            batch: c.segment.batch,
            temporal_window: u32::from(c.segment.temporal_window),
            fill_radius_vox: u32::from(c.segment.fill_radius_vox),
            memory_limit_bytes: c.memory_limit_bytes,
            threads: 0,
            depth_f32_unit_m: DEPTH_F32_UNIT_M,
            clock_us: None,
            track: u32::from(c.tracking.is_some()),
            photometric_weight: c.tracking.as_ref().map_or(0.0, |t| t.photometric_weight),
            evict: u32::from(c.eviction.is_some()),
            keep_radius_m: match &c.eviction {
                Some(e) if e.keep_radius_m != c.default_eviction().keep_radius_m => e.keep_radius_m,
                _ => 0.0,
            },
        }
    }

    /// The core configuration, checked (`Config::validate`), and the ABI's own fields.
    pub(crate) fn to_core(self) -> Result<Config, SvsegStatus> {
        let bad = SvsegStatus::SVSEG_ERR_CONFIG;
        let mode = usize::try_from(self.mode)
            .ok()
            .and_then(|i| MODES.get(i))
            .ok_or(bad)?;
        let narrow = |v: u32| u8::try_from(v).map_err(|_| bad);
        let mut c = Config::with_voxel_size(self.voxel_size_m);
        if self.truncation_m != 0.0 {
            c.integration.truncation_m = self.truncation_m;
        }
        c.integration.min_depth_m = self.min_depth_m;
        c.integration.max_depth_m = self.max_depth_m;
        c.integration.max_weight = narrow(self.max_weight)?;
        c.map.max_blocks = self.max_blocks;
        c.supervoxel.max_surface_voxels = self.max_surface_voxels;
        c.supervoxel.max_supervoxels = self.max_supervoxels;
        c.supervoxel.supervoxel_size_m = self.supervoxel_size_m;
        c.labels.keyframes.every_n_frames = self.keyframe_every;
        c.labels.keyframes.min_translation_m = self.keyframe_min_translation_m;
        c.labels.keyframes.min_rotation_rad = self.keyframe_min_rotation_rad;
        c.labels.sf_max_voxels = self.sf_max_voxels;
        c.segment.mode = *mode;
        c.segment.max_predicted = self.max_predicted;
        c.segment.batch = self.batch;
        c.segment.temporal_window = narrow(self.temporal_window)?;
        c.segment.fill_radius_vox = narrow(self.fill_radius_vox)?;
        c.memory_limit_bytes = self.memory_limit_bytes;
        if self.track != 0 {
            c.tracking = Some(svseg_core::track::TrackingConfig {
                photometric_weight: self.photometric_weight,
                ..Default::default()
            });
        }
        if self.evict != 0 {
            let mut eviction = c.default_eviction();
            if self.keep_radius_m != 0.0 {
                eviction.keep_radius_m = self.keep_radius_m;
            }
            c.eviction = Some(eviction);
        }
        let unit_ok = self.depth_f32_unit_m.is_finite() && self.depth_f32_unit_m > 0.0;
        if self.threads > MAX_THREADS || !unit_ok {
            return Err(bad);
        }
        c.validate()?;
        Ok(c)
    }
}

/// Fills `*out` with the defaults (each field's doc says its default): the core's `Config`
/// at 1 cm in mode `SVSEG_MODE_SVCONV`. Returns `SVSEG_ERR_NULL` for a NULL `out`.
///
/// # Safety
/// `out` is NULL or points to writable memory for one `SvsegConfig`.
#[no_mangle]
pub unsafe extern "C" fn svseg_config_default(out: *mut SvsegConfig) -> SvsegStatus {
    guard(|| {
        status((|| {
            if out.is_null() {
                return Err(SvsegStatus::SVSEG_ERR_NULL);
            }
            // SAFETY: not NULL, and the caller passes memory writable for one SvsegConfig.
            unsafe { out.write(SvsegConfig::from_core(&Config::default())) };
            Ok(())
        })())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_c_view_of_a_configuration_maps_back_to_it() {
        let mut psf = Config::with_voxel_size(0.02);
        psf.segment.mode = Mode::Psf;
        psf.integration.truncation_m = 0.05;
        psf.map.max_blocks = 1234;
        for config in [Config::default(), psf] {
            assert_eq!(SvsegConfig::from_core(&config).to_core(), Ok(config));
        }
        for (i, mode) in MODES.iter().enumerate() {
            let mut c = Config::default();
            c.segment.mode = *mode;
            assert_eq!(SvsegConfig::from_core(&c).mode, i as i32);
        }
    }
}
