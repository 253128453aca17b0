//! Structured-light (Kinect v1) sensor effects on a clean rendered frame, and the camera's
//! colour response. Depth: axial noise of total σ(z) = 0.0012 + 0.0019 (z − 0.4)² m (Nguyen,
//! Izadi, Lovell 2012) of which disparity quantisation in 1/8 px steps (f = 580 px, baseline
//! 7.5 cm: a depth step of z² / (8 f b), 2.9 mm at 1 m, 26 mm at 3 m) is a part; no depth
//! outside 0.4-4.5 m, at grazing incidence (beyond ~70-78°), on dark surfaces that return
//! too little of the projected pattern, and mostly at depth edges, where the rest are flying
//! pixels between the foreground and background depth. Colour: a per-stream exposure gain,
//! white balance and vignetting (the camera's, not the room's), then faint noise. Every
//! random draw is a hash of (seed, frame, pixel), so rows can run in any order and the frame
//! is bit-identical for a seed.

use super::rng::{hash, hash_gaussian, hash_unit, Rng};
use super::RenderedFrame;
use rayon::prelude::*;

/// Nearest and farthest depth the simulated sensor measures, metres.
pub const RANGE_M: (f32, f32) = (0.4, 4.5);
/// Focal length of the IR camera, pixels.
pub const FOCAL_PX: f32 = 580.0;
/// Projector-camera baseline, metres.
pub const BASELINE_M: f32 = 0.075;
/// Disparity resolution, pixels (Kinect v1: 1/8 px sub-pixel matching).
pub const DISPARITY_STEP_PX: f32 = 0.125;
/// Luminance (0-1) below which the pattern is lost more and more often.
const DARK_LUMA: f32 = 0.12;
/// Share of depth-edge pixels with no depth, and of the others that fly.
const EDGE_LOSS: f32 = 0.7;
const EDGE_FLYING: f32 = 0.6;

/// Depth `z_m` as the sensor reports it: the disparity `f b / z` rounded to its step.
pub fn quantise_depth_m(z_m: f32) -> f32 {
    let disparity_px = FOCAL_PX * BASELINE_M / z_m;
    let steps = (disparity_px / DISPARITY_STEP_PX).round().max(1.0);
    FOCAL_PX * BASELINE_M / (steps * DISPARITY_STEP_PX)
}

/// Distance between neighbouring quantised depths at `z_m`: z² · step / (f b).
pub fn depth_step_m(z_m: f32) -> f32 {
    z_m * z_m * DISPARITY_STEP_PX / (FOCAL_PX * BASELINE_M)
}

/// Total axial σ at `z_m` (Nguyen et al.), quantisation included.
pub fn depth_sigma_m(z_m: f32) -> f32 {
    0.0012 + 0.0019 * (z_m - 0.4) * (z_m - 0.4)
}

/// A stream's colour response: exposure gain, white balance and vignetting, drawn from the
/// seed so that no two streams share the same light and camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraResponse {
    /// Per-channel gain (exposure × white balance).
    pub gain_rgb: [f32; 3],
    /// Brightness lost at the image corners (0 = none).
    pub vignetting: f32,
}

impl CameraResponse {
    /// The response of stream `seed`: gain 0.65-1.35 (log-uniform), red and blue gains
    /// 0.82-1.18 of green, and vignetting up to 45 % in the corners in 70 % of streams.
    pub fn for_stream(seed: u64) -> Self {
        let mut rng = Rng::new(seed, 7);
        let gain = libm::expf(rng.range(libm::logf(0.65), libm::logf(1.35)));
        let (red, blue) = (rng.range(0.82, 1.18), rng.range(0.82, 1.18));
        let vignetting = if rng.chance(0.7) {
            rng.range(0.0, 0.45)
        } else {
            0.0
        };
        CameraResponse {
            gain_rgb: [gain * red, gain, gain * blue],
            vignetting,
        }
    }

