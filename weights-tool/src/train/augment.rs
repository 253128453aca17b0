//! Batch assembly: copies records, rotates them about the world up axis (+z) by a random angle
//! (training only) and scales the inputs the way the network was trained.

use super::data::Dataset;
use rand::rngs::StdRng;
use rand::Rng;
use svseg_core::model::format::Normalisation;
use svseg_core::model::label_path::RESIDUAL_EPSILON;

/// Feature channels that are 3D vectors and turn with the scene: position and normal.
const ROTATED_CHANNELS: [usize; 2] = [0, 6];

/// The network's inputs for a batch of records.
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// Displacements divided by the displacement scale, `B × K × 3`.
    pub displacements: Vec<f32>,
    /// Normalised features `(x − mean) / std`, `B × K × F`.
    pub features: Vec<f32>,
    /// `ln(P_0 + ε)` of the residual label path, `B × M` (P_0: entry 0's raw distribution).
    pub log_prior: Vec<f32>,
    /// Class index per record.
    pub labels: Vec<u32>,
    /// Sample weight per record.
    pub weights: Vec<f32>,
}

/// `[x, y, z]` turned by the angle whose cosine and sine are `(c, s)` about +z.
fn rotate(v: &mut [f32], (c, s): (f32, f32)) {
    if let [x, y, _] = v {
        let (x0, y0) = (*x, *y);
        *x = c * x0 - s * y0;
        *y = s * x0 + c * y0;
    }
}

/// Assembles `indices` into `batch`; with `rng`, each record is rotated by its own angle in
/// `[0, 2π)` about the world z axis through the origin (displacements, positions, normals).
pub fn assemble(
    dataset: &Dataset,
    indices: &[usize],
    normalisation: &Normalisation,
    displacement_scale_m: f32,
    mut rng: Option<&mut StdRng>,
    batch: &mut Batch,
) {
    let header = &dataset.header;
    let (nd, nx, f) = (
        header.displacement_len(),
        header.feature_len(),
        header.features(),
    );
    batch.displacements.clear();
    batch.features.clear();
    batch.log_prior.clear();
    batch.labels.clear();
    batch.weights.clear();
    for &i in indices {
        let mut d = dataset.displacements_m[i * nd..(i + 1) * nd].to_vec();
        let mut x = dataset.features[i * nx..(i + 1) * nx].to_vec();
        if let Some(rng) = rng.as_deref_mut() {
            let angle = rng.random_range(0.0..std::f32::consts::TAU);
            let turn = (angle.cos(), angle.sin());
            d.chunks_exact_mut(3).for_each(|row| rotate(row, turn));
            for row in x.chunks_exact_mut(f) {
                for c in ROTATED_CHANNELS {
                    rotate(&mut row[c..c + 3], turn);
                }
            }
        }
        let m = header.classes as usize;
        let p0 = &x[f - m..f];
        batch
            .log_prior
            .extend(p0.iter().map(|p| (p + RESIDUAL_EPSILON).ln()));
        batch
            .displacements
            .extend(d.iter().map(|v| v / displacement_scale_m));
        let scale = normalisation.mean.iter().zip(&normalisation.std).cycle();
        batch
            .features
            .extend(x.iter().zip(scale).map(|(v, (m, s))| (v - m) / s));
        batch.labels.push(u32::from(dataset.labels[i]));
        batch.weights.push(dataset.weights[i]);
    }
}
