//! Stages 5-8: from supervoxels to labels. Which supervoxels are predicted this frame
//! ([`select`]), their network inputs ([`features`]) and class probabilities (SVConv in
//! [`predict`], or ProgressiveFusion-style supervoxel Bayes in [`psf`]), the CRF over the
//! selection ([`crf`]), and the commit with an optional temporal vote ([`commit`]).
//!
//! [`Mode`] names the comparison systems of the paper's Tables 1 and 4 on one code path; each
//! mode picks the label-fusion rule, the clusterer, the feature groups and whether the CRF runs.

pub mod commit;
pub mod crf;
pub mod features;
pub mod predict;
pub mod psf;
pub mod refresh;
pub mod select;

use crate::error::{Error, Result};
use crate::labels::LabelFusionMode;
use crate::model::LabelWeighting;
use crate::segment::features::{FeatureMask, Neighbourhood};
use crate::supervoxel::ClusterMethod;

/// A segmentation system, selectable on the same stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// The paper's system: voxel labels fused by the rule of the model's label input
    /// (max-pooling, or Bayes for [`LabelWeighting::Posterior`]), boundary-preserving
    /// supervoxels, SVConv on 2D + 3D features, CRF.
    SvConv,
    /// Ablation "w/o BP": SVConv on VCCS supervoxels [paper §5.4].
    SvConvNoBp,
    /// Ablation "w/o 2D": SVConv on geometric features only.
    SvConvNo2d,
    /// Ablation "w/o 3D": SVConv on the label distribution only.
    SvConvNo3d,
    /// Ablation "w/o CRFasRNN": SVConv without the CRF.
    SvConvNoCrf,
    /// The paper's PointConv-Uniform (§5.3): supervoxel centroids as uniformly sampled points,
    /// Euclidean K nearest neighbours instead of on-surface ones, label distribution only.
    PointConvUniform,
    /// Per-voxel max-pooling of the 2D labels only (no supervoxels, no network).
    MaxPool,
    /// SemanticFusion: per-voxel Bayesian fusion (no supervoxels, no network).
    Sf,
    /// ProgressiveFusion-style (our reading, see [`psf`]): VCCS supervoxels, per-supervoxel
    /// Bayesian fusion, CRF.
    Psf,
}

impl Mode {
    /// Every mode, in the order of the comparison tables.
    pub const ALL: [Mode; 9] = [
        Mode::Sf,
        Mode::Psf,
        Mode::MaxPool,
        Mode::SvConv,
        Mode::SvConvNoBp,
        Mode::SvConvNo2d,
        Mode::SvConvNo3d,
        Mode::SvConvNoCrf,
        Mode::PointConvUniform,
    ];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Mode::SvConv => "svconv",
            Mode::SvConvNoBp => "svconv-no-bp",
            Mode::SvConvNo2d => "svconv-no-2d",
            Mode::SvConvNo3d => "svconv-no-3d",
            Mode::SvConvNoCrf => "svconv-no-crf",
            Mode::PointConvUniform => "pointconv-uniform",
            Mode::MaxPool => "maxpool",
            Mode::Sf => "sf",
            Mode::Psf => "psf",
        }
    }

    /// The mode called `name` (see [`Mode::name`]).
    pub fn from_name(name: &str) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.name() == name)
    }

    /// How 2D labels land on voxels: Bayes for SF and PsF, the rule of the network's label
    /// input `weighting` for the SVConv modes, max-pooling otherwise.
    pub fn label_fusion(self, weighting: LabelWeighting) -> LabelFusionMode {
        match self {
            Mode::Sf | Mode::Psf => LabelFusionMode::Bayes,
            m if m.needs_model() => weighting.label_fusion(),
            _ => LabelFusionMode::MaxPool,
        }
    }

    /// The supervoxel clusterer, or `None` for the per-voxel modes.
    pub fn cluster_method(self) -> Option<ClusterMethod> {
        match self {
            Mode::MaxPool | Mode::Sf => None,
            Mode::Psf | Mode::SvConvNoBp => Some(ClusterMethod::Vccs),
            _ => Some(ClusterMethod::BoundaryPreserving),
        }
    }

    /// True for the SVConv modes (they need weights).
    pub fn needs_model(self) -> bool {
        matches!(
            self,
            Mode::SvConv
                | Mode::SvConvNoBp
                | Mode::SvConvNo2d
                | Mode::SvConvNo3d
                | Mode::SvConvNoCrf
                | Mode::PointConvUniform
        )
    }

    /// Feature groups fed to the network.
    pub fn features(self) -> FeatureMask {
        match self {
            Mode::SvConvNo2d => FeatureMask {
                geometry: true,
                labels: false,
            },
            Mode::SvConvNo3d | Mode::PointConvUniform => FeatureMask {
                geometry: false,
                labels: true,
            },
            _ => FeatureMask::ALL,
        }
    }

    /// Where a supervoxel's K − 1 input neighbours come from.
    pub fn neighbourhood(self) -> Neighbourhood {
        match self {
            Mode::PointConvUniform => Neighbourhood::Nearest,
            _ => Neighbourhood::Adjacent,
        }
    }

    /// True when the CRF smooths the supervoxel probabilities.
    pub fn uses_crf(self) -> bool {
        self.cluster_method().is_some() && self != Mode::SvConvNoCrf
    }
}

