//! `state_dict` → [`ModelWeights`]: BatchNorm (eval mode) folded into each linear layer, weights
//! transposed to the core's `inputs × outputs` layout. Folding, per output `o`:
//! `s = γ_o / sqrt(var_o + ε)`, `W'_o = s · W_o`, `b'_o = s · (b_o − mean_o) + β_o`, in `f64`.
//! The optional scalars `label_residual_alpha` and `label_weighting` (0 voxel count, 1 fusion
//! weight, 2 posterior) give the label path; without them the model is the paper's (no residual, counts).

use crate::error::{Result, ToolError};
use crate::tensors::{Tensor, TensorMap};
use svseg_core::model::format::{Dense, Layers, Normalisation};
use svseg_core::model::{Architecture, LabelPath, LabelWeighting, ModelWeights};
use svseg_core::segment::crf::CrfParams;

/// Settings that are not in the `state_dict`.
#[derive(Clone, Copy, Debug)]
pub struct ConvertOptions {
    /// BatchNorm ε (PyTorch's default 1e-5).
    pub bn_eps: f64,
    /// CRF parameters to store in the file.
    pub crf: CrfParams,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        Self {
            bn_eps: 1e-5,
            crf: CrfParams::default(),
        }
    }
}

/// A linear weight `(outputs, inputs)`; 1×1 convolution shapes `(o, i, 1)` / `(o, i, 1, 1)`
/// are accepted as the same thing.
fn linear_shape(map: &TensorMap, name: &str, t: &Tensor) -> Result<(usize, usize)> {
    match t.shape.as_slice() {
        [o, i] | [o, i, 1] | [o, i, 1, 1] => Ok((*o, *i)),
        s => Err(map.error(name, format!("shape {s:?} is not (outputs, inputs)"))),
    }
}

fn vector<'m>(map: &'m TensorMap, name: &str, len: usize) -> Result<&'m [f64]> {
    let t = map.get(name)?;
    if t.values.len() != len {
        let problem = format!("{} values, expected {len}", t.values.len());
        return Err(map.error(name, problem));
    }
    Ok(&t.values)
}

/// One layer `prefix.linear` (+ `prefix.bn` when `bn`), folded; returns (inputs, outputs, layer).
fn fold(map: &TensorMap, prefix: &str, bn: bool, eps: f64) -> Result<(usize, usize, Dense)> {
    let linear = if bn {
        format!("{prefix}.linear")
    } else {
        prefix.to_string()
    };
    let w_name = format!("{linear}.weight");
    let w = map.get(&w_name)?;
    let (outputs, inputs) = linear_shape(map, &w_name, w)?;
    let b = vector(map, &format!("{linear}.bias"), outputs)?;
    let mut scale = vec![1.0; outputs];
    let mut shift = b.to_vec();
    if bn {
        let bn_vec = |n: &str| vector(map, &format!("{prefix}.bn.{n}"), outputs);
        let (gamma, beta) = (bn_vec("weight")?, bn_vec("bias")?);
        let (mean, var) = (bn_vec("running_mean")?, bn_vec("running_var")?);
        for o in 0..outputs {
            scale[o] = gamma[o] / (var[o] + eps).sqrt();
            shift[o] = scale[o] * (b[o] - mean[o]) + beta[o];
        }
    }
    let mut weight = vec![0.0f32; inputs * outputs];
    for (o, row) in w.values.chunks_exact(inputs.max(1)).enumerate() {
        for (i, &v) in row.iter().enumerate() {
            weight[i * outputs + o] = (v * scale[o]) as f32;
        }
    }
    let bias = shift.iter().map(|&v| v as f32).collect();
    Ok((inputs, outputs, Dense { weight, bias }))
}

/// The folded layers `prefix.0`, `prefix.1`, … (as many as exist) and their width chain.
fn stage(map: &TensorMap, prefix: &str, eps: f64) -> Result<(Vec<u32>, Vec<Dense>)> {
    let (mut widths, mut layers) = (Vec::new(), Vec::new());
    for i in 0.. {
        let p = format!("{prefix}.{i}");
        if !map.tensors.contains_key(&format!("{p}.linear.weight")) {
            break;
        }
        let (inputs, outputs, dense) = fold(map, &p, true, eps)?;
        if widths.is_empty() {
            widths.push(inputs as u32);
        }
        widths.push(outputs as u32);
        layers.push(dense);
    }
    if layers.is_empty() {
        return Err(map.error(&format!("{prefix}.0.linear.weight"), "missing"));
    }
    Ok((widths, layers))
}

