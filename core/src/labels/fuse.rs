//! Stage 2 entry point, `fuse_labels`: keyframe selection, pixel → voxel votes, and the chosen
//! fusion rule, with fixed buffers (no allocation after the first labelled frame).

use super::bayes::{fuse_votes_bayes, SemanticArena};
use super::keyframe::KeyframeSelector;
use super::maxpool::fuse_votes_maxpool;
use super::project::LabelProjector;
use super::{ClassMap, KeyframePolicy, LabelImage};
use crate::camera::Frame;
use crate::config::IntegrationConfig;
use crate::error::Result;
use crate::map::VoxelMap;
use alloc::vec::Vec;

/// How labels land on voxels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LabelFusionMode {
    /// The paper's per-voxel max-pooling (§3.2).
    MaxPool,
    /// SemanticFusion's Bayesian update (baseline `sf`).
    Bayes,
}

/// Label-fusion settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelConfig {
    /// Which frames' labels are fused.
    pub keyframes: KeyframePolicy,
    /// Class ids the engine predicts (default: ScanNet's 20 as NYU40 ids); other ids in label
    /// images count as unlabelled.
    pub class_ids: Vec<u8>,
    /// Capacity of the Bayesian mode's side arena, voxels (2 M ≈ 80 MB at 20 classes).
    pub sf_max_voxels: u32,
}

impl Default for LabelConfig {
    fn default() -> Self {
        LabelConfig {
            keyframes: KeyframePolicy::default(),
            class_ids: super::SCANNET20_NYU40.to_vec(),
            sf_max_voxels: 2_000_000,
        }
    }
}

/// What one frame's label fusion did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LabelFusionReport {
    /// The frame was a keyframe with a label image, so its labels were fused.
    pub keyframe: bool,
    /// Voxels that received a vote.
    pub votes: u32,
    /// Voxels whose label changed.
    pub relabelled: u32,
    /// Votes dropped because the Bayesian arena was full (capacity policy: refuse and count;
    /// voxels already in the arena keep fusing).
    pub refused: u32,
}

/// State of the label-fusion stage.
pub struct LabelFuser {
    classes: ClassMap,
    projector: LabelProjector,
    arena: Option<SemanticArena>,
    selector: KeyframeSelector,
}

impl LabelFuser {
    /// Bytes [`LabelFuser::new`] allocates for `config` and `rule` (the Bayes rule's side
    /// arena; the per-frame vote lists grow with the image at the first frames and are not
    /// counted).
    pub fn memory_bytes(config: &LabelConfig, rule: LabelFusionMode) -> usize {
        match rule {
            LabelFusionMode::MaxPool => 0,
            LabelFusionMode::Bayes => {
                SemanticArena::memory_bytes(config.sf_max_voxels as usize, config.class_ids.len())
            }
        }
    }

    /// Builds the stage for fusion `rule` (the engine takes it from its mode,
    /// [`crate::Config::label_fusion`]); the Bayesian arena is allocated here, once.
    pub fn new(config: &LabelConfig, rule: LabelFusionMode) -> Result<Self> {
        let classes = ClassMap::new(&config.class_ids)?;
        let arena = match rule {
            LabelFusionMode::MaxPool => None,
            LabelFusionMode::Bayes => {
                Some(SemanticArena::new(config.sf_max_voxels as usize, &classes)?)
            }
        };
        Ok(LabelFuser {
            classes,
            projector: LabelProjector::default(),
            arena,
            selector: KeyframeSelector::default(),
        })
    }

    /// The class list.
    pub fn classes(&self) -> &ClassMap {
        &self.classes
    }

    /// The Bayesian arena, mutable (eviction moves blocks' shares of it in and out).
    pub(crate) fn arena_mut(&mut self) -> Option<&mut SemanticArena> {
        self.arena.as_mut()
    }

    /// The Bayesian arena, in `Bayes` mode.
    pub fn arena(&self) -> Option<&SemanticArena> {
        self.arena.as_ref()
    }

    /// Fuses `labels` into the map if this frame is a keyframe. Call once per frame, after
    /// depth integration, with or without labels (the keyframe policy counts every frame).
    /// Errors leave the map unchanged.
    pub fn fuse_labels(
        &mut self,
        map: &mut VoxelMap,
        frame: &Frame<'_>,
        labels: Option<&LabelImage<'_>>,
        config: &LabelConfig,
        integration: &IntegrationConfig,
    ) -> Result<LabelFusionReport> {
        frame.validate()?;
        if let Some(l) = labels {
            l.validate(frame.intrinsics.pixel_count())?;
        }
        let is_key = self.selector.next_frame(&config.keyframes, &frame.T_W_C);
        let Some(labels) = labels.filter(|_| is_key) else {
            return Ok(LabelFusionReport::default());
        };
        let votes = self
            .projector
            .collect_votes(map, frame, labels, &self.classes, integration);
        let mut report = LabelFusionReport {
            keyframe: true,
            votes: votes.len() as u32,
            ..Default::default()
        };
        match self.arena.as_mut() {
            None => report.relabelled = fuse_votes_maxpool(map, votes, &self.classes),
            Some(arena) => {
                (report.relabelled, report.refused) =
                    fuse_votes_bayes(map, arena, votes, &self.classes)
            }
        }
        Ok(report)
    }
}
