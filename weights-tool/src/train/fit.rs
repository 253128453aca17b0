//! The training loop: Adam, per-element gradient clipping, rotation augmentation, validation
//! accuracy and a checkpoint per epoch.

use super::adam::Adam;
use super::augment::{assemble, Batch};
use super::data::{split, Dataset};
use super::loss::weighted_loss;
use super::model::Network;
use super::normalise::{displacement_scale_m, feature_normalisation};
use super::{EpochReport, Progress, TrainOptions, Trained};
use crate::error::{Result, ToolError};
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::time::Instant;
use svseg_core::model::format::Normalisation;
use svseg_core::model::format::Precision;
use svseg_core::model::{Architecture, LabelPath, ModelWeights};
use svseg_core::segment::commit::argmax;
use svseg_core::segment::crf::CrfParams;

/// Seed streams of the initialisation and of the shuffles and rotations.
const INIT_STREAM: u64 = 0x1a17_0000_0000_0002;
const EPOCH_STREAM: u64 = 0xe90c_0000_0000_0003;
/// Records per forward when evaluating.
const EVAL_BATCH: usize = 256;

/// The scaling of the inputs, fixed on the training split.
#[derive(Debug)]
pub(super) struct Scaling {
    pub normalisation: Normalisation,
    pub displacement_scale_m: f32,
}

/// Trains `architecture` on `dataset` (its K and M must match the samples header).
pub fn train(
    dataset: &Dataset,
    architecture: &Architecture,
    options: &TrainOptions,
    progress: &mut dyn Progress,
) -> Result<Trained> {
    let invalid = |what: &str| Err(ToolError::InvalidTraining(what.to_string()));
    if options.batch == 0 || options.epochs == 0 || options.clip.is_nan() || options.clip <= 0.0 {
        return invalid("--batch and --epochs must be positive and --clip above 0");
    }
    let in_samples = |source| ToolError::Samples {
        path: "samples header".into(),
        source,
    };
    dataset
        .header
        .check_architecture(architecture)
        .map_err(in_samples)?;
    architecture
        .validate()
        .map_err(|e| ToolError::InvalidTraining(e.to_string()))?;
    let (training, validation) = split(dataset.len(), options.val_fraction, options.seed);
    if training.is_empty() {
        return invalid("the training split is empty");
    }
    let scaling = Scaling {
        normalisation: feature_normalisation(dataset, &training),
        displacement_scale_m: displacement_scale_m(dataset, &training),
    };
    let network = Network::new(
        architecture,
        options.residual,
        &mut StdRng::seed_from_u64(options.seed ^ INIT_STREAM),
    )?;
    let mut adam = Adam::new(&network.variables(), options.lr, options.clip)?;
    let mut rng = StdRng::seed_from_u64(options.seed ^ EPOCH_STREAM);
    let (mut batch, mut epochs) = (Batch::default(), Vec::new());
    let batches = training.len().div_ceil(options.batch);
    let mut trained = Trained::new(network, scaling, validation, dataset, architecture)?;
    let mut best: Option<(f64, svseg_core::model::format::Layers, f32)> = None;
    for epoch in 1..=options.epochs {
        let start = Instant::now();
        let mut order = training.clone();
        order.shuffle(&mut rng);
        let (mut loss_sum, mut weight_sum) = (0.0f64, 0.0f64);
        for (i, indices) in order.chunks(options.batch).enumerate() {
            let s = &trained.scaling;
            assemble(
                dataset,
                indices,
                &s.normalisation,
                s.displacement_scale_m,
                Some(&mut rng),
                &mut batch,
            );
            let logits = trained.network.logits(
                &batch.displacements,
                &batch.features,
                &batch.log_prior,
                indices.len(),
            )?;
            let loss = weighted_loss(options.loss, &logits, &batch.labels, &batch.weights)?;
            let value = loss.to_scalar::<f32>()?;
            if !value.is_finite() {
                return Err(ToolError::InvalidTraining(format!(
                    "loss is {value} in epoch {epoch}"
                )));
            }
            let grads = loss.backward()?;
            adam.step(&grads)?;
            let w = f64::from(batch.weights.iter().sum::<f32>());
            loss_sum += f64::from(value) * w;
            weight_sum += w;
            progress.batch(epoch, i + 1, batches, value);
        }
        let seconds = start.elapsed().as_secs_f64();
        let (validation_accuracy, _) = trained.evaluate(dataset)?;
        trained.weights.layers = trained
            .network
            .to_layers(trained.scaling.displacement_scale_m)?;
        trained.weights.label_path.residual_alpha = trained.network.residual_alpha()?;
        if options.keep_best && best.as_ref().is_none_or(|(a, ..)| validation_accuracy > *a) {
            let alpha = trained.weights.label_path.residual_alpha;
            best = Some((validation_accuracy, trained.weights.layers.clone(), alpha));
        }
        if let Some(dir) = &options.checkpoint_dir {
            let path = dir.join(format!("epoch-{epoch:02}.svw"));
            super::export::write_model(&path, &trained.weights, Precision::F32)?;
        }
        let report = EpochReport {
            epoch,
            train_loss: (loss_sum / weight_sum.max(1e-12)) as f32,
            validation_accuracy,
            samples_per_s: training.len() as f64 / seconds.max(1e-9),
        };
        progress.epoch(&report);
        epochs.push(report);
    }
    trained.epochs = epochs;
    if let Some((_, layers, alpha)) = best {
        trained.weights.layers = layers;
        trained.weights.label_path.residual_alpha = alpha;
    }
    Ok(trained)
}