fn core_error(map: &TensorMap, source: svseg_core::Error) -> ToolError {
    ToolError::Core {
        path: map.path.clone(),
        source,
    }
}

/// Builds validated svseg weights from a `state_dict` of `reference/svconv.py`.
pub fn convert_state_dict(map: &TensorMap, options: &ConvertOptions) -> Result<ModelWeights> {
    let eps = options.bn_eps;
    let (weight_net_widths, weight_net) = stage(map, "weight_net", eps)?;
    let (mut mlp_widths, mut mlp) = stage(map, "mlp", eps)?;
    let (_, classes, classifier) = fold(map, "classifier", false, eps)?;
    mlp_widths.push(classes as u32);
    mlp.push(classifier);
    let k = map
        .get("k_neighbours")?
        .values
        .first()
        .copied()
        .unwrap_or(0.0);
    let features = 9 + classes;
    let class_map = vector(map, "class_map_nyu40", classes)?;
    if class_map.iter().any(|&c| !(0.0..=255.0).contains(&c)) {
        return Err(map.error("class_map_nyu40", "ids must be 0..=255"));
    }
    let weights = ModelWeights {
        architecture: Architecture {
            k_neighbours: k as u32,
            classes: classes as u32,
            weight_net_widths,
            mlp_widths,
        },
        class_map_nyu40: class_map.iter().map(|&c| c as u8).collect(),
        normalisation: Normalisation {
            mean: to_f32(vector(map, "feature_mean", features)?),
            std: to_f32(vector(map, "feature_std", features)?),
        },
        crf: options.crf,
        label_path: label_path(map)?,
        layers: Layers { weight_net, mlp },
    };
    weights
        .validate()
        .map_err(|e| core_error(map, svseg_core::Error::Weights(e)))?;
    Ok(weights)
}

/// The label path from the optional scalars, the paper's network where they are absent.
fn label_path(map: &TensorMap) -> Result<LabelPath> {
    let mut path = LabelPath::default();
    if map.tensors.contains_key("label_residual_alpha") {
        path.residual_alpha = vector(map, "label_residual_alpha", 1)?[0] as f32;
    }
    if map.tensors.contains_key("label_weighting") {
        path.weighting = match vector(map, "label_weighting", 1)?[0] {
            0.0 => LabelWeighting::VoxelCount,
            1.0 => LabelWeighting::FusionWeight,
            2.0 => LabelWeighting::Posterior,
            _ => return Err(map.error("label_weighting", "must be 0, 1 or 2")),
        };
    }
    Ok(path)
}

fn to_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn batchnorm_folds_to_hand_computed_values() {
        let t = |shape: Vec<usize>, values: Vec<f64>| Tensor { shape, values };
        let mut tensors = BTreeMap::new();
        // Linear 2 -> 1: w = [2, -1], b = 0.5; BN γ = 3, β = 0.25, mean = 1.5, var = 3.99.
        tensors.insert("l.linear.weight".into(), t(vec![1, 2], vec![2.0, -1.0]));
        tensors.insert("l.linear.bias".into(), t(vec![1], vec![0.5]));
        tensors.insert("l.bn.weight".into(), t(vec![1], vec![3.0]));
        tensors.insert("l.bn.bias".into(), t(vec![1], vec![0.25]));
        tensors.insert("l.bn.running_mean".into(), t(vec![1], vec![1.5]));
        tensors.insert("l.bn.running_var".into(), t(vec![1], vec![3.99]));
        let map = TensorMap {
            path: "mem".into(),
            tensors,
        };
        let (inputs, outputs, dense) = fold(&map, "l", true, 0.01).unwrap();
        assert_eq!((inputs, outputs), (2, 1));
        // s = 3 / sqrt(4) = 1.5; W' = [3, -1.5]; b' = 1.5 · (0.5 − 1.5) + 0.25 = −1.25.
        assert_eq!(dense.weight, [3.0, -1.5]);
        assert_eq!(dense.bias, [-1.25]);
    }
}
