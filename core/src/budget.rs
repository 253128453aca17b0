//! The engine's fixed storage, computed from the configuration before anything is allocated,
//! so an embedder knows what a configuration costs and an impossible one is refused with its
//! size instead of failing halfway (or being killed) on a device.

use crate::config::Config;
use crate::error::{Error, Result};
use crate::evict::Evictor;
use crate::integrate::Integrator;
use crate::labels::{LabelFuser, LabelFusionMode};
use crate::map::VoxelMap;
use crate::mem::bytes;
use crate::model::Model;
use crate::segment::commit::Committed;
use crate::segment::crf::Crf;
use crate::segment::predict::Predictor;
use crate::segment::select::Selection;
use crate::supervoxel::Supervoxels;

/// Bytes `Engine::new` allocates per stage for one configuration. The model's own weights
/// (held by the caller's [`Model`]) and the per-image buffers the first frames grow (a few
/// bytes per pixel; with tracking, [`crate::track::Tracker::memory_bytes`], about 57 per
/// pixel) are not included.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MemoryBudget {
    /// Voxel arena, block hash and per-block tables.
    pub map_bytes: usize,
    /// Integration's per-block stamps and counts.
    pub integration_bytes: usize,
    /// Label fusion (the Bayes modes' side arena).
    pub labels_bytes: usize,
    /// Surface tracking, clustering scratch and the supervoxel arena.
    pub supervoxel_bytes: usize,
    /// Selection, features and network buffers, CRF and commit.
    pub segment_bytes: usize,
    /// Eviction's per-block tables and record buffers (the block store's records are the
    /// store's own).
    pub eviction_bytes: usize,
}

impl MemoryBudget {
    /// The budget of `config` as `Engine::new` allocates it for its mode and `model`; checks
    /// the configuration first.
    pub fn of(config: &Config, model: Option<&Model>) -> Result<Self> {
        config.validate()?;
        let fusion = config.label_fusion(model)?;
        let blocks = config.map.max_blocks as usize;
        let classes = config.labels.class_ids.len();
        let mut budget = MemoryBudget {
            map_bytes: VoxelMap::memory_bytes(&config.map),
            integration_bytes: Integrator::memory_bytes(blocks),
            labels_bytes: LabelFuser::memory_bytes(&config.labels, fusion),
            eviction_bytes: match &config.eviction {
                Some(_) => Evictor::memory_bytes(blocks, bayes_classes(config, fusion)),
                None => 0,
            },
            ..MemoryBudget::default()
        };
        if config.segment.mode.cluster_method().is_none() {
            return Ok(budget);
        }
        let (k, s) = (config.supervoxel.k_neighbours, &config.segment);
        let selected = s.max_predicted as usize;
        let slots = config.supervoxel.max_supervoxels as usize;
        budget.supervoxel_bytes = Supervoxels::memory_bytes(&config.supervoxel, blocks, classes);
        let predictor = match (config.runs_network(), model) {
            (true, Some(model)) => Predictor::memory_bytes(model, config.batch(), slots),
            _ => 0,
        };
        let crf = match config.runs_crf() {
            true => Crf::memory_bytes(k, classes, selected),
            false => 0,
        };
        budget.segment_bytes = Selection::memory_bytes(selected, k, classes, slots)
            + predictor
            + crf
            + 2 * bytes::<f32>(selected * classes)
            + bytes::<bool>(selected)
            + Committed::memory_bytes(slots, s.temporal_window as usize);
        Ok(budget)
    }

    /// All stages together.
    pub fn total_bytes(&self) -> usize {
        self.map_bytes
            + self.integration_bytes
            + self.labels_bytes
            + self.supervoxel_bytes
            + self.segment_bytes
            + self.eviction_bytes
    }

    /// `MemoryBudget` when the total is within `limit_bytes`.
    pub fn check(self, limit_bytes: u64) -> Result<Self> {
        let needed_bytes = self.total_bytes() as u64;
        if needed_bytes > limit_bytes {
            return Err(Error::MemoryBudget {
                needed_bytes,
                limit_bytes,
            });
        }
        Ok(self)
    }
}

/// Classes of the Bayes side arena under `fusion` (0 when there is none): eviction's records
/// carry a block's share of it.
pub(crate) fn bayes_classes(config: &Config, fusion: LabelFusionMode) -> usize {
    match fusion {
        LabelFusionMode::Bayes => config.labels.class_ids.len(),
        LabelFusionMode::MaxPool => 0,
    }
}
