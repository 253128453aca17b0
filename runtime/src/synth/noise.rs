//! Kinect-like sensor effects on a clean rendered frame: axial depth noise
//! σ(z) = 0.0012 + 0.0019 (z − 0.4)² m (Nguyen, Izadi, Lovell 2012), millimetre quantisation,
//! no depth outside 0.4-4.5 m, at grazing incidence (beyond ~70-78°) and, with high probability,
//! at depth edges; faint colour noise. Every random draw is a hash of (seed, frame, pixel), so
//! rows can run in any order and the frame is bit-identical for a seed.

use super::rng::{hash, hash_gaussian, hash_unit};
use super::RenderedFrame;
use rayon::prelude::*;

/// Nearest and farthest depth the simulated sensor measures, metres.
pub const RANGE_M: (f32, f32) = (0.4, 4.5);

/// Fills `frame.depth_mm` from `frame.range_m` and perturbs `frame.colour`.
pub fn add_sensor_noise(frame: &mut RenderedFrame, seed: u64, frame_index: u64) {
    let width = frame.width as usize;
    let height = frame.height as usize;
    let range = &frame.range_m;
    let cos_incidence = &frame.cos_incidence;
    frame
        .depth_mm
        .par_chunks_mut(width.max(1))
        .zip(frame.colour.par_chunks_mut(width.max(1)))
        .enumerate()
        .for_each(|(v, (depth_row, colour_row))| {
            for u in 0..width {
                let i = v * width + u;
                let key = |channel: u64| [seed, frame_index, i as u64, channel];
                // Colour noise: per channel the sum of two 8-bit uniforms from one hash (triangular,
                // ±3 levels), cheaper than three Gaussians.
                let bits = hash(&key(10));
                for (c, value) in colour_row[u].iter_mut().enumerate() {
                    let (a, b) = ((bits >> (16 * c)) & 0xFF, (bits >> (16 * c + 8)) & 0xFF);
                    let offset = ((a + b) as i32 - 255) / 64;
                    *value = (*value as i32 + offset).clamp(0, 255) as u8;
                }
                let z = range[i];
                depth_row[u] = 0;
                if !(RANGE_M.0..=RANGE_M.1).contains(&z) {
                    continue;
                }
                // Grazing: always lost beyond 78°, increasingly likely from 70°.
                let grazing_loss = ((0.342 - cos_incidence[i]) / (0.342 - 0.208)).clamp(0.0, 1.0);
                if hash_unit(&key(1)) < grazing_loss {
                    continue;
                }
                if is_depth_edge(range, width, height, u, v) && hash_unit(&key(2)) < 0.7 {
                    continue;
                }
                let sigma_m = 0.0012 + 0.0019 * (z - 0.4) * (z - 0.4);
                let noisy_mm = (z + sigma_m * hash_gaussian(&key(3))) * 1000.0;
                depth_row[u] = noisy_mm.round().clamp(1.0, u16::MAX as f32) as u16;
            }
        });
}

/// Whether a 4-neighbour of `(u, v)` differs in clean depth by more than 4 % (at least 3 cm).
fn is_depth_edge(range: &[f32], width: usize, height: usize, u: usize, v: usize) -> bool {
    let z = range[v * width + u];
    let threshold_m = (0.04 * z).max(0.03);
    let neighbours = [
        (u.wrapping_sub(1), v),
        (u + 1, v),
        (u, v.wrapping_sub(1)),
        (u, v + 1),
    ];
    neighbours
        .iter()
        .filter(|&&(x, y)| x < width && y < height)
        .any(|&(x, y)| (range[y * width + x] - z).abs() > threshold_m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use svseg_core::Intrinsics;

    fn flat_frame(z_m: f32, cos_i: f32) -> RenderedFrame {
        let intrinsics = Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 50.0,
            cy: 50.0,
            width: 100,
            height: 100,
        };
        let mut frame = RenderedFrame::default();
        frame.resize(&intrinsics);
        frame.range_m.fill(z_m);
        frame.cos_incidence.fill(cos_i);
        frame
    }

    #[test]
    fn depth_noise_follows_the_kinect_model() {
        // At 3 m, σ = 0.0012 + 0.0019 * 2.6² = 14.04 mm.
        let mut frame = flat_frame(3.0, 1.0);
        add_sensor_noise(&mut frame, 1, 0);
        let errors: Vec<f32> = frame.depth_mm.iter().map(|&d| d as f32 - 3000.0).collect();
        let mean = errors.iter().sum::<f32>() / errors.len() as f32;
        let sd =
            (errors.iter().map(|e| (e - mean).powi(2)).sum::<f32>() / errors.len() as f32).sqrt();
        assert!(mean.abs() < 0.5, "mean {mean} mm");
        assert!((sd - 14.04).abs() < 0.5, "sd {sd} mm");
    }

    #[test]
    fn grazing_and_out_of_range_pixels_have_no_depth() {
        let mut grazing = flat_frame(2.0, 0.15);
        add_sensor_noise(&mut grazing, 1, 0);
        assert!(grazing.depth_mm.iter().all(|&d| d == 0));
        let mut far = flat_frame(5.0, 1.0);
        add_sensor_noise(&mut far, 1, 0);
        assert!(far.depth_mm.iter().all(|&d| d == 0));
        let mut edge = flat_frame(2.0, 1.0);
        edge.range_m[..5000].fill(1.0);
        add_sensor_noise(&mut edge, 1, 0);
        let edge_lost = (0..100)
            .filter(|&u| edge.depth_mm[49 * 100 + u] == 0)
            .count();
        let interior_lost = (0..100)
            .filter(|&u| edge.depth_mm[20 * 100 + u] == 0)
            .count();
        assert!(
            edge_lost > 50 && interior_lost == 0,
            "{edge_lost} {interior_lost}"
        );
    }
}
