//! One configuration struct for the whole engine, a section per stage, units in field names.
//! `Default` gives the paper's settings (voxel 1 cm) and InfiniTAM's fusion constants.

use crate::error::{Error, Result};
use crate::labels::{LabelConfig, LabelFusionMode};
use crate::model::{LabelWeighting, Model};
use crate::segment::SegmentConfig;
use crate::supervoxel::SupervoxelConfig;

/// Engine configuration. Build with `Config::default()` and override fields.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Voxel map geometry and capacity.
    pub map: MapConfig,
    /// TSDF integration.
    pub integration: IntegrationConfig,
    /// 2D label fusion.
    pub labels: LabelConfig,
    /// Surface tracking and supervoxel clustering.
    pub supervoxel: SupervoxelConfig,
    /// The segmentation mode and the prediction, CRF and commit stages.
    pub segment: SegmentConfig,
    /// Largest fixed storage `Engine::new` may allocate ([`crate::MemoryBudget`]), bytes.
    /// Default 8 GiB: far above the default capacities (0.5-0.9 GiB by mode), it stops settings that
    /// would exhaust a device; set it to the memory the engine may use.
    pub memory_limit_bytes: u64,
    /// Where TSDF integration and the Supervoxel-CNN forward run. Default [`Compute::Cpu`].
    pub compute: Compute,
    /// Frame-to-model tracking: `Some` estimates each frame's pose (the frames' own poses
    /// then serve only to anchor the first); `None` (default) fuses at the given poses.
    pub tracking: Option<crate::track::TrackingConfig>,
    /// Eviction of far blocks to a block store when the map fills (`crate::evict`); `None`
    /// (default) keeps the capacity policy of refusing new blocks.
    pub eviction: Option<crate::evict::EvictionConfig>,
}

/// Where the data-parallel stages (TSDF integration, the Supervoxel-CNN forward) run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Compute {
    /// The CPU kernels: bit-identical to the scalar twin for any thread count.
    #[default]
    Cpu,
    /// A wgpu adapter (feature `gpu`) when one is found, else the CPU path;
    /// `Engine::compute` says which runs and why. Results agree with the CPU path within
    /// tolerances, not bit for bit (README, "GPU").
    Gpu,
}

/// Valid voxel sizes, metres: from 1 mm (finer than any depth camera resolves) to 0.5 m (a
/// 4 m block, coarser than a room's furniture).
pub const VOXEL_SIZE_RANGE_M: (f32, f32) = (0.001, 0.5);

/// Largest Bayes side arena, voxels (2^28: as many as the largest map's blocks hold voxels
/// on a surface).
const MAX_SF_VOXELS: u32 = 1 << 28;

/// Voxel map geometry and its fixed capacity.
#[derive(Debug, Clone, PartialEq)]
pub struct MapConfig {
    /// Edge length of one voxel, metres, in [`VOXEL_SIZE_RANGE_M`]. Paper: 0.01.
    pub voxel_size_m: f32,
    /// Number of 8³ blocks the arena holds (8 KiB each). When it is full new blocks are refused
    /// and counted in the integration report; blocks already in the map are never touched by
    /// that policy.
    pub max_blocks: u32,
}

/// Projective TSDF integration (InfiniTAM-style running average).
#[derive(Debug, Clone, PartialEq)]
pub struct IntegrationConfig {
    /// Truncation distance μ, metres: the SDF is stored normalised by it. 4 voxels at 1 cm, as
    /// Open3D's and InfiniTAM's small-voxel settings.
    pub truncation_m: f32,
    /// Cap of the per-voxel depth weight (InfiniTAM maxW = 100): keeps the map responsive.
    pub max_weight: u8,
    /// Depth readings nearer than this are ignored, metres (InfiniTAM view frustum 0.2 m).
    pub min_depth_m: f32,
    /// Depth readings farther than this are ignored, metres (InfiniTAM and Open3D: 3.0 m).
    pub max_depth_m: f32,
    /// Colour is averaged only where |sdf| ≤ this fraction of the truncation (InfiniTAM 0.25),
    /// so colour comes from the surface and not from the free space in front of it.
    pub colour_band: f32,
}

