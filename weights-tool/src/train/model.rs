//! The Supervoxel-CNN as candle variables: exactly the layers of a core [`Architecture`].
//!
//! Simplification of the paper: no BatchNorm. Inputs are standardised instead (features per
//! channel, displacements by one scale folded into the first layer at export), which keeps the
//! exported model a plain chain of dense layers that the engine's forward runs unchanged.
//!
//! With the residual label path (`svseg_core::model::label_path`) the logits get
//! `α · ln(P_0 + ε)` added, α one trainable scalar started at 1; the zero classifier then
//! starts the network at its label input.

use candle_core::{DType, Device, Tensor, Var, D};
use rand::rngs::StdRng;
use rand::Rng;
use svseg_core::model::format::{Dense, Layers};
use svseg_core::model::Architecture;

/// One dense layer stored `inputs × outputs` like the core's, so export is a copy.
#[derive(Debug)]
pub struct Linear {
    /// `(inputs, outputs)`.
    pub weight: Var,
    /// `(outputs,)`.
    pub bias: Var,
}

impl Linear {
    /// He-uniform weights (bound `sqrt(6 / inputs)`, suited to the ReLU that follows) and zero
    /// bias, drawn from `rng` so a seed fixes the initialisation.
    fn new(inputs: usize, outputs: usize, rng: &mut StdRng) -> candle_core::Result<Self> {
        let bound = (6.0 / inputs as f32).sqrt();
        Self::uniform(inputs, outputs, bound, rng)
    }

    /// Weights uniform in `[−bound, bound)` (all zero for bound 0), zero bias.
    fn uniform(
        inputs: usize,
        outputs: usize,
        bound: f32,
        rng: &mut StdRng,
    ) -> candle_core::Result<Self> {
        let mut draw = |_| {
            if bound > 0.0 {
                rng.random_range(-bound..bound)
            } else {
                0.0
            }
        };
        let values = (0..inputs * outputs).map(&mut draw);
        let weight = Var::from_vec(values.collect(), (inputs, outputs), &Device::Cpu)?;
        let bias = Var::zeros(outputs, DType::F32, &Device::Cpu)?;
        Ok(Self { weight, bias })
    }

    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.matmul(self.weight.as_tensor())?
            .broadcast_add(self.bias.as_tensor())
    }

    fn to_dense(&self, input_scale: f32) -> candle_core::Result<Dense> {
        let weight = self.weight.as_tensor().flatten_all()?.to_vec1::<f32>()?;
        Ok(Dense {
            weight: weight.iter().map(|w| w / input_scale).collect(),
            bias: self.bias.as_tensor().to_vec1()?,
        })
    }
}

/// Weight net, product and MLP with trainable variables.
#[derive(Debug)]
pub struct Network {
    architecture: Architecture,
    weight_net: Vec<Linear>,
    mlp: Vec<Linear>,
    /// α of the residual label path, `(1,)`; `None` without it.
    residual_alpha: Option<Var>,
}

fn layers(widths: &[u32], rng: &mut StdRng) -> candle_core::Result<Vec<Linear>> {
    let pairs = widths.windows(2);
    pairs
        .map(|p| Linear::new(p[0] as usize, p[1] as usize, rng))
        .collect()
}

/// The MLP's hidden layers He-initialised and its classifier zero, so the first softmax is
/// uniform: without BatchNorm the hidden activations are large enough that a random
/// classifier saturates the softmax, where the hinge loss has no gradient (measured on 4000
/// samples, K = 10, M = 20, one epoch of hinge loss: 16 % validation accuracy with a random
/// classifier, 89 % with this one).
fn mlp_layers(widths: &[u32], rng: &mut StdRng) -> candle_core::Result<Vec<Linear>> {
    let mut layers = layers(
        widths.get(..widths.len().saturating_sub(1)).unwrap_or(&[]),
        rng,
    )?;
    if let [.., inputs, outputs] = widths {
        layers.push(Linear::uniform(
            *inputs as usize,
            *outputs as usize,
            0.0,
            rng,
        )?);
    }
    Ok(layers)
}

