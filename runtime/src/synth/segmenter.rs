//! A simulated 2D semantic segmenter. A CNN's errors are spatially coherent and repeat across
//! views, so iid pixel noise would be no test (a Bayesian vote removes it). Starting from the
//! ground-truth label frame this applies, per profile: per-instance per-frame confusion drawn
//! from a structured confusion table, persistent per-instance mislabels (the same in every
//! view), boundary bleeding (more across depth edges), small objects swallowed by their
//! surroundings, low-frequency blobs of a wrong class, more error at grazing angles and long
//! range, and a per-pixel confidence. Every draw is a hash of (seed, frame, instance or pixel),
//! so rows run in parallel with identical results.

use super::rng::{hash, hash_unit, to_unit, value_noise};
use super::RenderedFrame;
use rayon::prelude::*;

/// How good the simulated segmenter is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// Exact ground truth.
    Clean,
    /// About 55-60 % 2D mIoU, like SSMA on ScanNet.
    Typical,
    /// About 35-45 % 2D mIoU.
    Hard,
}

/// Error rates and sizes of a profile.
struct Rates {
    frame_confusion: f32,
    persistent: f32,
    bleed_px: f32,
    bleed_edge_px: f32,
    swallow_px: u32,
    blob_fraction: f32,
    blob_cell_px: f32,
    grazing: f32,
    far: f32,
}

impl Profile {
    fn rates(self) -> Option<Rates> {
        match self {
            Profile::Clean => None,
            // Calibrated on rooms 1-3 (36 frames at 320x240, the test in tests/synth_streams.rs).
            Profile::Typical => Some(Rates {
                frame_confusion: 0.065,
                persistent: 0.08,
                bleed_px: 4.0,
                bleed_edge_px: 9.0,
                swallow_px: 500,
                blob_fraction: 0.055,
                blob_cell_px: 90.0,
                grazing: 0.38,
                far: 0.22,
            }),
            Profile::Hard => Some(Rates {
                frame_confusion: 0.12,
                persistent: 0.17,
                bleed_px: 7.0,
                bleed_edge_px: 14.0,
                swallow_px: 1500,
                blob_fraction: 0.12,
                blob_cell_px: 110.0,
                grazing: 0.52,
                far: 0.32,
            }),
        }
    }
}

/// Simulated prediction for one frame: NYU40 ids and confidences 0..255.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Prediction {
    /// Predicted NYU40 id per pixel.
    pub label: Vec<u8>,
    /// Confidence per pixel (255 = certain).
    pub confidence: Vec<u8>,
}

/// Classes a segmenter mistakes a class for (NYU40 ids), after SSMA-like confusions on ScanNet.
fn confusable(class: u8) -> &'static [u8] {
    match class {
        1 => &[8, 9, 11, 16],
        2 => &[1, 39],
        3 => &[12, 39, 10, 24],
        4 => &[6, 39],
        5 => &[6, 39],
        6 => &[5, 4],
        7 => &[14, 12],
        8 => &[1, 3],
        9 => &[1, 16, 11],
        10 => &[3, 39],
        11 => &[1, 9],
        12 => &[3, 7, 14],
        14 => &[7, 12],
        16 => &[28, 1, 9],
        24 => &[3, 39],
        28 => &[16, 1],
        33 => &[34, 36],
        34 => &[12, 33],
        36 => &[33, 39],
        39 => &[3, 7, 5],
        _ => &[],
    }
}

/// The class `class` is mistaken for, chosen by the random word `h`.
fn confuse(class: u8, h: u64) -> u8 {
    let options = confusable(class);
    options
        .get((h % options.len().max(1) as u64) as usize)
        .copied()
        .unwrap_or(class)
}

