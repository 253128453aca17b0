//! Loads samples files into memory and splits them into training and validation sets.
//!
//! Training shuffles across the whole set each epoch, so the records are held in memory
//! (`4·K·(3 + F) + 6` bytes each); the files are still read one record at a time.

use crate::error::{Result, ToolError};
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use std::path::{Path, PathBuf};
use svseg_core::model::samples::{SampleHeader, SampleReader, SamplesError};

/// Mixed into the seed so the split, initialisation and augmentation draw independent streams.
const SPLIT_STREAM: u64 = 0x5b11_7000_0000_0001;

/// Every record of one or more samples files with the same header.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// The shared header (K, M, class map).
    pub header: SampleHeader,
    /// Displacements `centroid_0 − centroid_k` (m), `n × K × 3`.
    pub displacements_m: Vec<f32>,
    /// Raw features, `n × K × F`.
    pub features: Vec<f32>,
    /// Class index per record.
    pub labels: Vec<u16>,
    /// Sample weight per record.
    pub weights: Vec<f32>,
}

fn samples_error(path: &Path) -> impl Fn(SamplesError) -> ToolError + '_ {
    move |source| ToolError::Samples {
        path: path.to_path_buf(),
        source,
    }
}

impl Dataset {
    /// Records in the set.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// True without records.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// Reads `paths` in order; every file must have the first file's header.
    pub fn load(paths: &[PathBuf]) -> Result<Self> {
        let mut dataset: Option<Dataset> = None;
        for path in paths {
            let file = std::fs::File::open(path).map_err(|source| ToolError::Io {
                path: path.clone(),
                source,
            })?;
            let reader = SampleReader::new(std::io::BufReader::new(file));
            let mut reader = reader.map_err(samples_error(path))?;
            let set = dataset.get_or_insert_with(|| Dataset::empty(reader.header().clone()));
            check_same(&set.header, reader.header()).map_err(samples_error(path))?;
            let header = reader.header().clone();
            let mut d = vec![0.0; header.displacement_len()];
            let mut x = vec![0.0; header.feature_len()];
            while let Some((label, weight)) =
                reader.read(&mut d, &mut x).map_err(samples_error(path))?
            {
                set.displacements_m.extend_from_slice(&d);
                set.features.extend_from_slice(&x);
                set.labels.push(label);
                set.weights.push(weight);
            }
        }
        dataset.ok_or_else(|| ToolError::InvalidTraining("no samples file given".into()))
    }

    /// Multiplies each record's weight by `(n / (C · n_c))^½` for its class c (n records, C
    /// classes present, n_c records of c), so rare classes weigh more. A square root, not full
    /// inverse frequency, because the rarest classes have a handful of samples here; the
    /// authors' code also weights its loss by class [algorithms.md §3.6]. Returns the factors.
    pub fn balance_classes(&mut self) -> Vec<f32> {
        let m = self.header.classes as usize;
        let mut count = vec![0usize; m];
        for &l in &self.labels {
            if let Some(c) = count.get_mut(usize::from(l)) {
                *c += 1;
            }
        }
        let present = count.iter().filter(|&&c| c > 0).count().max(1);
        let n = self.labels.len() as f64;
        let factor: Vec<f32> = count
            .iter()
            .map(|&c| match c {
                0 => 0.0,
                c => (n / (present as f64 * c as f64)).sqrt() as f32,
            })
            .collect();
        for (w, &l) in self.weights.iter_mut().zip(&self.labels) {
            *w *= factor.get(usize::from(l)).copied().unwrap_or(0.0);
        }
        factor
    }

    fn empty(header: SampleHeader) -> Self {
        Self {
            header,
            displacements_m: Vec::new(),
            features: Vec::new(),
            labels: Vec::new(),
            weights: Vec::new(),
        }
    }
}

fn check_same(first: &SampleHeader, other: &SampleHeader) -> std::result::Result<(), SamplesError> {
    let fields = [("K", first.k, other.k), ("M", first.classes, other.classes)];
    for (what, expected, actual) in fields {
        if expected != actual {
            return Err(SamplesError::HeaderMismatch {
                what,
                expected: expected.into(),
                actual: actual.into(),
            });
        }
    }
    match first.class_map_nyu40 == other.class_map_nyu40 {
        true => Ok(()),
        false => Err(SamplesError::Malformed(
            "class map differs from the first file's",
        )),
    }
}

/// Record indices `(training, validation)`: a seeded shuffle, the last `val_fraction` (rounded,
/// at least one record when the fraction is positive and there are two or more) validates.
pub fn split(n: usize, val_fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut StdRng::seed_from_u64(seed ^ SPLIT_STREAM));
    let mut val = (n as f64 * val_fraction.clamp(0.0, 1.0)).round() as usize;
    if val_fraction > 0.0 && n >= 2 {
        val = val.clamp(1, n - 1);
    }
    let validation = order.split_off(n - val.min(n));
    (order, validation)
}