impl MapConfig {
    /// Checks the voxel size against [`VOXEL_SIZE_RANGE_M`] and the capacity (1 to 2^28
    /// blocks).
    pub fn validate(&self) -> Result<()> {
        let (min_m, max_m) = VOXEL_SIZE_RANGE_M;
        if !(min_m..=max_m).contains(&self.voxel_size_m) {
            return Err(Error::InvalidConfig("map.voxel_size_m (0.001 to 0.5)"));
        }
        if self.max_blocks == 0 || self.max_blocks > (1 << 28) {
            return Err(Error::InvalidConfig("map.max_blocks"));
        }
        Ok(())
    }
}

impl Default for Config {
    fn default() -> Self {
        Config {
            map: MapConfig {
                voxel_size_m: 0.01,
                max_blocks: 1 << 16,
            },
            integration: IntegrationConfig {
                truncation_m: 0.04,
                max_weight: 100,
                min_depth_m: 0.2,
                max_depth_m: 3.0,
                colour_band: 0.25,
            },
            labels: LabelConfig::default(),
            supervoxel: SupervoxelConfig::default(),
            segment: SegmentConfig::default(),
            memory_limit_bytes: 8 << 30,
            compute: Compute::Cpu,
            tracking: None,
            eviction: None,
        }
    }
}

impl Config {
    /// The default configuration at another voxel size, with truncation kept at 4 voxels.
    pub fn with_voxel_size(voxel_size_m: f32) -> Self {
        let mut c = Config::default();
        c.map.voxel_size_m = voxel_size_m;
        c.integration.truncation_m = 4.0 * voxel_size_m;
        c
    }

    /// The label input of the SVConv modes' network: the model's, or without one
    /// `segment.label_weighting` (fusion weights, the paper's rule, when unset). A setting that
    /// differs from the model's is refused: the network reads P(s) as it was trained to.
    pub fn label_weighting(&self, model: Option<&Model>) -> Result<LabelWeighting> {
        let set = self.segment.label_weighting;
        match model.map(|m| m.label_path().weighting) {
            Some(trained) if set.is_some_and(|w| w != trained) => Err(Error::InvalidConfig(
                "segment.label_weighting (differs from the model's label input)",
            )),
            Some(trained) => Ok(trained),
            None => Ok(set.unwrap_or(LabelWeighting::FusionWeight)),
        }
    }

    /// The per-voxel label-fusion rule of the mode ([`crate::Mode::label_fusion`]) with
    /// [`Self::label_weighting`].
    pub fn label_fusion(&self, model: Option<&Model>) -> Result<LabelFusionMode> {
        Ok(self.segment.mode.label_fusion(self.label_weighting(model)?))
    }

    /// Whether the mode runs the Supervoxel-CNN.
    pub(crate) fn runs_network(&self) -> bool {
        self.segment.mode.needs_model() && self.segment.run_network
    }

    /// Whether the mode smooths its predictions with the CRF.
    pub(crate) fn runs_crf(&self) -> bool {
        let mode = self.segment.mode;
        mode.uses_crf() && (self.runs_network() || !mode.needs_model())
    }

    /// Supervoxels per forward pass.
    pub(crate) fn batch(&self) -> usize {
        (self.segment.batch as usize).min(self.segment.max_predicted as usize)
    }

    /// The least `EvictionConfig::keep_radius_m` for these settings, metres: the depth range,
    /// the truncation and a block diagonal, so no block a frame integrates or votes into is
    /// evicted.
    pub fn least_keep_radius_m(&self) -> f32 {
        let i = &self.integration;
        let block_diagonal_m =
            libm::sqrtf(3.0) * self.map.voxel_size_m * crate::map::BLOCK_SIDE as f32;
        i.max_depth_m + i.truncation_m + block_diagonal_m
    }