impl Network {
    /// A freshly initialised network of `architecture`, with the residual label path if
    /// `residual`.
    pub fn new(
        architecture: &Architecture,
        residual: bool,
        rng: &mut StdRng,
    ) -> candle_core::Result<Self> {
        let alpha = residual
            .then(|| Var::from_vec(vec![1.0f32], 1, &Device::Cpu))
            .transpose()?;
        Ok(Self {
            weight_net: layers(&architecture.weight_net_widths, rng)?,
            mlp: mlp_layers(&architecture.mlp_widths, rng)?,
            architecture: architecture.clone(),
            residual_alpha: alpha,
        })
    }

    /// Every trainable variable, in forward order (α last).
    pub fn variables(&self) -> Vec<Var> {
        let all = self.weight_net.iter().chain(&self.mlp);
        let layers = all.flat_map(|l| [l.weight.clone(), l.bias.clone()]);
        layers.chain(self.residual_alpha.clone()).collect()
    }

    /// α of the residual label path as exported (clamped at 0), 0 without it.
    pub fn residual_alpha(&self) -> candle_core::Result<f32> {
        match &self.residual_alpha {
            Some(a) => Ok(a.as_tensor().to_vec1::<f32>()?[0].max(0.0)),
            None => Ok(0.0),
        }
    }

    /// Class logits `(B, M)` from scaled displacements `(B·K·3)`, normalised features
    /// `(B·K·F)` and `ln(P_0 + ε)` `(B·M)` of `b` supervoxels; the engine's forward is
    /// `softmax` of this.
    pub fn logits(
        &self,
        displacements: &[f32],
        features: &[f32],
        log_prior: &[f32],
        b: usize,
    ) -> candle_core::Result<Tensor> {
        let arch = &self.architecture;
        let (k, f, c) = (arch.k(), arch.features(), arch.weight_channels());
        let mut w = Tensor::from_slice(displacements, (b * k, 3), &Device::Cpu)?;
        for layer in &self.weight_net {
            w = layer.forward(&w)?.relu()?;
        }
        let w = w.reshape((b, k, c))?;
        let x = Tensor::from_slice(features, (b, k, f), &Device::Cpu)?;
        // X_sᵀ · W_s per supervoxel, flattened f·C + c as in the core.
        let block = x.transpose(1, 2)?.contiguous()?.matmul(&w)?;
        let mut h = block.reshape((b, f * c))?;
        let last = self.mlp.len().saturating_sub(1);
        for (i, layer) in self.mlp.iter().enumerate() {
            h = layer.forward(&h)?;
            if i < last {
                h = h.relu()?;
            }
        }
        match &self.residual_alpha {
            Some(alpha) => {
                let prior = Tensor::from_slice(log_prior, (b, arch.classes()), &Device::Cpu)?;
                h + prior.broadcast_mul(alpha.as_tensor())?
            }
            None => Ok(h),
        }
    }

    /// Class probabilities `(B, M)` as a flat vector.
    pub fn probabilities(
        &self,
        displacements: &[f32],
        features: &[f32],
        log_prior: &[f32],
        b: usize,
    ) -> candle_core::Result<Vec<f32>> {
        let logits = self.logits(displacements, features, log_prior, b)?;
        candle_nn::ops::softmax(&logits, D::Minus1)?
            .flatten_all()?
            .to_vec1()
    }

    /// The layers in the core's layout; the first weight-net layer absorbs the displacement
    /// scale so the engine feeds displacements in metres.
    pub fn to_layers(&self, displacement_scale_m: f32) -> candle_core::Result<Layers> {
        let scale = |i: usize| if i == 0 { displacement_scale_m } else { 1.0 };
        let weight_net = self.weight_net.iter().enumerate();
        Ok(Layers {
            weight_net: weight_net
                .map(|(i, l)| l.to_dense(scale(i)))
                .collect::<candle_core::Result<_>>()?,
            mlp: self
                .mlp
                .iter()
                .map(|l| l.to_dense(1.0))
                .collect::<candle_core::Result<_>>()?,
        })
    }
}
