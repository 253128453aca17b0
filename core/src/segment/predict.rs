//! Stage 6 (SVConv modes): features of the selected supervoxels and the Supervoxel-CNN forward,
//! in batches of the workspace size.

use crate::error::Result;
use crate::mem::{bytes, filled};
use crate::model::{Model, Workspace};
use crate::segment::features::{FeatureMask, InputBuilder, InputSpec, LabelSource, Neighbourhood};
use crate::supervoxel::Supervoxels;
use alloc::vec::Vec;

/// The network and its per-batch input buffers.
pub struct Predictor {
    model: Model,
    workspace: Workspace,
    inputs: InputBuilder,
    displacements_m: Vec<f32>,
    features: Vec<f32>,
    /// The network on the GPU, when the engine moved it there.
    #[cfg(feature = "gpu")]
    gpu: Option<crate::gpu::network::GpuNetwork>,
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
            displacements_m: filled(batch * k * 3, 0.0)?,
            features: filled(batch * k * f, 0.0)?,
            model,
            #[cfg(feature = "gpu")]
            gpu: None,
        })
    }

    /// Runs the forward on `device` from now on (weights uploaded here, once).
    #[cfg(feature = "gpu")]
    pub fn use_gpu(&mut self, device: &crate::gpu::GpuDevice) -> Result<()> {
        let batch = self.workspace.max_batch();
        self.gpu = Some(crate::gpu::network::GpuNetwork::new(
            device,
            &self.model,
            batch,
        )?);
        Ok(())
    }

    /// Bytes [`Predictor::new`] allocates for `model` (not counting the model itself).
    pub fn memory_bytes(model: &Model, batch: usize, slots: usize) -> usize {
        let arch = model.architecture();
        let (k, f) = (arch.k(), arch.features());
        Workspace::memory_bytes(arch, batch)
            + InputBuilder::memory_bytes(model.label_path().weighting, slots, arch.classes())
            + bytes::<f32>(batch * k * (3 + f))
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Class probabilities (`slots.len() × M`, into `probabilities`) of the supervoxels `slots`.
    /// Called once per frame, after clustering, with the map and its Bayes arena as `source`;
    /// `labels_fused` says the frame was a keyframe. `evidence` gets, per
    /// row, whether the supervoxel has label evidence: false when the model reads labels and
    /// no member carries one, so the commit leaves it (as `psf`) instead of painting a class
    /// from geometry alone [DESIGN: the paper commits every prediction; on the validation scan
    /// those guesses were a few points each of classes absent from scan and input, each a zero
    /// in the mean IoU].
    pub fn predict_svconv(
        &mut self,
        supervoxels: &Supervoxels,
        source: LabelSource<'_>,
        labels_fused: bool,
        slots: &[u32],
        probabilities: &mut [f32],
        evidence: &mut [bool],
    ) -> Result<()> {
        self.inputs.invalidate(supervoxels.dirty(), labels_fused);
        let arch = self.model.architecture();
        let (k, f, m) = (arch.k(), arch.features(), arch.classes());
        let batch = self.workspace.max_batch();
        let reads_labels = self.inputs.spec().mask.labels;
        let batches = slots
            .chunks(batch)
            .zip(probabilities.chunks_mut(batch * m))
            .zip(evidence.chunks_mut(batch));
        for ((chunk, out), has) in batches {
            let n = chunk.len();
            let d = &mut self.displacements_m[..n * k * 3];
            let x = &mut self.features[..n * k * f];
            self.inputs.build_inputs(supervoxels, source, chunk, d, x)?;
            for (h, row) in has.iter_mut().zip(x.chunks_exact(k * f)) {
                *h = !reads_labels || row[f - m..f].iter().any(|&p| p > 0.0);
            }
            let out = &mut out[..n * m];
            #[cfg(feature = "gpu")]
            if let Some(gpu) = &mut self.gpu {
                gpu.forward(&self.model, d, x, out)?;
                continue;
            }
            self.model.forward(&mut self.workspace, d, x, out)?;
        }
        Ok(())
    }
}
