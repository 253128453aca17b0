//! Named tensors read from safetensors (PyTorch `safetensors.torch.save_file`) or `.npz`
//! (`numpy.savez`), widened to `f64` so BatchNorm folding loses nothing.

use crate::error::{Result, ToolError};
use safetensors::{Dtype, SafeTensors};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One tensor: C-order values and shape.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    /// Dimensions, outermost first (empty for a scalar).
    pub shape: Vec<usize>,
    /// Values in C order.
    pub values: Vec<f64>,
}

/// All tensors of one file, by name, with the file's path for error messages.
#[derive(Clone, Debug)]
pub struct TensorMap {
    /// The file they came from.
    pub path: PathBuf,
    /// Tensors by name.
    pub tensors: BTreeMap<String, Tensor>,
}

impl TensorMap {
    /// The tensor `name`, or an error naming the file.
    pub fn get(&self, name: &str) -> Result<&Tensor> {
        self.tensors
            .get(name)
            .ok_or_else(|| self.error(name, "missing"))
    }

    /// An error about tensor `name` of this file.
    pub fn error(&self, name: &str, problem: impl Into<String>) -> ToolError {
        ToolError::Tensor {
            path: self.path.clone(),
            name: name.to_string(),
            problem: problem.into(),
        }
    }
}

/// Reads a `.safetensors` or `.npz` file, chosen by extension.
pub fn read_tensors(path: &Path) -> Result<TensorMap> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("safetensors") => read_safetensors(path),
        Some("npz") => read_npz(path),
        _ => Err(ToolError::UnknownFormat(path.to_path_buf())),
    }
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> ToolError + '_ {
    move |source| ToolError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Reads every tensor of a safetensors file (f32, f64, i64, i32).
pub fn read_safetensors(path: &Path) -> Result<TensorMap> {
    let bytes = std::fs::read(path).map_err(io_error(path))?;
    let file = SafeTensors::deserialize(&bytes).map_err(|e| ToolError::Safetensors {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut map = TensorMap {
        path: path.to_path_buf(),
        tensors: BTreeMap::new(),
    };
    for (name, view) in file.iter() {
        let data = view.data();
        let values: Vec<f64> = match view.dtype() {
            Dtype::F32 => le::<4>(data)
                .map(|b| f32::from_le_bytes(b) as f64)
                .collect(),
            Dtype::F64 => le::<8>(data).map(f64::from_le_bytes).collect(),
            Dtype::I64 => le::<8>(data)
                .map(|b| i64::from_le_bytes(b) as f64)
                .collect(),
            Dtype::I32 => le::<4>(data)
                .map(|b| i32::from_le_bytes(b) as f64)
                .collect(),
            other => return Err(map.error(name, format!("unsupported dtype {other:?}"))),
        };
        let shape = view.shape().to_vec();
        map.tensors
            .insert(name.to_string(), Tensor { shape, values });
    }
    Ok(map)
}

fn le<const N: usize>(data: &[u8]) -> impl Iterator<Item = [u8; N]> + '_ {
    data.chunks_exact(N).map(|c| c.try_into().unwrap_or([0; N]))
}

/// Reads every array of a `.npz` archive (C order; f32, f64, i64, i32).
pub fn read_npz(path: &Path) -> Result<TensorMap> {
    let mut archive = npyz::npz::NpzArchive::open(path).map_err(io_error(path))?;
    let names: Vec<String> = archive.array_names().map(str::to_string).collect();
    let mut map = TensorMap {
        path: path.to_path_buf(),
        tensors: BTreeMap::new(),
    };
    for name in names {
        let npy = archive
            .by_name(&name)
            .map_err(io_error(path))?
            .ok_or_else(|| map.error(&name, "listed but not readable"))?;
        if npy.order() == npyz::Order::Fortran {
            return Err(map.error(&name, "Fortran order is not supported"));
        }
        let shape = npy.shape().iter().map(|&d| d as usize).collect();
        let values = npz_values(npy).map_err(|e| map.error(&name, e.to_string()))?;
        map.tensors.insert(name, Tensor { shape, values });
    }
    Ok(map)
}

fn npz_values<R: std::io::Read>(npy: npyz::NpyFile<R>) -> std::io::Result<Vec<f64>> {
    let npy = match npy.try_data::<f32>() {
        Ok(r) => return r.map(|v| v.map(f64::from)).collect(),
        Err(npy) => npy,
    };
    let npy = match npy.try_data::<f64>() {
        Ok(r) => return r.collect(),
        Err(npy) => npy,
    };
    let npy = match npy.try_data::<i64>() {
        Ok(r) => return r.map(|v| v.map(|x| x as f64)).collect(),
        Err(npy) => npy,
    };
    npy.data::<i32>()
        .map_err(std::io::Error::other)?
        .map(|v| v.map(f64::from))
        .collect()
}
