//! Stage 6 (SVConv modes): features of the selected supervoxels and the Supervoxel-CNN forward,
//! in batches of the workspace size.

use crate::error::Result;
use crate::map::VoxelMap;
use crate::model::features::{build_inputs, FeatureMask, InputSpec, Neighbourhood};
use crate::model::{Model, Workspace};
use crate::supervoxel::Supervoxels;
use alloc::vec;
use alloc::vec::Vec;

/// The network and its per-batch input buffers.
pub struct Predictor {
    model: Model,
    workspace: Workspace,
    spec: InputSpec,
    displacements_m: Vec<f32>,
    features: Vec<f32>,
}

impl Predictor {
    /// Buffers for batches of `batch` supervoxels; the label weighting is the model's.
    pub fn new(
        model: Model,
        batch: usize,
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
            displacements_m: vec![0.0; batch * k * 3],
            features: vec![0.0; batch * k * f],
            model,
            spec,
        })
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Class probabilities (`slots.len() × M`, into `probabilities`) of the supervoxels `slots`.
    pub fn predict_svconv(
        &mut self,
        supervoxels: &Supervoxels,
        map: &VoxelMap,
        slots: &[u32],
        probabilities: &mut [f32],
    ) -> Result<()> {
        let arch = self.model.architecture();
        let (k, f, m) = (arch.k(), arch.features(), arch.classes());
        let batch = self.workspace.max_batch();
        for (chunk, out) in slots.chunks(batch).zip(probabilities.chunks_mut(batch * m)) {
            let n = chunk.len();
            let d = &mut self.displacements_m[..n * k * 3];
            let x = &mut self.features[..n * k * f];
            build_inputs(supervoxels, map, chunk, self.spec, d, x)?;
            self.model
                .forward(&mut self.workspace, d, x, &mut out[..n * m])?;
        }
        Ok(())
    }
}