    fn apply(&self, colour: &mut [u8; 3], u: usize, v: usize, width: usize, height: usize) {
        let (cx, cy) = (0.5 * width as f32, 0.5 * height as f32);
        let (du, dv) = (u as f32 + 0.5 - cx, v as f32 + 0.5 - cy);
        let r2 = (du * du + dv * dv) / (cx * cx + cy * cy).max(1.0);
        let fall = 1.0 - self.vignetting * r2;
        for (value, gain) in colour.iter_mut().zip(self.gain_rgb) {
            *value = (*value as f32 * gain * fall).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// Fills `frame.depth_mm` from `frame.range_m` and passes `frame.colour` through the stream's
/// camera response and noise.
pub fn add_sensor_noise(frame: &mut RenderedFrame, seed: u64, frame_index: u64) {
    let width = frame.width as usize;
    let height = frame.height as usize;
    let range = &frame.range_m;
    let cos_incidence = &frame.cos_incidence;
    let response = CameraResponse::for_stream(seed);
    frame
        .depth_mm
        .par_chunks_mut(width.max(1))
        .zip(frame.colour.par_chunks_mut(width.max(1)))
        .enumerate()
        .for_each(|(v, (depth_row, colour_row))| {
            for u in 0..width {
                let i = v * width + u;
                let key = |channel: u64| [seed, frame_index, i as u64, channel];
                let [r, g, b] = colour_row[u].map(f32::from);
                let luma = (0.299 * r + 0.587 * g + 0.114 * b) / 255.0;
                response.apply(&mut colour_row[u], u, v, width, height);
                // Colour noise: per channel the sum of two 8-bit uniforms from one hash (triangular,
                // ±3 levels), cheaper than three Gaussians.
                let bits = hash(&key(10));
                for (c, value) in colour_row[u].iter_mut().enumerate() {
                    let (a, b) = ((bits >> (16 * c)) & 0xFF, (bits >> (16 * c + 8)) & 0xFF);
                    let offset = ((a + b) as i32 - 255) / 64;
                    *value = (*value as i32 + offset).clamp(0, 255) as u8;
                }
                depth_row[u] = depth_at(range, cos_incidence[i], luma, width, height, u, v, &key);
            }
        });
}

/// The sensor's depth of pixel `(u, v)` in millimetres (0 = none).
#[allow(clippy::too_many_arguments)]
fn depth_at(
    range: &[f32],
    cos_incidence: f32,
    luma: f32,
    width: usize,
    height: usize,
    u: usize,
    v: usize,
    key: &dyn Fn(u64) -> [u64; 4],
) -> u16 {
    let mut z = range[v * width + u];
    if !(RANGE_M.0..=RANGE_M.1).contains(&z) {
        return 0;
    }
    // Grazing: always lost beyond 78°, increasingly likely from 70°.
    let grazing_loss = ((0.342 - cos_incidence) / (0.342 - 0.208)).clamp(0.0, 1.0);
    // Dark: lost with probability rising to 0.9 at a quarter of DARK_LUMA.
    let dark_loss = (0.9 * (DARK_LUMA - luma) / (0.75 * DARK_LUMA)).clamp(0.0, 0.9);
    if hash_unit(&key(1)) < grazing_loss.max(dark_loss) {
        return 0;
    }
    if let Some(other_m) = edge_neighbour(range, width, height, u, v) {
        let draw = hash_unit(&key(2));
        if draw < EDGE_LOSS {
            return 0;
        }
        if draw < EDGE_LOSS + (1.0 - EDGE_LOSS) * EDGE_FLYING && other_m > 0.0 {
            let t = 0.15 + 0.7 * hash_unit(&key(4));
            z += t * (other_m - z);
        }
    }
    // The Gaussian part leaves room for the quantisation's own variance (step² / 12).
    let (sigma_m, step_m) = (depth_sigma_m(z), depth_step_m(z));
    let gaussian_m = (sigma_m * sigma_m - step_m * step_m / 12.0).max(0.0).sqrt();
    let noisy_m = quantise_depth_m((z + gaussian_m * hash_gaussian(&key(3))).max(0.05));
    (noisy_m * 1000.0).round().clamp(1.0, u16::MAX as f32) as u16
}

/// The clean depth of the 4-neighbour of `(u, v)` that differs most from it, when that is by
/// more than 4 % (at least 3 cm): the pixel lies on a depth edge.
fn edge_neighbour(range: &[f32], width: usize, height: usize, u: usize, v: usize) -> Option<f32> {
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
        .map(|&(x, y)| range[y * width + x])
        .filter(|other| (other - z).abs() > threshold_m)
        .max_by(|a, b| (a - z).abs().total_cmp(&(b - z).abs()))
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
        frame.colour.fill([200, 200, 200]);
        frame
    }

    #[test]
    fn depth_noise_follows_the_kinect_model() {
        // At 3 m, σ = 0.0012 + 0.0019 * 2.6² = 14.04 mm, quantisation included.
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
    fn disparity_quantisation_step_grows_with_the_square_of_depth() {
        // z² / (8 · 580 · 0.075): 2.874 mm at 1 m, 25.86 mm at 3 m.
        assert!((depth_step_m(1.0) * 1000.0 - 2.874).abs() < 0.01);
        assert!((depth_step_m(3.0) * 1000.0 - 25.86).abs() < 0.05);
        for (z_m, step_mm) in [(1.0f32, 2.874f32), (3.0, 25.86)] {
            // The distinct depths reported over ±5 % of z_m lie one step apart.
            let mut levels: Vec<f32> = (0..2000)
                .map(|k| quantise_depth_m(z_m * (0.95 + 0.1 * k as f32 / 2000.0)))
                .collect();
            levels.dedup();
            let gaps: Vec<f32> = levels.windows(2).map(|w| (w[1] - w[0]) * 1000.0).collect();
            let middle = gaps[gaps.len() / 2];
            assert!(
                (middle - step_mm).abs() < 0.03 * step_mm,
                "{z_m} m: {middle} mm"
            );
            assert!((quantise_depth_m(z_m) - z_m).abs() <= 0.5 * step_mm / 1000.0 + 1e-6);
        }
    }

    #[test]
    fn dark_surfaces_lose_depth_and_bright_ones_do_not() {
        // Luma 0.04: lost with probability 0.9 · (0.12 − 0.04) / 0.09 = 0.8; luma 0.78: never.
        let hole_share = |grey: u8| {
            let mut frame = flat_frame(1.5, 1.0);
            frame.colour.fill([grey; 3]);
            add_sensor_noise(&mut frame, 3, 0);
            frame.depth_mm.iter().filter(|&&d| d == 0).count() as f32 / 10_000.0
        };
        let (dark, bright) = (hole_share(10), hole_share(200));
        eprintln!(
            "holes: dark plane {:.1} %, bright plane {:.1} %",
            100.0 * dark,
            100.0 * bright
        );
        assert!((dark - 0.8).abs() < 0.03, "dark {dark}");
        assert_eq!(bright, 0.0);
    }

    #[test]
    fn flying_pixels_lie_only_on_depth_edges() {
        // Rows 0-49 at 1 m, rows 50-99 at 2 m: only rows 49 and 50 are on the edge.
        let mut frame = flat_frame(2.0, 1.0);
        frame.range_m[..5000].fill(1.0);
        add_sensor_noise(&mut frame, 5, 0);
        let mut flying_rows = Vec::new();
        for (i, &d) in frame.depth_mm.iter().enumerate() {
            let z = frame.range_m[i];
            let tolerance_mm = 1000.0 * (5.0 * depth_sigma_m(z) + depth_step_m(z));
            if d != 0 && (d as f32 - 1000.0 * z).abs() > tolerance_mm {
                flying_rows.push(i / 100);
            }
        }
        let flying = flying_rows.len();
        eprintln!("flying pixels: {flying} of 200 edge pixels");
        assert!(flying_rows.iter().all(|&v| v == 49 || v == 50));
        // 200 edge pixels · 0.3 kept · 0.6 flying ≈ 36, a few land within the tolerance.
        assert!((20..=50).contains(&flying), "{flying}");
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

    #[test]
    fn camera_response_is_per_stream_and_in_range() {
        assert_eq!(CameraResponse::for_stream(4), CameraResponse::for_stream(4));
        assert_ne!(CameraResponse::for_stream(4), CameraResponse::for_stream(5));
        for seed in 0..200 {
            let r = CameraResponse::for_stream(seed);
            let green = r.gain_rgb[1];
            assert!((0.65..=1.35).contains(&green));
            assert!(r
                .gain_rgb
                .iter()
                .all(|g| (0.82 * 0.65..=1.18 * 1.35).contains(g)));
            assert!((0.0..=0.45).contains(&r.vignetting));
        }
        // Vignetting darkens the corner, not the centre.
        let r = CameraResponse {
            gain_rgb: [1.0; 3],
            vignetting: 0.4,
        };
        let (mut centre, mut corner) = ([200u8; 3], [200u8; 3]);
        r.apply(&mut centre, 50, 50, 100, 100);
        r.apply(&mut corner, 0, 0, 100, 100);
        assert!(centre[0] >= 199 && corner[0] < 130, "{centre:?} {corner:?}");
    }
}
