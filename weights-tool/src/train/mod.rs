//! `svseg-weights train`: trains the Supervoxel-CNN on samples files (written by `svseg
//! collect`, format in `svseg_core::model::samples`) with candle on the CPU, following the paper
//! (§4.3): Adam (lr 1e-3), batch 16, 10 epochs, categorical hinge loss with gradient clipping
//! 0.5, a 90/10 split; plus rotation about the up axis, sample weights, a seed and a checkpoint
//! per epoch. Stages: [`data`] (load, split), [`normalise`], [`augment`], [`model`], [`loss`],
//! [`adam`], [`fit`] (the loop), [`export`].

pub mod adam;
pub mod augment;
pub mod context;
pub mod data;
pub mod export;
pub mod fit;
pub mod loss;
pub mod model;
pub mod normalise;

pub use data::Dataset;
pub use fit::{label_distribution_accuracy, train};
pub use loss::Loss;

use fit::Scaling;
use model::Network;
use std::path::PathBuf;
use svseg_core::model::ModelWeights;

/// Settings of one training run (the CLI's defaults are the paper's).
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Passes over the training split.
    pub epochs: usize,
    /// Records per optimiser step.
    pub batch: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Loss on the softmax output.
    pub loss: Loss,
    /// Each gradient element is clamped to `[−clip, clip]` (Keras' `clipvalue`, the paper's
    /// "clip value"), not the norm.
    pub clip: f64,
    /// Seeds the split, the initialisation, the shuffles and the rotations.
    pub seed: u64,
    /// Fraction of the records kept for validation.
    pub val_fraction: f64,
    /// Where `epoch-NN.svw` is written after each epoch, if anywhere.
    pub checkpoint_dir: Option<PathBuf>,
    /// Return the epoch with the best validation accuracy instead of the last one.
    pub keep_best: bool,
    /// Add the residual label path (`svseg_core::model::label_path`) with a trainable α.
    pub residual: bool,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            epochs: 10,
            batch: 16,
            lr: 1e-3,
            loss: Loss::Hinge,
            clip: 0.5,
            seed: 0,
            val_fraction: 0.1,
            checkpoint_dir: None,
            keep_best: false,
            residual: true,
        }
    }
}

/// Figures of one epoch.
#[derive(Clone, Debug, PartialEq)]
pub struct EpochReport {
    /// 1-based epoch.
    pub epoch: usize,
    /// Weighted mean training loss over the epoch's batches.
    pub train_loss: f32,
    /// Fraction of validation records whose argmax is the label (unweighted).
    pub validation_accuracy: f64,
    /// Training records per second in this epoch (forward, backward and update).
    pub samples_per_s: f64,
}

/// Receives progress; the CLI draws it, the library prints nothing.
pub trait Progress {
    /// After each optimiser step: epoch, batch `done` of `total`, that batch's loss.
    fn batch(&mut self, epoch: usize, done: usize, total: usize, loss: f32);
    /// After each epoch.
    fn epoch(&mut self, report: &EpochReport);
}

/// Ignores progress (tests).
pub struct Quiet;

impl Progress for Quiet {
    fn batch(&mut self, _: usize, _: usize, _: usize, _: f32) {}
    fn epoch(&mut self, _: &EpochReport) {}
}

/// The result of [`train`]: the weights the engine loads and what produced them.
#[derive(Debug)]
pub struct Trained {
    /// The trained model in the core's format (BN-free, displacement scale folded in).
    pub weights: ModelWeights,
    /// One report per epoch.
    pub epochs: Vec<EpochReport>,
    /// Indices of the validation records in the dataset.
    pub validation: Vec<usize>,
    network: Network,
    scaling: Scaling,
}