/// Predicts labels and confidences for `frame` (the `frame_index`-th of a stream named by `seed`).
pub fn simulate_segmenter(
    frame: &RenderedFrame,
    profile: Profile,
    seed: u64,
    frame_index: u64,
    out: &mut Prediction,
) {
    let (w, h) = (frame.width as usize, frame.height as usize);
    out.label.clone_from(&frame.label);
    out.confidence.clear();
    out.confidence.resize(w * h, 255);
    let Some(rates) = profile.rates() else {
        return;
    };
    // Sizes are given for 640-pixel-wide frames; other resolutions see the same image-relative
    // errors (noise fields are evaluated in 640-wide reference pixels).
    let scale = w as f32 / 640.0;
    let class_of = instance_classes(frame, &rates, seed, frame_index, scale);
    let base: Vec<u8> = (0..w * h)
        .map(|i| match frame.instance[i] {
            0 => frame.label[i],
            id => class_of.get(id as usize).copied().unwrap_or(frame.label[i]),
        })
        .collect();
    let rows = out
        .label
        .par_chunks_mut(w.max(1))
        .zip(out.confidence.par_chunks_mut(w.max(1)));
    rows.enumerate()
        .for_each(|(v, (label_row, confidence_row))| {
            for u in 0..w {
                let i = v * w + u;
                let (uf, vf) = (u as f32 / scale, v as f32 / scale);
                let key = |k: u64| hash(&[seed, frame_index, k]);
                // Boundary bleeding: read the label at a smoothly varying offset; short offsets
                // always, long ones only across a depth edge (labels leak over silhouettes).
                let dx = (2.0 * value_noise(key(1), uf, vf, 7.0) - 1.0) * 2.0 * rates.bleed_edge_px;
                let dy = (2.0 * value_noise(key(2), uf, vf, 7.0) - 1.0) * 2.0 * rates.bleed_edge_px;
                let (su, sv) = (
                    (u as f32 + dx * scale).round(),
                    (v as f32 + dy * scale).round(),
                );
                let mut label = base[i];
                let mut doubt = 0.0f32;
                if su >= 0.0 && sv >= 0.0 && (su as usize) < w && (sv as usize) < h {
                    let j = sv as usize * w + su as usize;
                    let shift = libm::hypotf(dx, dy);
                    let (z, zj) = (frame.range_m[i], frame.range_m[j]);
                    let across_edge = (z - zj).abs() > 0.05 * z.max(zj);
                    if base[j] != label
                        && (shift <= rates.bleed_px
                            || (across_edge && shift <= rates.bleed_edge_px))
                    {
                        label = base[j];
                        doubt += 0.4;
                    }
                }
                // Low-frequency blobs of a wrong class.
                if value_noise(key(3), uf, vf, rates.blob_cell_px) > 1.0 - rates.blob_fraction {
                    let cell = 2.0 * rates.blob_cell_px;
                    label = confuse(
                        label,
                        hash(&[seed, frame_index, 4, (uf / cell) as u64, (vf / cell) as u64]),
                    );
                    doubt += 0.3;
                }
                // More error at grazing angles and long range, in smooth 20-pixel patches.
                let z = frame.range_m[i];
                let far = ((z - 3.0) / 2.0).clamp(0.0, 1.0);
                let grazing = (1.0 - frame.cos_incidence[i]).powi(2);
                let p_err = rates.grazing * grazing + rates.far * far;
                if value_noise(key(5), uf, vf, 20.0) < p_err {
                    label = confuse(
                        label,
                        hash(&[seed, frame_index, 5, (uf / 40.0) as u64, (vf / 40.0) as u64]),
                    );
                    doubt += 0.3;
                }
                label_row[u] = label;
                let wrong = if label != frame.label[i] { 0.35 } else { 0.0 };
                let jitter = hash_unit(&[seed, frame_index, 6, i as u64]);
                let confidence = 0.95 - wrong - doubt - 0.2 * far - 0.15 * grazing - 0.15 * jitter;
                confidence_row[u] = (confidence.clamp(0.02, 1.0) * 255.0).round() as u8;
            }
        });
}

