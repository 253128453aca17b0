//! A simulated 2D semantic segmenter. A CNN's errors are spatially coherent and repeat across
//! views, so iid pixel noise would be no test (a Bayesian vote removes it). Starting from the
//! ground-truth label frame this applies, per profile: per-instance per-frame confusion drawn
//! from a structured confusion table, persistent per-instance mislabels (the same in every
//! view), boundary bleeding (more across depth edges), small objects swallowed by their
//! surroundings, low-frequency blobs of a wrong class, and more error at grazing angles and long
//! range. Every draw is a hash of (seed, frame, instance or pixel), so rows run in parallel with
//! identical results.
//!
//! The confidence is what a network could know, never whether the label is right: nearness to a
//! label edge of the *predicted* map or a depth edge, small, far and grazing surfaces, how hard
//! the predicted class is, and latent "ambiguity" fields the simulator draws itself (per object,
//! per view, the blob field) that raise the error probability *and* lower the confidence. The
//! errors are still drawn by independent hashes, so confidence is informative but no oracle. The
//! evidence becomes a raw score exp(−hazard), and a per-profile monotone table, fitted on
//! procedural rooms 500-599 (see [`Profile`] and [`calibration`]), maps it to a calibrated
//! confidence.

pub mod calibration;

use super::rng::{hash, hash_unit, to_unit, value_noise};
use super::RenderedFrame;
use rayon::prelude::*;

/// How good the simulated segmenter is. Figures are 2D pixel accuracy, 2D mIoU over the 20
/// ScanNet classes and expected calibration error (15 bins) on held-out procedural rooms
/// 600-609, 4 frames each at 320 × 240, measured by `cargo test --release --test
/// synth_streams segmenter_profiles -- --nocapture` (also `svseg segmenter-report --seeds
/// 600-609 --frames 4 --half-resolution --out DIR`, which draws `reliability.png`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// Exact ground truth, confidence 255.
    Clean,
    /// A strong network: 88.0 % pixel accuracy, 67.6 % mIoU, ECE 0.030 (fitted on rooms
    /// 500-599: 87.1 %, 67.8 %).
    Good,
    /// About SSMA on ScanNet: 82.8 % pixel accuracy, 57.7 % mIoU, ECE 0.058 (rooms 500-599:
    /// 77.3 %, 51.7 %).
    Typical,
    /// A weak network: 74.4 % pixel accuracy, 44.3 % mIoU, ECE 0.087 (rooms 500-599: 64.8 %,
    /// 37.3 %).
    Hard,
}

/// Entries of a confidence map: raw score bins of width 1/16 over 0..1.
pub const MAP_BINS: usize = 16;

/// Confidence per raw-score bin (bin centres at (i + 0.5) / 16, linear between them), monotone.
pub type ConfidenceMap = [f32; MAP_BINS];

/// The map that leaves the raw score as it is, for fitting a profile's map.
pub const IDENTITY_MAP: ConfidenceMap = {
    let mut map = [0.0; MAP_BINS];
    let mut i = 0;
    while i < MAP_BINS {
        map[i] = (i as f32 + 0.5) / MAP_BINS as f32;
        i += 1;
    }
    map
};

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
            Profile::Good => Some(Rates {
                frame_confusion: 0.05,
                persistent: 0.06,
                bleed_px: 3.5,
                bleed_edge_px: 7.0,
                swallow_px: 350,
                blob_fraction: 0.04,
                blob_cell_px: 80.0,
                grazing: 0.3,
                far: 0.18,
            }),
            Profile::Typical => Some(Rates {
                frame_confusion: 0.10,
                persistent: 0.125,
                bleed_px: 4.0,
                bleed_edge_px: 9.0,
                swallow_px: 500,
                blob_fraction: 0.065,
                blob_cell_px: 90.0,
                grazing: 0.38,
                far: 0.22,
            }),
            Profile::Hard => Some(Rates {
                frame_confusion: 0.15,
                persistent: 0.22,
                bleed_px: 7.0,
                bleed_edge_px: 14.0,
                swallow_px: 1500,
                blob_fraction: 0.135,
                blob_cell_px: 110.0,
                grazing: 0.52,
                far: 0.32,
            }),
        }
    }

    /// The profile's confidence map, fitted on procedural rooms 500-599 (6 frames each at
    /// 320 × 240) by `svseg segmenter-report --seeds 500-599 --frames 6 --half-resolution --out
    /// DIR` (`fitted_map` in each `segmenter.json`). Clean has none: its confidence is 255.
    fn confidence_map(self) -> Option<&'static ConfidenceMap> {
        match self {
            Profile::Clean => None,
            Profile::Good => Some(&GOOD_MAP),
            Profile::Typical => Some(&TYPICAL_MAP),
            Profile::Hard => Some(&HARD_MAP),
        }
    }
}

