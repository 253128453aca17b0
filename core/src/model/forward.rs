//! The batched forward pass (see [`super`] for the network).

use super::kernels::{check_len, Activation, PackedDense};
use super::{Model, Workspace};
use crate::error::{Error, Result};
use crate::Kernel;

/// Supervoxels per parallel task in the feature product.
const PRODUCT_GRAIN: usize = 16;

impl Model {
    /// Class probabilities for a batch of `n = probabilities.len() / M` supervoxels.
    ///
    /// `displacements_m` holds `n × K × 3` values (`centroid_0 − centroid_k`), `features`
    /// `n × K × F` raw (unnormalised) features, `probabilities` receives `n × M`. Makes no
    /// allocation; the result does not depend on the rayon thread count.
    pub fn forward(
        &self,
        ws: &mut Workspace,
        displacements_m: &[f32],
        features: &[f32],
        probabilities: &mut [f32],
    ) -> Result<()> {
        let n = self.check_batch(ws.max_batch, displacements_m, features, probabilities)?;
        let arch = &self.architecture;
        let (k, f, c) = (arch.k(), arch.features(), arch.weight_channels());
        let [wn_a, wn_b] = &mut ws.weight_net;
        let weights = chain(
            self.kernel,
            &self.weight_net,
            displacements_m,
            n * k,
            wn_a,
            wn_b,
        )?;
        let block = ws.block.get_mut(..n * f * c).unwrap_or_default();
        check_len("workspace block", n * f * c, block.len())?;
        self.combine(weights, features, block, n);

        let Some((classifier, hidden)) = self.mlp.split_last() else {
            return Err(Error::InvalidConfig("model has no MLP layer"));
        };
        let [mlp_a, mlp_b] = &mut ws.mlp;
        let h = chain(self.kernel, hidden, block, n, mlp_a, mlp_b)?;
        self.kernel
            .dense(classifier, Activation::Identity, h, probabilities, n)?;
        self.finish_probabilities(features, probabilities);
        Ok(())
    }

    /// The batch size `n` of a forward's buffers, checked against each other and against
    /// `max_batch`.
    pub(crate) fn check_batch(
        &self,
        max_batch: usize,
        displacements_m: &[f32],
        features: &[f32],
        probabilities: &[f32],
    ) -> Result<usize> {
        let arch = &self.architecture;
        let (k, f, m) = (arch.k(), arch.features(), arch.classes());
        let n = probabilities.len() / m;
        if n * m != probabilities.len() {
            let expected = (n + 1) * m;
            return Err(Error::BufferSize {
                buffer: "probabilities",
                expected,
                actual: probabilities.len(),
            });
        }
        if n > max_batch {
            return Err(Error::BatchTooLarge {
                batch: n,
                capacity: max_batch,
            });
        }
        exact("displacements", n * k * 3, displacements_m.len())?;
        exact("features", n * k * f, features.len())?;
        Ok(n)
    }

    /// Turns the classifier's logits into probabilities in place: the label path's residual
    /// (`features` are the batch's inputs), then a softmax per row.
    pub(crate) fn finish_probabilities(&self, features: &[f32], probabilities: &mut [f32]) {
        let arch = &self.architecture;
        let (k, f, m) = (arch.k(), arch.features(), arch.classes());
        self.label_path.add_residual(features, k, f, probabilities);
        probabilities.chunks_exact_mut(m).for_each(softmax);
    }

    /// `block_s = X_sᵀ · W_s` per supervoxel, with `X_s` normalised per channel on the fly.
    fn combine(&self, weights: &[f32], features: &[f32], block: &mut [f32], n: usize) {
        let arch = &self.architecture;
        let (k, f, c) = (arch.k(), arch.features(), arch.weight_channels());
        let block = &mut block[..n * f * c];
        crate::par::for_each_chunk(block, PRODUCT_GRAIN * f * c, 1, &|task, products| {
            let first = task * PRODUCT_GRAIN;
            for (s, dst) in (first..).zip(products.chunks_exact_mut(f * c)) {
                dst.fill(0.0);
                let x_s = features.get(s * k * f..(s + 1) * k * f).unwrap_or(&[]);
                let w_s = weights.get(s * k * c..(s + 1) * k * c).unwrap_or(&[]);
                for (x_k, w_k) in x_s.chunks_exact(f).zip(w_s.chunks_exact(c)) {
                    let channels = x_k.iter().zip(self.mean.iter().zip(&self.std));
                    for ((&x, (&mean, &std)), row) in channels.zip(dst.chunks_exact_mut(c)) {
                        let x = (x - mean) / std;
                        row.iter_mut().zip(w_k).for_each(|(o, &w)| *o += x * w);
                    }
                }
            }
        });
    }
}

/// Runs `layers` (all ReLU) from `input`, alternating between `a` and `b`; returns the output.
fn chain<'w>(
    kernel: Kernel,
    layers: &[PackedDense],
    input: &'w [f32],
    rows: usize,
    a: &'w mut [f32],
    b: &'w mut [f32],
) -> Result<&'w [f32]> {
    for (i, layer) in layers.iter().enumerate() {
        let (from, to): (&[f32], &mut [f32]) = match i {
            0 => (input, &mut *a),
            _ if i % 2 == 1 => (&*a, &mut *b),
            _ => (&*b, &mut *a),
        };
        kernel.dense(layer, Activation::Relu, from, to, rows)?;
    }
    let (a, b): (&'w [f32], &'w [f32]) = (a, b);
    Ok(match layers.len() {
        0 => input,
        l if l % 2 == 1 => a,
        _ => b,
    })
}

fn exact(buffer: &'static str, expected: usize, actual: usize) -> Result<()> {
    if expected == actual {
        Ok(())
    } else {
        Err(Error::BufferSize {
            buffer,
            expected,
            actual,
        })
    }
}

/// In-place softmax of one row, shifted by its maximum for range safety.
fn softmax(row: &mut [f32]) {
    let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for v in row.iter_mut() {
        *v = libm::expf(*v - max);
        sum += *v;
    }
    row.iter_mut().for_each(|v| *v /= sum);
}