/// Settings of stages 5-8.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentConfig {
    /// The system to run. The engine derives the label-fusion rule (with `label_weighting`,
    /// [`crate::Config::label_fusion`]) and the clusterer ([`Mode::cluster_method`]) from it.
    pub mode: Mode,
    /// Predictions per supervoxel in the temporal vote (1 = the latest only, as the paper; its
    /// §6 names the last-N vote as the remedy for flicker). At most [`commit::MAX_WINDOW`].
    pub temporal_window: u8,
    /// Supervoxels predicted per frame at most (dirty ones plus their neighbours); dirty ones
    /// beyond it wait for the next frame, oldest first.
    pub max_predicted: u32,
    /// Supervoxels per network batch (the forward's workspace size).
    pub batch: u32,
    /// How far a dirty supervoxel's features must drift before it is predicted again
    /// ([`refresh`]; [`refresh::RefreshConfig::ALWAYS`] predicts every dirty one).
    pub refresh: refresh::RefreshConfig,
    /// False runs an SVConv mode without its network: the map and its supervoxels are built,
    /// nothing is predicted (the paper's "SV-SemanticFusion" for collecting training samples,
    /// §4.3). The per-voxel and `psf` modes ignore it.
    pub run_network: bool,
    /// An observed voxel with neither a committed nor a fused label takes the committed label
    /// of the nearest voxel within this many voxel sizes that has one (`Engine::output_label`),
    /// so surface seen only between keyframes is labelled; 0 leaves it unlabelled. Default 2:
    /// on the validation scan at 2 cm it added 2.1 mIoU to `svconv` (typical walk) and 0.7
    /// (hard), radius 4 little more (ACCURACY.md).
    pub fill_radius_vox: u8,
    /// The label input of the SVConv modes' network, which also decides their per-voxel label
    /// fusion ([`LabelWeighting::label_fusion`]). `None` (default): the model's, or fusion
    /// weights (the paper's rule) without one; set it to run without a model
    /// (`run_network: false`, sample collection). With a model it must match the model's.
    pub label_weighting: Option<LabelWeighting>,
}

/// Largest [`SegmentConfig::fill_radius_vox`]: a query reads at most (2·8 + 1)³ voxels.
pub const MAX_FILL_RADIUS_VOX: u8 = 8;

impl Default for SegmentConfig {
    fn default() -> Self {
        SegmentConfig {
            mode: Mode::SvConv,
            temporal_window: 1,
            max_predicted: 4096,
            batch: 256,
            refresh: refresh::RefreshConfig::default(),
            run_network: true,
            fill_radius_vox: 2,
            label_weighting: None,
        }
    }
}

impl SegmentConfig {
    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<()> {
        if self.temporal_window == 0 || self.temporal_window as usize > commit::MAX_WINDOW {
            return Err(Error::InvalidConfig("segment.temporal_window"));
        }
        if self.max_predicted == 0 || self.batch == 0 || self.max_predicted >= (1 << 24) {
            return Err(Error::InvalidConfig("segment.max_predicted/batch"));
        }
        if !self.refresh.is_valid() {
            return Err(Error::InvalidConfig("segment.refresh"));
        }
        if self.fill_radius_vox > MAX_FILL_RADIUS_VOX {
            return Err(Error::InvalidConfig("segment.fill_radius_vox (at most 8)"));
        }
        Ok(())
    }
}