const GOOD_MAP: ConfidenceMap = [
    0.0000, 0.0000, 0.0923, 0.1698, 0.2557, 0.3222, 0.4111, 0.5252, 0.6445, 0.7162, 0.7685, 0.8419,
    0.8930, 0.9490, 0.9778, 0.9989,
];
const TYPICAL_MAP: ConfidenceMap = [
    0.0489, 0.0489, 0.1324, 0.2114, 0.2869, 0.3584, 0.4426, 0.5094, 0.6055, 0.6764, 0.7690, 0.8446,
    0.9416, 0.9734, 0.9792, 1.0000,
];
const HARD_MAP: ConfidenceMap = [
    0.0860, 0.1018, 0.1793, 0.2446, 0.2860, 0.3641, 0.4643, 0.5668, 0.6806, 0.7390, 0.8651, 0.9318,
    0.9722, 0.9722, 1.0000, 1.0000,
];

/// Simulated prediction for one frame: NYU40 ids and confidences 0..255.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Prediction {
    /// Predicted NYU40 id per pixel.
    pub label: Vec<u8>,
    /// Confidence per pixel (255 = certain).
    pub confidence: Vec<u8>,
}

/// Classes a segmenter mistakes a class for (NYU40 ids), after the confusions 2D networks make
/// on ScanNet (SSMA, MinkowskiNet's 2D baselines): flat wall-mounted things for wall, furniture
/// of similar shape and height for one another, bathroom fixtures for their neighbours.
fn confusable(class: u8) -> &'static [u8] {
    match class {
        1 => &[8, 9, 11, 16],
        2 => &[1, 39],
        3 => &[12, 39, 14, 10, 24],
        4 => &[6, 39],
        5 => &[6, 39],
        6 => &[5, 4, 39],
        7 => &[14, 12],
        8 => &[1, 3],
        9 => &[1, 16, 11],
        10 => &[3, 39],
        11 => &[1, 9],
        12 => &[3, 7, 14, 34],
        14 => &[7, 12, 3],
        16 => &[28, 1, 9],
        24 => &[3, 39],
        28 => &[16, 1],
        33 => &[34, 36],
        34 => &[12, 33],
        36 => &[33, 34, 39],
        39 => &[3, 7, 5],
        _ => &[],
    }
}

