//! Deterministic randomness for synthetic streams: a SplitMix64 generator for scene layout and
//! trajectories, and a stateless hash for per-pixel noise so that rows can be rendered in any
//! order (rayon) and still give bit-identical frames. Trigonometry goes through `libm` so
//! results do not depend on the platform's C maths library.

/// SplitMix64 (Steele, Lea, Flood 2014): tiny, fast, and its output is fixed by its definition.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A generator for `seed`, decorrelated from other streams by `stream`.
    pub fn new(seed: u64, stream: u64) -> Self {
        Rng {
            state: mix(seed ^ mix(stream.wrapping_add(0x9E37_79B9_7F4A_7C15))),
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.state)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f32 {
        to_unit(self.next_u64())
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform integer in 0..n (n > 0; 0 gives 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        (self.next_u64() % n as u64) as usize
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f32) -> bool {
        self.unit() < p
    }
}

/// The SplitMix64 finaliser: a bijective 64-bit mix.
pub fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A stateless hash of several words, for noise that depends only on (seed, frame, pixel, ...).
pub fn hash(words: &[u64]) -> u64 {
    words
        .iter()
        .fold(0x243F_6A88_85A3_08D3, |h, &w| mix(h ^ mix(w)))
}

/// Top 24 bits of `h` as a float in [0, 1).
pub fn to_unit(h: u64) -> f32 {
    (h >> 40) as f32 * (1.0 / 16_777_216.0)
}

/// A hashed uniform in [0, 1).
pub fn hash_unit(words: &[u64]) -> f32 {
    to_unit(hash(words))
}

/// An approximately standard normal sample from one hash: the sum of four 16-bit uniforms
/// (Irwin-Hall, rescaled to unit variance; tails cut at ±3.46σ), cheaper than Box-Muller.
pub fn hash_gaussian(words: &[u64]) -> f32 {
    let h = hash(words);
    let sum: u64 = (0..4).map(|k| (h >> (16 * k)) & 0xFFFF).sum();
    (sum as f32 * (1.0 / 65_536.0) - 2.0) * 1.732_050_8
}

/// Smooth 2D value noise in [0, 1): hashed lattice values every `cell` units, bilinearly
/// interpolated with a smoothstep, for spatially coherent (low-frequency) patterns.
pub fn value_noise(key: u64, x: f32, y: f32, cell: f32) -> f32 {
    let (gx, gy) = (x / cell, y / cell);
    let (fx, fy) = (libm::floorf(gx), libm::floorf(gy));
    let (tx, ty) = (smooth(gx - fx), smooth(gy - fy));
    let (ix, iy) = (fx as i64, fy as i64);
    let at = |dx: i64, dy: i64| hash_unit(&[key, (ix + dx) as u64, (iy + dy) as u64]);
    let top = at(0, 0) + (at(1, 0) - at(0, 0)) * tx;
    let bottom = at(0, 1) + (at(1, 1) - at(0, 1)) * tx;
    top + (bottom - top) * ty
}

fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_reference_sequence() {
        // Reference: SplitMix64 with state 0 yields 0xE220A8397B1DCDAF first (Vigna's splitmix64.c).
        let mut rng = Rng { state: 0 };
        assert_eq!(rng.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(rng.next_u64(), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn gaussian_has_unit_variance() {
        let n = 20_000u64;
        let samples: Vec<f32> = (0..n).map(|i| hash_gaussian(&[7, i])).collect();
        let mean = samples.iter().sum::<f32>() / n as f32;
        let var = samples.iter().map(|s| (s - mean) * (s - mean)).sum::<f32>() / n as f32;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "variance {var}");
    }

    #[test]
    fn value_noise_is_continuous_and_bounded() {
        let a = value_noise(3, 10.0, 10.0, 8.0);
        let b = value_noise(3, 10.01, 10.0, 8.0);
        assert!((a - b).abs() < 0.01);
        for i in 0..1000 {
            let v = value_noise(3, i as f32 * 0.37, i as f32 * 0.11, 5.0);
            assert!((0.0..1.0).contains(&v));
        }
    }
}
