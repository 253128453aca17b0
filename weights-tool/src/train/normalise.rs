//! Input scaling measured on the training split: per-channel feature mean/std (stored in the
//! weights header, applied by the engine's forward) and one displacement scale (folded into the
//! first weight-net layer at export, so the engine still takes displacements in metres).

use super::data::Dataset;
use svseg_core::model::format::Normalisation;

/// Below this a channel counts as constant and gets std 1 (e.g. a class never in the labels).
const MIN_STD: f64 = 1e-6;

/// Mean and std per feature channel over every neighbour of the `indices` records, in f64.
pub fn feature_normalisation(dataset: &Dataset, indices: &[usize]) -> Normalisation {
    let f = dataset.header.features();
    let per_record = dataset.header.feature_len();
    let (mut sum, mut sum_sq) = (vec![0.0f64; f], vec![0.0f64; f]);
    let mut rows = 0usize;
    for &i in indices {
        let record = dataset.features.get(i * per_record..(i + 1) * per_record);
        for row in record.unwrap_or(&[]).chunks_exact(f) {
            for ((s, q), &v) in sum.iter_mut().zip(&mut sum_sq).zip(row) {
                *s += f64::from(v);
                *q += f64::from(v) * f64::from(v);
            }
            rows += 1;
        }
    }
    let n = rows.max(1) as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let std = sum_sq.iter().zip(&mean).map(|(q, m)| {
        let std = (q / n - m * m).max(0.0).sqrt();
        if std < MIN_STD {
            1.0
        } else {
            std as f32
        }
    });
    Normalisation {
        mean: mean.iter().map(|&m| m as f32).collect(),
        std: std.collect(),
    }
}

/// Root mean square of the displacement components of the `indices` records (1 if all zero).
///
/// A stand-in for the BatchNorm after the paper's first weight-net layer: displacements are in
/// the order of the supervoxel size (centimetres), so the trainer divides them by this scale.
pub fn displacement_scale_m(dataset: &Dataset, indices: &[usize]) -> f32 {
    let per_record = dataset.header.displacement_len();
    let (mut sum_sq, mut count) = (0.0f64, 0usize);
    for &i in indices {
        let record = dataset
            .displacements_m
            .get(i * per_record..(i + 1) * per_record);
        for &v in record.unwrap_or(&[]) {
            sum_sq += f64::from(v) * f64::from(v);
            count += 1;
        }
    }
    let rms = (sum_sq / count.max(1) as f64).sqrt();
    if rms < MIN_STD {
        1.0
    } else {
        rms as f32
    }
}