/// How hard a class is for a 2D network (NYU40 id; 1 = average): large flat classes are easy,
/// small, rare or look-alike classes hard (the spread of per-class IoU on ScanNet's 2D
/// benchmark). Scales the class's instance error rates and, for the predicted class, the hazard
/// behind the confidence.
fn difficulty(class: u8) -> f32 {
    match class {
        1 => 0.5,
        2 => 0.3,
        4 | 33 => 0.8,
        5 | 6 => 1.0,
        7 | 8 => 1.1,
        3 | 9 | 10 | 16 => 1.2,
        24 | 36 => 1.3,
        11 | 14 | 34 => 1.4,
        12 => 1.5,
        28 | 39 => 1.6,
        _ => 1.0,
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
    match profile.confidence_map() {
        Some(map) => simulate_segmenter_mapped(frame, profile, seed, frame_index, map, out),
        None => {
            out.label.clone_from(&frame.label);
            out.confidence.clear();
            out.confidence.resize(frame.label.len(), 255);
        }
    }
}

/// [`simulate_segmenter`] with the raw evidence score mapped to confidence by `map` instead of
/// the profile's own map ([`IDENTITY_MAP`] gives the raw score, to fit a map from).
pub fn simulate_segmenter_mapped(
    frame: &RenderedFrame,
    profile: Profile,
    seed: u64,
    frame_index: u64,
    map: &ConfidenceMap,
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
    let objects = instance_classes(frame, &rates, seed, frame_index, scale);
    let object = |i: usize| objects.get(frame.instance[i] as usize);
    let base: Vec<u8> = (0..w * h)
        .map(|i| object(i).map_or(frame.label[i], |o| o.class))
        .collect();
    let key = |k: u64| hash(&[seed, frame_index, k]);
    out.label
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(v, label_row)| {
            for (u, label) in label_row.iter_mut().enumerate() {
                let (uf, vf) = (u as f32 / scale, v as f32 / scale);
                *label = pixel_label(frame, &base, &rates, key, (u, v), (uf, vf), scale);
            }
        });
    // The confidence reads the finished predicted map (its label edges), so it is a second pass.
    let predicted = &out.label;
    out.confidence
        .par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(v, confidence_row)| {
            for (u, confidence) in confidence_row.iter_mut().enumerate() {
                let i = v * w + u;
                let (uf, vf) = (u as f32 / scale, v as f32 / scale);
                let blob = value_noise(key(3), uf, vf, rates.blob_cell_px);
                let object_hazard = object(i).map_or(0.0, |o| o.hazard);
                let edges = edge_evidence(frame, predicted, (u, v), rates.bleed_px * scale);
                let hazard = object_hazard
                    + 0.3 * difficulty(predicted[i]) * (rates.frame_confusion + rates.persistent)
                    + 0.8 * edges.label
                    + 0.4 * edges.depth
                    + 2.0
                        * smoothstep((blob - 1.0 + rates.blob_fraction + 0.25) / 0.5)
                        * rates.blob_fraction.sqrt()
                    + surface_hazard(frame, &rates, i);
                let jitter = hash_unit(&[seed, frame_index, 6, i as u64]);
                let raw = libm::expf(-hazard) * (1.0 - 0.12 * jitter);
                *confidence = (apply_map(map, raw) * 255.0).round() as u8;
            }
        });
}

/// Error probability from the surface alone: grazing views and long range (known to a network
/// through the depth it sees).
fn surface_hazard(frame: &RenderedFrame, rates: &Rates, i: usize) -> f32 {
    let far = ((frame.range_m[i] - 3.0) / 2.0).clamp(0.0, 1.0);
    let grazing = (1.0 - frame.cos_incidence[i]).powi(2);
    rates.grazing * grazing + rates.far * far
}

