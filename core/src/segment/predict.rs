//! Stage 6 (SVConv modes): features of the selected supervoxels and the Supervoxel-CNN forward,
//! in batches of the workspace size.

use crate::error::Result;
use crate::labels::bayes::SemanticArena;
use crate::map::VoxelMap;
use crate::model::features::{FeatureMask, InputBuilder, InputSpec, Neighbourhood};
use crate::model::{Model, Workspace};
use crate::supervoxel::Supervoxels;
use alloc::vec;
use alloc::vec::Vec;

/// The network and its per-batch input buffers.
pub struct Predictor {
    model: Model,
    workspace: Workspace,
    inputs: InputBuilder,
    displacements_m: Vec<f32>,
    features: Vec<f32>,
}

impl Predictor {
    /// Buffers for batches of `batch` supervoxels of an arena of `slots` slots; the label
    /// weighting is the model's.
    pub fn new(
        model: Model,
        batch: usize,
        slots: usize,
        neighbourhood: Neighbourhood,
        mask: FeatureMask,
    ) -> Result<Self> {
        let arch = model.architecture();
        let (k, f) = (arch.k(), arch.features());
        let spec = InputSpec {
            neighbourhood,
            mask,
            weighting: model.label_path().weighting,
        };
        Ok(Predictor {
            workspace: Workspace::new(&model, batch)?,
            inputs: InputBuilder::new(spec, slots, arch.classes())?,
            displacements_m: vec![0.0; batch * k * 3],
            features: vec![0.0; batch * k * f],
            model,
        })
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Class probabilities (`slots.len() × M`, into `probabilities`) of the supervoxels `slots`.
    /// Called once per frame, after clustering; `labels_fused` says the frame was a keyframe;
    /// `semantic` is the Bayes side arena when labels are fused by Bayes.
    pub fn predict_svconv(
        &mut self,
        supervoxels: &Supervoxels,
        map: &VoxelMap,
        semantic: Option<&SemanticArena>,
        labels_fused: bool,
        slots: &[u32],
        probabilities: &mut [f32],
    ) -> Result<()> {
        self.inputs.invalidate(supervoxels.dirty(), labels_fused);
        let arch = self.model.architecture();
        let (k, f, m) = (arch.k(), arch.features(), arch.classes());
        let batch = self.workspace.max_batch();
        for (chunk, out) in slots.chunks(batch).zip(probabilities.chunks_mut(batch * m)) {
            let n = chunk.len();
            let d = &mut self.displacements_m[..n * k * 3];
            let x = &mut self.features[..n * k * f];
            self.inputs
                .build_inputs(supervoxels, map, semantic, chunk, d, x)?;
            self.model
                .forward(&mut self.workspace, d, x, &mut out[..n * m])?;
        }
        Ok(())
    }
}