impl Trained {
    fn new(
        network: Network,
        scaling: Scaling,
        validation: Vec<usize>,
        dataset: &Dataset,
        arch: &Architecture,
    ) -> Result<Self> {
        let weights = ModelWeights {
            architecture: arch.clone(),
            class_map_nyu40: dataset.header.class_map_nyu40.clone(),
            normalisation: scaling.normalisation.clone(),
            crf: CrfParams::default(),
            label_path: LabelPath {
                weighting: dataset.header.label_weighting,
                residual_alpha: network.residual_alpha()?,
            },
            layers: network.to_layers(scaling.displacement_scale_m)?,
        };
        Ok(Self {
            weights,
            epochs: Vec::new(),
            validation,
            network,
            scaling,
        })
    }

    /// The trainer's probabilities (`n × M`) for the records `indices` of `dataset`.
    pub fn probabilities(&self, dataset: &Dataset, indices: &[usize]) -> Result<Vec<f32>> {
        let mut batch = Batch::default();
        let mut out = Vec::with_capacity(indices.len() * dataset.header.classes as usize);
        for chunk in indices.chunks(EVAL_BATCH) {
            let s = &self.scaling;
            assemble(
                dataset,
                chunk,
                &s.normalisation,
                s.displacement_scale_m,
                None,
                &mut batch,
            );
            out.extend(self.network.probabilities(
                &batch.displacements,
                &batch.features,
                &batch.log_prior,
                chunk.len(),
            )?);
        }
        Ok(out)
    }

    /// Validation accuracy (fraction of records whose argmax is the label) and probabilities.
    pub fn evaluate(&self, dataset: &Dataset) -> Result<(f64, Vec<f32>)> {
        let p = self.probabilities(dataset, &self.validation)?;
        let m = dataset.header.classes as usize;
        let hits = p
            .chunks_exact(m)
            .zip(&self.validation)
            .filter(|(row, &i)| argmax(row) == usize::from(dataset.labels[i]));
        Ok((hits.count() as f64 / self.validation.len().max(1) as f64, p))
    }
}

/// Accuracy of the argmax of each record's own label distribution (neighbour 0's last M
/// feature channels): the `maxpool` mode's answer, the baseline a trained model must beat.
pub fn label_distribution_accuracy(dataset: &Dataset, indices: &[usize]) -> f64 {
    let (per_record, m) = (
        dataset.header.feature_len(),
        dataset.header.classes as usize,
    );
    let geometry = dataset.header.features() - m;
    let hits = indices.iter().filter(|&&i| {
        let start = i * per_record + geometry;
        let distribution = dataset.features.get(start..start + m).unwrap_or(&[]);
        argmax(distribution) == usize::from(dataset.labels[i])
    });
    hits.count() as f64 / indices.len().max(1) as f64
}