/// Predicted class per instance id: persistent or per-frame confusion, then small instances
/// swallowed by the class most common around them.
fn instance_classes(
    frame: &RenderedFrame,
    rates: &Rates,
    seed: u64,
    frame_index: u64,
    scale: f32,
) -> Vec<u8> {
    let swallow_px = (rates.swallow_px as f32 * scale * scale) as u32;
    let max_id = frame.instance.iter().copied().max().unwrap_or(0) as usize;
    let mut gt = vec![0u8; max_id + 1];
    let mut area_px = vec![0u32; max_id + 1];
    for (&id, &label) in frame.instance.iter().zip(&frame.label) {
        gt[id as usize] = label;
        area_px[id as usize] += 1;
    }
    let mut class_of = gt.clone();
    for id in 1..=max_id {
        let persistent = hash(&[seed, id as u64, 7]);
        let this_frame = hash(&[seed, frame_index, id as u64, 8]);
        if to_unit(persistent) < rates.persistent {
            class_of[id] = confuse(gt[id], persistent >> 11);
        } else if to_unit(this_frame) < rates.frame_confusion {
            class_of[id] = confuse(gt[id], this_frame >> 11);
        }
    }
    // Swallowing: histogram of the neighbouring instances' classes along each small one's border.
    let (w, h) = (frame.width as usize, frame.height as usize);
    let mut border: Vec<[u32; 41]> = vec![[0; 41]; max_id + 1];
    for v in 0..h {
        for u in 0..w.saturating_sub(1) {
            for (a, b) in [(v * w + u, v * w + u + 1), (v * w + u, (v + 1) * w + u)] {
                let (Some(&ia), Some(&ib)) = (frame.instance.get(a), frame.instance.get(b)) else {
                    continue;
                };
                if ia == ib {
                    continue;
                }
                for (small, other) in [(ia, ib), (ib, ia)] {
                    if area_px[small as usize] < swallow_px {
                        let class = class_of[other as usize].min(40) as usize;
                        border[small as usize][class] += 1;
                    }
                }
            }
        }
    }
    for id in 1..=max_id {
        if area_px[id] > 0 && area_px[id] < swallow_px {
            let counts = &border[id];
            if let Some((class, _)) = counts
                .iter()
                .enumerate()
                .filter(|(_, &c)| c > 0)
                .max_by_key(|(c, &n)| (n, usize::MAX - c))
            {
                class_of[id] = class as u8;
            }
        }
    }
    class_of
}

/// Pixel counts `[gt][predicted]` over NYU40 ids 0..=40 (start from `[[0; 41]; 41]`).
pub type Confusion2d = [[u64; 41]; 41];

/// Adds one frame's ground truth and prediction to `confusion`.
pub fn accumulate(confusion: &mut Confusion2d, gt: &[u8], predicted: &[u8]) {
    for (&g, &p) in gt.iter().zip(predicted) {
        if let Some(row) = confusion.get_mut(g as usize) {
            row[(p as usize).min(40)] += 1;
        }
    }
}

/// Mean IoU over the 20 ScanNet classes present in the ground truth, as a fraction (a class
/// only predicted, never seen, does not count: per-stream scores would otherwise depend on
/// which classes the walk happened to see). Pixels whose ground truth is no ScanNet class are
/// ignored. The only place the simulator
/// scores itself, so it can later be routed through the evaluator's confusion matrix.
pub fn mean_iou_20(confusion: &Confusion2d) -> f64 {
    let classes = crate::points::SCANNET20_NYU40.map(|c| c as usize);
    let scored = |g: usize| classes.contains(&g);
    let ious: Vec<f64> = classes
        .iter()
        .filter_map(|&c| {
            let tp = confusion[c][c];
            let fn_ = confusion[c].iter().sum::<u64>() - tp;
            let fp = (0..41)
                .filter(|&g| g != c && scored(g))
                .map(|g| confusion[g][c])
                .sum::<u64>();
            (tp + fn_ > 0).then(|| tp as f64 / (tp + fn_ + fp) as f64)
        })
        .collect();
    if ious.is_empty() {
        return 0.0;
    }
    ious.iter().sum::<f64>() / ious.len() as f64
}
