//! Deterministic pseudo-random weights of any architecture, for benchmarks, tests and smoke
//! runs before trained weights exist. Not a trained model: its predictions mean nothing.

use super::architecture::Architecture;
use super::format::{Dense, Layers, ModelWeights, Normalisation};
use crate::segment::crf::CrfParams;
use alloc::vec::Vec;

/// xorshift32 mapped to `[-1, 1)`.
struct Uniform(u32);

impl Uniform {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 17;
        self.0 ^= self.0 << 5;
        (self.0 >> 8) as f32 / (1u32 << 23) as f32 - 1.0
    }
}

/// He-uniform layers for each pair of `widths`.
fn layers(widths: &[u32], rng: &mut Uniform) -> Vec<Dense> {
    let dense = |pair: &[u32], rng: &mut Uniform| {
        let (inputs, outputs) = (pair[0] as usize, pair[1] as usize);
        let scale = libm::sqrtf(6.0 / inputs as f32);
        Dense {
            weight: (0..inputs * outputs).map(|_| rng.next() * scale).collect(),
            bias: (0..outputs).map(|_| rng.next() * 0.1).collect(),
        }
    };
    widths.windows(2).map(|pair| dense(pair, rng)).collect()
}

impl ModelWeights {
    /// Pseudo-random weights for `architecture` from `seed` (same seed, same bits), identity
    /// normalisation, class `i` mapped to NYU40 id `i + 1`, default CRF parameters.
    pub fn seeded(architecture: Architecture, seed: u32) -> Self {
        let mut rng = Uniform(seed.wrapping_mul(0x9e37_79b9) | 1);
        let f = architecture.features();
        let classes = architecture.classes().min(255) as u8;
        Self {
            layers: Layers {
                weight_net: layers(&architecture.weight_net_widths, &mut rng),
                mlp: layers(&architecture.mlp_widths, &mut rng),
            },
            class_map_nyu40: (1..=classes).collect(),
            normalisation: Normalisation {
                mean: alloc::vec![0.0; f],
                std: alloc::vec![1.0; f],
            },
            crf: CrfParams::default(),
            label_path: super::label_path::LabelPath::default(),
            architecture,
        }
    }
}
