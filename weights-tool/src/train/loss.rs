//! Training losses on a batch, weighted by the samples' weights: `Σ wᵢ ℓᵢ / Σ wᵢ`.

use candle_core::{DType, Device, Tensor, D};

/// Which per-sample loss to minimise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Loss {
    /// The paper's categorical hinge on the softmax output, Keras' definition:
    /// `max(0, 1 + max_{j≠y} p_j − p_y)`.
    Hinge,
    /// Cross-entropy `−Σ_j t_j log p_j` with the target distribution `t`; the samples carry a
    /// hard label, so `t` is its one-hot vector.
    SoftCe,
}

/// The weighted mean loss of `logits` `(B, M)` against `labels` with `weights`.
pub fn weighted_loss(
    loss: Loss,
    logits: &Tensor,
    labels: &[u32],
    weights: &[f32],
) -> candle_core::Result<Tensor> {
    let (b, m) = logits.dims2()?;
    let labels_t = Tensor::from_slice(labels, b, &Device::Cpu)?;
    let target = candle_nn::encoding::one_hot(labels_t, m, 1f32, 0f32)?;
    let per_sample = match loss {
        Loss::Hinge => {
            let p = candle_nn::ops::softmax(logits, D::Minus1)?;
            let positive = (&p * &target)?.sum(D::Minus1)?;
            let negative = ((1.0 - &target)? * &p)?.max(D::Minus1)?;
            ((negative - positive)? + 1.0)?.relu()?
        }
        Loss::SoftCe => {
            let log_p = candle_nn::ops::log_softmax(logits, D::Minus1)?;
            (&log_p * &target)?.sum(D::Minus1)?.neg()?
        }
    };
    let w = Tensor::from_slice(weights, b, &Device::Cpu)?;
    let total_weight = f64::from(weights.iter().sum::<f32>()).max(1e-12);
    ((per_sample * w)?.sum_all()? / total_weight)?.to_dtype(DType::F32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loss_value(loss: Loss, logits: &[f32], labels: &[u32], weights: &[f32]) -> f32 {
        let t = Tensor::from_slice(logits, (labels.len(), 3), &Device::Cpu).unwrap();
        let l = weighted_loss(loss, &t, labels, weights).unwrap();
        l.to_scalar::<f32>().unwrap()
    }

    #[test]
    fn hinge_and_cross_entropy_match_hand_computed_values() {
        // logits ln(1), ln(2), ln(5) give p = [0.125, 0.25, 0.625].
        let logits = [0.0, 2f32.ln(), 5f32.ln()];
        // label 1: 1 + 0.625 − 0.25 = 1.375; label 2: max(0, 1 + 0.25 − 0.625) = 0.625.
        let hinge1 = loss_value(Loss::Hinge, &logits, &[1], &[1.0]);
        assert!((hinge1 - 1.375).abs() < 1e-6, "{hinge1}");
        let hinge2 = loss_value(Loss::Hinge, &logits, &[2], &[1.0]);
        assert!((hinge2 - 0.625).abs() < 1e-6, "{hinge2}");
        let ce = loss_value(Loss::SoftCe, &logits, &[0], &[1.0]);
        assert!((ce - 8f32.ln()).abs() < 1e-5, "{ce}");
        // Weighted mean of the two hinge values with weights 3 and 1.
        let both = [logits, logits].concat();
        let mixed = loss_value(Loss::Hinge, &both, &[1, 2], &[3.0, 1.0]);
        assert!(
            (mixed - (3.0 * 1.375 + 0.625) / 4.0).abs() < 1e-6,
            "{mixed}"
        );
    }
}
