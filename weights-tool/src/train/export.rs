//! Writes trained weights: the postcard weights file (what the engine loads) and a safetensors
//! `state_dict` with `convert.rs`'s tensor names. Every file goes to a temporary file in the
//! target's directory first and is renamed over the target only when complete.

use crate::error::{Result, ToolError};
use safetensors::tensor::TensorView;
use safetensors::Dtype;
use std::io::Write;
use std::path::{Path, PathBuf};
use svseg_core::model::format::{Dense, Precision};
use svseg_core::model::{LabelWeighting, ModelWeights};

/// BatchNorm ε assumed by `svseg-weights convert` (its default); the exported identity
/// BatchNorm stores `running_var = 1 − ε` so that convert folds it to exactly 1.
const CONVERT_BN_EPS: f64 = 1e-5;

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> ToolError + '_ {
    move |source| ToolError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` through `path`'s directory's `.NAME.partial` and a rename, so a
/// reader never sees a half-written file and a failure leaves any existing file unchanged.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
    let temp: PathBuf = path.with_file_name(format!(".{}.partial", name.unwrap_or_default()));
    let written = (|| {
        let mut file = std::fs::File::create(&temp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        std::fs::rename(&temp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&temp);
    }
    written.map_err(io_error(path))
}

/// Encodes `weights` (validated) and writes them atomically to `path`.
pub fn write_model(path: &Path, weights: &ModelWeights, precision: Precision) -> Result<usize> {
    let bytes = weights
        .to_bytes_with(precision)
        .map_err(|e| ToolError::Core {
            path: path.to_path_buf(),
            source: e.into(),
        })?;
    write_atomic(path, &bytes)?;
    Ok(bytes.len())
}

/// One named tensor: dtype, shape and little-endian bytes.
type Named = (String, Dtype, Vec<usize>, Vec<u8>);

fn f32s(name: String, shape: Vec<usize>, values: impl Iterator<Item = f32>) -> Named {
    let bytes = values.flat_map(f32::to_le_bytes).collect();
    (name, Dtype::F32, shape, bytes)
}

fn f64s(name: String, shape: Vec<usize>, values: impl Iterator<Item = f64>) -> Named {
    let bytes = values.flat_map(f64::to_le_bytes).collect();
    (name, Dtype::F64, shape, bytes)
}

/// `prefix.weight` as PyTorch's `(outputs, inputs)` and `prefix.bias`.
fn linear(out: &mut Vec<Named>, prefix: &str, layer: &Dense) {
    let outputs = layer.bias.len();
    let inputs = layer.weight.len() / outputs.max(1);
    let transposed =
        (0..outputs * inputs).map(|j| layer.weight[(j % inputs) * outputs + j / inputs]);
    out.push(f32s(
        format!("{prefix}.weight"),
        vec![outputs, inputs],
        transposed,
    ));
    out.push(f32s(
        format!("{prefix}.bias"),
        vec![outputs],
        layer.bias.iter().copied(),
    ));
}

/// A layer with an identity BatchNorm, as `reference/svconv.py`'s `DenseBnRelu` names it.
fn dense_bn(out: &mut Vec<Named>, prefix: &str, layer: &Dense) {
    linear(out, &format!("{prefix}.linear"), layer);
    let n = layer.bias.len();
    let constant = |name: &str, v: f64| {
        f64s(
            format!("{prefix}.bn.{name}"),
            vec![n],
            std::iter::repeat_n(v, n),
        )
    };
    out.push(constant("weight", 1.0));
    out.push(constant("bias", 0.0));
    out.push(constant("running_mean", 0.0));
    out.push(constant("running_var", 1.0 - CONVERT_BN_EPS));
}

/// Writes `weights` as a safetensors `state_dict` of `reference/svconv.py` (BatchNorm as the
/// identity) that `svseg-weights convert` turns back into the same weights.
pub fn write_safetensors(path: &Path, weights: &ModelWeights) -> Result<()> {
    let mut named = Vec::new();
    for (i, layer) in weights.layers.weight_net.iter().enumerate() {
        dense_bn(&mut named, &format!("weight_net.{i}"), layer);
    }
    if let Some((classifier, hidden)) = weights.layers.mlp.split_last() {
        for (i, layer) in hidden.iter().enumerate() {
            dense_bn(&mut named, &format!("mlp.{i}"), layer);
        }
        linear(&mut named, "classifier", classifier);
    }
    let norm = &weights.normalisation;
    let f = norm.mean.len();
    named.push(f32s(
        "feature_mean".into(),
        vec![f],
        norm.mean.iter().copied(),
    ));
    named.push(f32s(
        "feature_std".into(),
        vec![f],
        norm.std.iter().copied(),
    ));
    let class_map = weights
        .class_map_nyu40
        .iter()
        .flat_map(|&c| i64::from(c).to_le_bytes());
    let m = weights.class_map_nyu40.len();
    named.push((
        "class_map_nyu40".into(),
        Dtype::I64,
        vec![m],
        class_map.collect(),
    ));
    let k = i64::from(weights.architecture.k_neighbours)
        .to_le_bytes()
        .to_vec();
    named.push(("k_neighbours".into(), Dtype::I64, vec![1], k));
    let path_settings = &weights.label_path;
    named.push(f32s(
        "label_residual_alpha".into(),
        vec![1],
        std::iter::once(path_settings.residual_alpha),
    ));
    let weighting: i64 = match path_settings.weighting {
        LabelWeighting::VoxelCount => 0,
        LabelWeighting::FusionWeight => 1,
        LabelWeighting::Posterior => 2,
    };
    let weighting = weighting.to_le_bytes().to_vec();
    named.push(("label_weighting".into(), Dtype::I64, vec![1], weighting));
    let safetensors_error = |e: safetensors::SafeTensorError| ToolError::Safetensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let views = named
        .iter()
        .map(|(name, dtype, shape, bytes)| {
            Ok((
                name.as_str(),
                TensorView::new(*dtype, shape.clone(), bytes)?,
            ))
        })
        .collect::<std::result::Result<Vec<_>, safetensors::SafeTensorError>>()
        .map_err(safetensors_error)?;
    let bytes = safetensors::tensor::serialize(views, None).map_err(safetensors_error)?;
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_writes_replace_whole_files_and_leave_no_partial() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.svw");
        std::fs::write(&path, b"a much longer previous model").unwrap();
        write_atomic(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        // A target inside a missing directory fails without creating anything.
        let missing = dir.path().join("no/such/m.svw");
        assert!(
            matches!(write_atomic(&missing, b"x"), Err(ToolError::Io { path, .. }) if path == missing)
        );
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