/// The label of pixel `(u, v)` (at `(uf, vf)` in 640-wide reference pixels): its object's
/// class, bled over from a neighbour, overwritten by a blob, or confused on a grazing or far
/// surface.
fn pixel_label(
    frame: &RenderedFrame,
    base: &[u8],
    rates: &Rates,
    key: impl Fn(u64) -> u64,
    (u, v): (usize, usize),
    (uf, vf): (f32, f32),
    scale: f32,
) -> u8 {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let i = v * w + u;
    // Boundary bleeding: read the label at a smoothly varying offset; short offsets always, long
    // ones only across a depth edge (labels leak over silhouettes).
    let dx = (2.0 * value_noise(key(1), uf, vf, 7.0) - 1.0) * 2.0 * rates.bleed_edge_px;
    let dy = (2.0 * value_noise(key(2), uf, vf, 7.0) - 1.0) * 2.0 * rates.bleed_edge_px;
    let (su, sv) = (
        (u as f32 + dx * scale).round(),
        (v as f32 + dy * scale).round(),
    );
    let mut label = base[i];
    if su >= 0.0 && sv >= 0.0 && (su as usize) < w && (sv as usize) < h {
        let j = sv as usize * w + su as usize;
        let shift = libm::hypotf(dx, dy);
        let (z, zj) = (frame.range_m[i], frame.range_m[j]);
        let across_edge = (z - zj).abs() > 0.05 * z.max(zj);
        if base[j] != label
            && (shift <= rates.bleed_px || (across_edge && shift <= rates.bleed_edge_px))
        {
            label = base[j];
        }
    }
    // Low-frequency blobs of a wrong class where the blob field is high; a second, finer field
    // the confidence never sees moves the blob's edge, so the blob field is evidence, not proof.
    let blob = value_noise(key(3), uf, vf, rates.blob_cell_px);
    let edge = value_noise(key(13), uf, vf, 0.5 * rates.blob_cell_px) - 0.5;
    if blob + 0.5 * edge > 1.0 - rates.blob_fraction {
        let cell = 2.0 * rates.blob_cell_px;
        label = confuse(
            label,
            key(4) ^ hash(&[(uf / cell) as u64, (vf / cell) as u64]),
        );
    }
    // More error at grazing angles and long range, in smooth 20-pixel patches.
    if value_noise(key(5), uf, vf, 20.0) < surface_hazard(frame, rates, i) {
        label = confuse(
            label,
            key(5) ^ hash(&[(uf / 40.0) as u64, (vf / 40.0) as u64]),
        );
    }
    label
}

/// How much of a pixel's surroundings a network would see as an edge.
struct EdgeEvidence {
    /// Share of samples around the pixel with another predicted label, nearer ones weighted more.
    label: f32,
    /// The same for depth edges (relative range step over 5 %).
    depth: f32,
}

/// Samples the predicted map and the range at 8 directions and 3 radii (0.5, 1 and 2 times
/// `bleed_px`, the profile's bleeding distance in this frame's pixels).
fn edge_evidence(
    frame: &RenderedFrame,
    predicted: &[u8],
    (u, v): (usize, usize),
    bleed_px: f32,
) -> EdgeEvidence {
    const DIRECTIONS: [(f32, f32); 8] = [
        (1.0, 0.0),
        (0.707, 0.707),
        (0.0, 1.0),
        (-0.707, 0.707),
        (-1.0, 0.0),
        (-0.707, -0.707),
        (0.0, -1.0),
        (0.707, -0.707),
    ];
    let (w, h) = (frame.width as usize, frame.height as usize);
    let i = v * w + u;
    let (mut label, mut depth, mut total) = (0.0, 0.0, 0.0);
    for (radius, weight) in [(0.5, 1.0), (1.0, 0.7), (2.0, 0.4)] {
        let r_px = (radius * bleed_px).max(1.0);
        for (cx, cy) in DIRECTIONS {
            let (su, sv) = (
                (u as f32 + cx * r_px).round(),
                (v as f32 + cy * r_px).round(),
            );
            if su < 0.0 || sv < 0.0 || su as usize >= w || sv as usize >= h {
                continue;
            }
            let j = sv as usize * w + su as usize;
            total += weight;
            if predicted[j] != predicted[i] {
                label += weight;
            }
            let (z, zj) = (frame.range_m[i], frame.range_m[j]);
            if (z - zj).abs() > 0.05 * z.max(zj) {
                depth += weight;
            }
        }
    }
    let total: f32 = if total > 0.0 { total } else { 1.0 };
    EdgeEvidence {
        label: label / total,
        depth: depth / total,
    }
}