    /// Eviction's defaults for these settings: `EvictionConfig::default()` with its keep
    /// radius raised to just above [`Self::least_keep_radius_m`] when that is larger.
    pub fn default_eviction(&self) -> crate::evict::EvictionConfig {
        let default = crate::evict::EvictionConfig::default();
        crate::evict::EvictionConfig {
            keep_radius_m: default.keep_radius_m.max(self.least_keep_radius_m() * 1.01),
            ..default
        }
    }

    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<()> {
        let m = &self.map;
        let i = &self.integration;
        m.validate()?;
        if !(i.truncation_m.is_finite() && i.truncation_m >= m.voxel_size_m) {
            return Err(Error::InvalidConfig("integration.truncation_m"));
        }
        if i.max_weight == 0 {
            return Err(Error::InvalidConfig("integration.max_weight"));
        }
        if !(i.min_depth_m >= 0.0 && i.max_depth_m > i.min_depth_m && i.max_depth_m.is_finite()) {
            return Err(Error::InvalidConfig("integration.min_depth_m/max_depth_m"));
        }
        if !(0.0..=1.0).contains(&i.colour_band) {
            return Err(Error::InvalidConfig("integration.colour_band"));
        }
        crate::labels::ClassMap::new(&self.labels.class_ids)?;
        let k = &self.labels.keyframes;
        let threshold = |x: f32| x >= 0.0 && !x.is_nan();
        if k.every_n_frames == 0
            || !threshold(k.min_translation_m)
            || !threshold(k.min_rotation_rad)
        {
            return Err(Error::InvalidConfig("labels.keyframes"));
        }
        if self.labels.sf_max_voxels == 0 || self.labels.sf_max_voxels > MAX_SF_VOXELS {
            return Err(Error::InvalidConfig("labels.sf_max_voxels"));
        }
        self.supervoxel.validate()?;
        let (min, max) = crate::supervoxel::SUPERVOXEL_SIZE_RANGE_VOXELS;
        let r_vox = self.supervoxel.supervoxel_size_m / m.voxel_size_m;
        if !(min..=max).contains(&r_vox) {
            return Err(Error::InvalidConfig("supervoxel.supervoxel_size_m"));
        }
        if let Some(t) = &self.tracking {
            t.validate()?;
        }
        if let Some(e) = &self.eviction {
            e.validate()?;
            if e.keep_radius_m < self.least_keep_radius_m() {
                return Err(Error::InvalidConfig(
                    "eviction.keep_radius_m (below the depth range + truncation + a block diagonal)",
                ));
            }
        }
        self.segment.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxel_size_keyframe_policy_and_bayes_capacity_have_ranges() {
        let voxel = |m: f32| {
            let mut c = Config::default();
            c.map.voxel_size_m = m;
            c.integration.truncation_m = 4.0 * m;
            c.supervoxel.supervoxel_size_m = (20.0 * m).min(4.0);
            c.validate()
        };
        voxel(0.001).unwrap();
        voxel(0.5).unwrap();
        for m in [0.0009, 0.51, 0.0, -0.01, f32::NAN, f32::INFINITY] {
            assert_eq!(
                voxel(m),
                Err(Error::InvalidConfig("map.voxel_size_m (0.001 to 0.5)")),
                "{m}"
            );
        }
        let labels = |edit: fn(&mut Config)| {
            let mut c = Config::default();
            edit(&mut c);
            c.validate()
        };
        assert!(labels(|c| c.labels.keyframes.min_translation_m = f32::INFINITY).is_ok());
        let keyframes = Err(Error::InvalidConfig("labels.keyframes"));
        assert_eq!(labels(|c| c.labels.keyframes.every_n_frames = 0), keyframes);
        assert_eq!(
            labels(|c| c.labels.keyframes.min_rotation_rad = f32::NAN),
            keyframes
        );
        assert_eq!(
            labels(|c| c.labels.keyframes.min_translation_m = -1.0),
            keyframes
        );
        let capacity = Err(Error::InvalidConfig("labels.sf_max_voxels"));
        assert_eq!(labels(|c| c.labels.sf_max_voxels = 0), capacity);
        assert_eq!(labels(|c| c.labels.sf_max_voxels = (1 << 28) + 1), capacity);
    }

    #[test]
    fn the_supervoxel_size_is_bounded_in_metres_and_voxels() {
        let with = |voxel_m: f32, r_m: f32| {
            let mut c = Config::with_voxel_size(voxel_m);
            c.supervoxel.supervoxel_size_m = r_m;
            c.validate()
        };
        with(0.01, 0.25).unwrap();
        with(0.02, 4.0).unwrap(); // 200 voxels
        with(0.01, 2.56).unwrap(); // 256 voxels
        with(0.01, 0.01).unwrap(); // one voxel
        for (voxel_m, r_m) in [
            (0.02, 1e9),
            (0.02, 4.01),
            (0.01, 2.57),
            (0.01, 0.009),
            (0.01, 0.0),
            (0.01, f32::NAN),
        ] {
            assert_eq!(
                with(voxel_m, r_m),
                Err(Error::InvalidConfig("supervoxel.supervoxel_size_m")),
                "{voxel_m} {r_m}"
            );
        }
    }
}
