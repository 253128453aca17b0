//! The Supervoxel-CNN of Huang et al. (TOG 2021, §3.2, Fig. 5) for batched CPU inference.
//!
//! Per supervoxel `s_0` with neighbours `s_0..s_{K-1}` (neighbour 0 is the supervoxel itself):
//! 1. a weight net, a per-neighbour MLP 3→8→16→32→64 (BatchNorm folded, ReLU), maps each
//!    displacement `centroid_0 − centroid_k` (metres, the paper's `sc_0 − sc_k`, so row 0 is 0)
//!    to a weight row, giving `W ∈ R^{K×C}`;
//! 2. the K neighbour features `X ∈ R^{K×F}`, `F = 9 + M`, in the order
//!    `[position xyz (m), colour rgb (0..1), normal xyz, label distribution (M)]`, normalised
//!    per channel with the file's `(mean, std)`, are combined as `Xᵀ·W ∈ R^{F×C}`, flattened
//!    `f·C + c`;
//! 3. an MLP F·C→1024→256→128→64→M (folded BN + ReLU, the last layer linear) and a softmax.
//!
//! 4. optionally (a deviation from the paper, [`label_path`]) the logits get `α · ln(P_0 + ε)`
//!    added before the softmax, P_0 the supervoxel's own label distribution.
//!
//! The paper's "Conv2D, Reshape" after the product is taken as the first MLP layer over the
//! flattened block (as in the authors' Jittor code). Sizes come from the weights header.

pub mod architecture;
pub mod format;
mod forward;
pub mod kernels;
pub mod label_path;
pub mod samples;
mod seeded;

pub use architecture::Architecture;
pub use format::{ModelWeights, WeightsError};
pub use label_path::{LabelPath, LabelWeighting};
pub use samples::{SampleHeader, SamplesError};

use crate::error::Result;
use crate::mem::filled;
use crate::segment::crf::CrfParams;
use crate::Kernel;
use alloc::vec::Vec;
use kernels::PackedDense;

/// A loaded model: packed layers plus the header data the forward and the CRF need.
#[derive(Clone, Debug)]
pub struct Model {
    architecture: Architecture,
    class_map_nyu40: Vec<u8>,
    mean: Vec<f32>,
    std: Vec<f32>,
    crf: CrfParams,
    label_path: LabelPath,
    weight_net: Vec<PackedDense>,
    mlp: Vec<PackedDense>,
    kernel: Kernel,
}

impl Model {
    /// Validates and packs weights for the fastest kernel of this CPU.
    pub fn new(weights: &ModelWeights) -> Result<Self> {
        weights.validate()?;
        let pack = |widths: &[u32], layers: &[format::Dense]| -> Result<Vec<PackedDense>> {
            let pairs = widths.windows(2).zip(layers);
            pairs
                .map(|(w, l)| PackedDense::pack(w[0] as usize, w[1] as usize, &l.weight, &l.bias))
                .collect()
        };
        let arch = &weights.architecture;
        Ok(Self {
            weight_net: pack(&arch.weight_net_widths, &weights.layers.weight_net)?,
            mlp: pack(&arch.mlp_widths, &weights.layers.mlp)?,
            architecture: arch.clone(),
            class_map_nyu40: weights.class_map_nyu40.clone(),
            mean: weights.normalisation.mean.clone(),
            std: weights.normalisation.std.clone(),
            crf: weights.crf,
            label_path: weights.label_path,
            kernel: Kernel::best(),
        })
    }

    /// Decodes a weights file (see [`format`](mod@format)) and packs it.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        Self::new(&ModelWeights::from_bytes(bytes)?)
    }

    /// The same model on another kernel (e.g. [`Kernel::scalar`] to compare).
    pub fn with_kernel(mut self, kernel: Kernel) -> Self {
        self.kernel = kernel;
        self
    }

    /// The kernel the forward runs.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// Layer widths, K and M.
    pub fn architecture(&self) -> &Architecture {
        &self.architecture
    }

    /// NYU40 id of each output class.
    pub fn class_map_nyu40(&self) -> &[u8] {
        &self.class_map_nyu40
    }

    /// CRF parameters stored with the weights.
    pub fn crf_params(&self) -> CrfParams {
        self.crf
    }

    /// Per-feature normalisation `(mean, std)` of the raw features.
    pub fn normalisation(&self) -> (&[f32], &[f32]) {
        (&self.mean, &self.std)
    }

    /// The packed weight-net and MLP layers.
    #[cfg(feature = "gpu")]
    pub(crate) fn layers(&self) -> (&[PackedDense], &[PackedDense]) {
        (&self.weight_net, &self.mlp)
    }

    /// The label weighting and residual path the model was trained with.
    pub fn label_path(&self) -> LabelPath {
        self.label_path
    }
}