/// `map` at raw score `raw` in 0..1: linear between bin centres, flat beyond the outer ones.
fn apply_map(map: &ConfidenceMap, raw: f32) -> f32 {
    let position = (raw * MAP_BINS as f32 - 0.5).clamp(0.0, (MAP_BINS - 1) as f32);
    let lo = position as usize;
    let hi = (lo + 1).min(MAP_BINS - 1);
    let t = position - lo as f32;
    (map[lo] + (map[hi] - map[lo]) * t).clamp(0.0, 1.0)
}

fn smoothstep(t: f32) -> f32 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// What the segmenter decides per instance id.
#[derive(Debug, Clone, Copy, Default)]
struct Object {
    /// Predicted class of all its pixels (before pixel effects).
    class: u8,
    /// Error hazard a network could estimate for it: from its latent ambiguity (per object and
    /// per view), its apparent size and the difficulty of the class it is predicted as.
    hazard: f32,
}

/// Predicted class per instance id: persistent or per-frame confusion, each more likely the
/// more ambiguous the object (a latent draw per object, and per object and view), then small
/// instances swallowed by the class most common around them, more likely the smaller.
fn instance_classes(
    frame: &RenderedFrame,
    rates: &Rates,
    seed: u64,
    frame_index: u64,
    scale: f32,
) -> Vec<Object> {
    let swallow_px = rates.swallow_px as f32 * scale * scale;
    let max_id = frame.instance.iter().copied().max().unwrap_or(0) as usize;
    let mut gt = vec![0u8; max_id + 1];
    let mut area_px = vec![0u32; max_id + 1];
    for (&id, &label) in frame.instance.iter().zip(&frame.label) {
        gt[id as usize] = label;
        area_px[id as usize] += 1;
    }
    let mut objects: Vec<Object> = gt
        .iter()
        .map(|&class| Object { class, hazard: 0.0 })
        .collect();
    // Chance of being swallowed: 1 below half the threshold area, 0 above twice it.
    let smallness = |id: usize| 1.0 - smoothstep((area_px[id] as f32 / swallow_px - 0.5) / 1.5);
    for (id, object) in objects.iter_mut().enumerate().skip(1) {
        let ambiguity = 0.3 + 1.4 * hash_unit(&[seed, id as u64, 9]);
        let view_ambiguity = 0.3 + 1.4 * hash_unit(&[seed, frame_index, id as u64, 10]);
        let persistent = hash(&[seed, id as u64, 7]);
        let this_frame = hash(&[seed, frame_index, id as u64, 8]);
        let d = difficulty(gt[id]);
        if to_unit(persistent) < rates.persistent * d * ambiguity {
            object.class = confuse(gt[id], persistent >> 11);
        } else if to_unit(this_frame) < rates.frame_confusion * d * view_ambiguity {
            object.class = confuse(gt[id], this_frame >> 11);
        }
        let d = difficulty(object.class);
        object.hazard = d * (rates.persistent * ambiguity + rates.frame_confusion * view_ambiguity)
            + 0.6 * smallness(id);
    }
    // Swallowing: histogram of the neighbouring instances' classes along each small one's border.
    let (w, h) = (frame.width as usize, frame.height as usize);
    let mut border: Vec<[u32; 41]> = vec![[0; 41]; max_id + 1];
    let swallowed: Vec<bool> = (0..=max_id)
        .map(|id| area_px[id] > 0 && hash_unit(&[seed, frame_index, id as u64, 11]) < smallness(id))
        .collect();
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
                    if swallowed[small as usize] {
                        let class = objects[other as usize].class.min(40) as usize;
                        border[small as usize][class] += 1;
                    }
                }
            }
        }
    }
    for id in 1..=max_id {
        if swallowed[id] {
            if let Some((class, _)) = border[id]
                .iter()
                .enumerate()
                .filter(|(_, &c)| c > 0)
                .max_by_key(|(c, &n)| (n, usize::MAX - c))
            {
                objects[id].class = class as u8;
            }
        }
    }
    objects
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
