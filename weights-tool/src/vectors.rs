//! Stored test vectors (`displacements`, `features`, `probabilities` in one `.npz`, written by
//! `reference/numpy_forward.py`) and the comparison of a model's forward against them.

use crate::error::{Result, ToolError};
use crate::tensors::read_npz;
use std::path::Path;
use svseg_core::model::{Model, Workspace};

/// Inputs and expected outputs of one batch.
#[derive(Clone, Debug)]
pub struct Vectors {
    /// `n × K × 3` displacements (m).
    pub displacements: Vec<f32>,
    /// `n × K × F` raw features.
    pub features: Vec<f32>,
    /// `n × M` expected probabilities.
    pub probabilities: Vec<f64>,
}

/// How a forward compared with the expected probabilities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Comparison {
    /// Supervoxels compared.
    pub rows: usize,
    /// Largest `|got − expected| / |expected|` over all probabilities.
    pub max_relative_error: f64,
    /// Rows whose most probable class differs.
    pub argmax_mismatches: usize,
}

impl Comparison {
    /// True when within `tolerance` and every argmax agrees.
    pub fn passes(&self, tolerance: f64) -> bool {
        self.max_relative_error <= tolerance && self.argmax_mismatches == 0
    }
}

/// Reads test vectors from a `.npz`.
pub fn read_vectors(path: &Path) -> Result<Vectors> {
    let map = read_npz(path)?;
    let f32s = |name: &str| -> Result<Vec<f32>> {
        Ok(map.get(name)?.values.iter().map(|&v| v as f32).collect())
    };
    Ok(Vectors {
        displacements: f32s("displacements")?,
        features: f32s("features")?,
        probabilities: map.get("probabilities")?.values.clone(),
    })
}

fn argmax<T: PartialOrd + Copy>(row: &[T]) -> usize {
    let mut best = 0;
    for (i, v) in row.iter().enumerate() {
        if *v > row[best] {
            best = i;
        }
    }
    best
}

/// Runs `model` on `vectors` and compares; `path` names the vectors file in errors.
pub fn compare(model: &Model, vectors: &Vectors, path: &Path) -> Result<Comparison> {
    let m = model.architecture().classes();
    let rows = vectors.probabilities.len() / m.max(1);
    let core = |source| ToolError::Core {
        path: path.to_path_buf(),
        source,
    };
    let mut ws = Workspace::new(model, rows).map_err(core)?;
    let mut got = vec![0.0f32; rows * m];
    model
        .forward(&mut ws, &vectors.displacements, &vectors.features, &mut got)
        .map_err(core)?;
    let mut cmp = Comparison {
        rows,
        max_relative_error: 0.0,
        argmax_mismatches: 0,
    };
    for (g, e) in got
        .chunks_exact(m)
        .zip(vectors.probabilities.chunks_exact(m))
    {
        for (&g, &e) in g.iter().zip(e) {
            let rel = (g as f64 - e).abs() / e.abs().max(f64::MIN_POSITIVE);
            cmp.max_relative_error = cmp.max_relative_error.max(rel);
        }
        cmp.argmax_mismatches += usize::from(argmax(g) != argmax(e));
    }
    Ok(cmp)
}