/// Scratch buffers for one forward of up to `max_batch` supervoxels, allocated once.
#[derive(Clone, Debug)]
pub struct Workspace {
    max_batch: usize,
    weight_net: [Vec<f32>; 2],
    block: Vec<f32>,
    mlp: [Vec<f32>; 2],
}

impl Workspace {
    /// Bytes [`Workspace::new`] allocates for `arch` and `max_batch` supervoxels.
    pub fn memory_bytes(arch: &Architecture, max_batch: usize) -> usize {
        let wn = max_batch * arch.k() * arch.max_weight_net_width();
        let mlp = max_batch * arch.max_mlp_width();
        let block = max_batch * arch.features() * arch.weight_channels();
        crate::mem::bytes::<f32>(2 * wn + block + 2 * mlp)
    }

    /// Buffers for batches of up to `max_batch` supervoxels of `model`.
    pub fn new(model: &Model, max_batch: usize) -> Result<Self> {
        let arch = &model.architecture;
        let wn = max_batch * arch.k() * arch.max_weight_net_width();
        let mlp = max_batch * arch.max_mlp_width();
        let block = max_batch * arch.features() * arch.weight_channels();
        Ok(Self {
            max_batch,
            weight_net: [filled(wn, 0.0)?, filled(wn, 0.0)?],
            block: filled(block, 0.0)?,
            mlp: [filled(mlp, 0.0)?, filled(mlp, 0.0)?],
        })
    }

    /// Largest batch this workspace holds.
    pub fn max_batch(&self) -> usize {
        self.max_batch
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;
    use alloc::vec;

    fn inputs(n: usize, arch: &Architecture) -> (Vec<f32>, Vec<f32>) {
        let (k, f) = (arch.k(), arch.features());
        let d = (0..n * k * 3).map(|i| ((i * 37 % 101) as f32 / 101.0 - 0.5) * 0.4);
        let x = (0..n * k * f).map(|i| (i * 53 % 97) as f32 / 97.0);
        (d.collect(), x.collect())
    }

    #[test]
    fn scalar_and_best_kernel_give_identical_probabilities() {
        let arch = Architecture::paper(10, 20);
        let model = Model::new(&ModelWeights::seeded(arch.clone(), 3)).unwrap();
        let scalar = model.clone().with_kernel(Kernel::scalar());
        let n = 37;
        let (d, x) = inputs(n, &arch);
        let mut ws = Workspace::new(&model, 64).unwrap();
        let (mut p_best, mut p_scalar) = (vec![0.0; n * 20], vec![0.0; n * 20]);
        model.forward(&mut ws, &d, &x, &mut p_best).unwrap();
        scalar.forward(&mut ws, &d, &x, &mut p_scalar).unwrap();
        assert_eq!(p_best, p_scalar);
        for row in p_best.chunks(20) {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn wrong_buffers_are_typed_errors() {
        let arch = Architecture::paper(4, 3);
        let model = Model::new(&ModelWeights::seeded(arch.clone(), 5)).unwrap();
        let mut ws = Workspace::new(&model, 2).unwrap();
        let (d, x) = inputs(2, &arch);
        let mut p = vec![0.0; 6];
        assert_eq!(
            model.forward(&mut ws, &d[1..], &x, &mut p),
            Err(Error::BufferSize {
                buffer: "displacements",
                expected: 24,
                actual: 23
            })
        );
        let mut p3 = vec![0.0; 9];
        assert_eq!(
            model.forward(&mut ws, &d, &x, &mut p3),
            Err(Error::BatchTooLarge {
                batch: 3,
                capacity: 2
            })
        );
        assert!(model.forward(&mut ws, &d, &x, &mut p).is_ok());
    }
}
