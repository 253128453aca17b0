//! How well the simulated segmenter's confidence is calibrated, and the fit of its confidence
//! maps: reliability bins (accuracy against confidence), expected calibration error (ECE), 2D
//! pixel accuracy and mIoU over procedural rooms, a monotone map from raw score to accuracy
//! (pool-adjacent-violators), and the reliability plot. Calibration rooms are seeds 500-599,
//! held-out rooms 600 and up (1-3 are test rooms, 0 the demo, 1000 and up training).

use super::{
    accumulate, mean_iou_20, simulate_segmenter, simulate_segmenter_mapped, ConfidenceMap,
    Confusion2d, Prediction, Profile, IDENTITY_MAP, MAP_BINS,
};
use crate::points::SCANNET20_NYU40;
use crate::synth::raycast::raycast_frame;
use crate::synth::room::generate_room;
use crate::synth::stream::{render_labelled, room_walk, StreamOptions};
use crate::synth::{RenderedFrame, SynthError};
use rayon::prelude::*;
use std::path::Path;
use svseg_core::{Intrinsics, Pose};

/// Equal-width confidence bins of the ECE and the reliability plot.
pub const ECE_BINS: usize = 15;

/// Frames of the walk through each room that frames are picked from (evenly).
const WALK_FRAMES: usize = 300;

/// Pixel counts per equal-width confidence bin over pixels whose ground truth is one of the 20
/// ScanNet classes (confidence = stored value / 255, correct = predicted label equals GT).
#[derive(Debug, Clone, PartialEq)]
pub struct Reliability {
    /// Pixels per bin.
    pub count: Vec<u64>,
    /// Correctly labelled pixels per bin.
    pub correct: Vec<u64>,
    /// Sum of the stored confidences (0..255) per bin; integers, so sums are order-free.
    pub confidence_sum: Vec<u64>,
}

impl Reliability {
    /// Empty counts over `bins` bins.
    pub fn new(bins: usize) -> Self {
        Reliability {
            count: vec![0; bins],
            correct: vec![0; bins],
            confidence_sum: vec![0; bins],
        }
    }

    /// Adds one frame.
    pub fn add(&mut self, gt: &[u8], predicted: &[u8], confidence: &[u8]) {
        let bins = self.count.len();
        for ((&g, &p), &c) in gt.iter().zip(predicted).zip(confidence) {
            if !SCANNET20_NYU40.contains(&u32::from(g)) {
                continue;
            }
            let bin = (usize::from(c) * bins / 255).min(bins - 1);
            self.count[bin] += 1;
            self.correct[bin] += u64::from(g == p);
            self.confidence_sum[bin] += u64::from(c);
        }
    }

    /// Adds another's counts (same bins).
    pub fn merge(mut self, other: &Reliability) -> Self {
        for (k, n) in other.count.iter().enumerate() {
            self.count[k] += n;
            self.correct[k] += other.correct[k];
            self.confidence_sum[k] += other.confidence_sum[k];
        }
        self
    }

    /// Share of counted pixels labelled correctly.
    pub fn accuracy(&self) -> f64 {
        let n: u64 = self.count.iter().sum();
        self.correct.iter().sum::<u64>() as f64 / n.max(1) as f64
    }

    /// Expected calibration error: Σ_bins (n_b / n) · |accuracy_b − mean confidence_b|.
    pub fn ece(&self) -> f64 {
        let n: u64 = self.count.iter().sum();
        (0..self.count.len())
            .filter(|&k| self.count[k] > 0)
            .map(|k| {
                let nk = self.count[k] as f64;
                let accuracy = self.correct[k] as f64 / nk;
                let confidence = self.confidence_sum[k] as f64 / (255.0 * nk);
                nk / n.max(1) as f64 * (accuracy - confidence).abs()
            })
            .sum()
    }

    /// The monotone map from raw score to accuracy, for counts gathered with [`IDENTITY_MAP`]
    /// over [`MAP_BINS`] bins: per-bin accuracy made non-decreasing by pool-adjacent-violators
    /// (weighted by pixel count); an empty bin takes its pool's value, or the raw score if every
    /// bin is empty.
    pub fn fit_map(&self) -> ConfidenceMap {
        let mut map = IDENTITY_MAP;
        // Pools of (first bin, pixels, correct pixels), merged while a pool is less accurate
        // than the one before it.
        let mut pools: Vec<(usize, u64, u64)> = Vec::new();
        for k in (0..MAP_BINS.min(self.count.len())).filter(|&k| self.count[k] > 0) {
            pools.push((k, self.count[k], self.correct[k]));
            while let [.., (_, n0, c0), (_, n1, c1)] = pools[..] {
                if (c0 as f64 / n0 as f64) <= (c1 as f64 / n1 as f64) {
                    break;
                }
                pools.pop();
                let last = pools.len() - 1;
                pools[last].1 += n1;
                pools[last].2 += c1;
            }
        }
        for (p, &(first, n, c)) in pools.iter().enumerate() {
            let start = if p == 0 { 0 } else { first };
            let end = pools.get(p + 1).map_or(MAP_BINS, |next| next.0);
            map[start..end].fill(c as f32 / n as f32);
        }
        map
    }
}

/// What `svseg segmenter-report` writes to `segmenter.json` for one profile.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SegmenterReport {
    /// The profile.
    pub profile: Profile,
    /// Procedural room seeds measured.
    pub seeds: Vec<u64>,
    /// Frames per room (spread evenly over a 300-frame walk).
    pub frames_per_room: usize,
    /// Image size `[width, height]`.
    pub image_size: [u32; 2],
    /// Correctly labelled share of pixels with a ScanNet-20 GT label, percent.
    pub pixel_accuracy_percent: f64,
    /// Mean IoU over the 20 ScanNet classes present, percent.
    pub miou_percent: f64,
    /// Expected calibration error over [`ECE_BINS`] equal-width bins.
    pub ece: f64,
    /// The reliability bins.
    pub bins: Vec<ReliabilityBin>,
    /// The confidence map these rooms fit (the raw score's reliability, made monotone).
    pub fitted_map: ConfidenceMap,
}

/// One confidence bin of a report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ReliabilityBin {
    /// Lower and upper confidence of the bin.
    pub range: [f64; 2],
    /// Pixels in it.
    pub count: u64,
    /// Their accuracy (null when empty).
    pub accuracy: Option<f64>,
    /// Their mean confidence (null when empty).
    pub mean_confidence: Option<f64>,
}

/// Counts for one profile over some frames.
#[derive(Debug, Clone)]
struct Tally {
    confusion: Confusion2d,
    reliability: Reliability,
    raw: Reliability,
}

impl Tally {
    fn new() -> Self {
        Tally {
            confusion: [[0; 41]; 41],
            reliability: Reliability::new(ECE_BINS),
            raw: Reliability::new(MAP_BINS),
        }
    }

    fn merge(mut self, other: &Tally) -> Self {
        for (row, other_row) in self.confusion.iter_mut().zip(&other.confusion) {
            for (n, m) in row.iter_mut().zip(other_row) {
                *n += m;
            }
        }
        Tally {
            confusion: self.confusion,
            reliability: self.reliability.merge(&other.reliability),
            raw: self.raw.merge(&other.raw),
        }
    }
}

/// Renders `frames_per_room` frames of each procedural room in `seeds` (with sensor noise, as
/// streams are written) and scores every profile on them: with its own confidence map for the
/// report, and with [`IDENTITY_MAP`] for the map these rooms fit. Rooms run in parallel; the
/// counts are integers, so the result does not depend on the thread count.
pub fn measure(
    profiles: &[Profile],
    seeds: &[u64],
    frames_per_room: usize,
    intrinsics: &Intrinsics,
) -> Result<Vec<SegmenterReport>, SynthError> {
    let step = (WALK_FRAMES / frames_per_room.max(1)).max(1);
    let per_room = seeds
        .par_iter()
        .map(|&seed| -> Result<Vec<Tally>, SynthError> {
            let scene = generate_room(seed);
            let poses = room_walk(&scene, WALK_FRAMES)?;
            let render =
                |T_W_C: &Pose, f: &mut RenderedFrame| raycast_frame(&scene, intrinsics, T_W_C, f);
            let options = StreamOptions {
                seed,
                profile: Profile::Clean,
                intrinsics: *intrinsics,
            };
            let (mut frame, mut prediction) = (RenderedFrame::default(), Prediction::default());
            let mut tallies = vec![Tally::new(); profiles.len()];
            for (i, T_W_C) in poses.iter().enumerate().step_by(step).take(frames_per_room) {
                render_labelled(
                    &render,
                    T_W_C,
                    &options,
                    i as u64,
                    &mut frame,
                    &mut prediction,
                );
                for (tally, &profile) in tallies.iter_mut().zip(profiles) {
                    simulate_segmenter(&frame, profile, seed, i as u64, &mut prediction);
                    accumulate(&mut tally.confusion, &frame.label, &prediction.label);
                    let (label, confidence) = (&prediction.label, &prediction.confidence);
                    tally.reliability.add(&frame.label, label, confidence);
                    simulate_segmenter_mapped(
                        &frame,
                        profile,
                        seed,
                        i as u64,
                        &IDENTITY_MAP,
                        &mut prediction,
                    );
                    let (label, raw) = (&prediction.label, &prediction.confidence);
                    tally.raw.add(&frame.label, label, raw);
                }
            }
            Ok(tallies)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let reports = profiles.iter().enumerate().map(|(p, &profile)| {
        let tally = per_room
            .iter()
            .fold(Tally::new(), |sum, room| sum.merge(&room[p]));
        let r = &tally.reliability;
        let bins = (0..ECE_BINS)
            .map(|k| {
                let n = r.count[k];
                ReliabilityBin {
                    range: [k as f64 / ECE_BINS as f64, (k + 1) as f64 / ECE_BINS as f64],
                    count: n,
                    accuracy: (n > 0).then(|| r.correct[k] as f64 / n as f64),
                    mean_confidence: (n > 0)
                        .then(|| r.confidence_sum[k] as f64 / (255.0 * n as f64)),
                }
            })
            .collect();
        SegmenterReport {
            profile,
            seeds: seeds.to_vec(),
            frames_per_room,
            image_size: [intrinsics.width, intrinsics.height],
            pixel_accuracy_percent: 100.0 * r.accuracy(),
            miou_percent: 100.0 * mean_iou_20(&tally.confusion),
            ece: r.ece(),
            bins,
            fitted_map: tally.raw.fit_map(),
        }
    });
    Ok(reports.collect())
}

/// Draws the reliability diagram of `report`: accuracy per confidence bin as bars against the
/// diagonal (perfect calibration), the pixel count of each bin above its bar.
pub fn plot_reliability(path: &Path, report: &SegmenterReport) -> Result<(), SynthError> {
    use crate::eval::plots::{font_registered, FONT_FAMILY};
    use plotters::prelude::*;
    let err = |e: &dyn std::fmt::Display| SynthError::Encode {
        path: path.into(),
        message: e.to_string(),
    };
    font_registered(path).map_err(|e| err(&e))?;
    let root = BitMapBackend::new(path, (720, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let title = format!(
        "{:?}: accuracy {:.1} %, mIoU {:.1} %, ECE {:.3}",
        report.profile, report.pixel_accuracy_percent, report.miou_percent, report.ece
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT_FAMILY, 20))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(52)
        .build_cartesian_2d(0f64..1f64, 0f64..1.08f64)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("confidence (bars: accuracy per bin, red: gap to the diagonal, labels: pixels)")
        .y_desc("accuracy")
        .label_style((FONT_FAMILY, 13))
        .draw()
        .map_err(|e| err(&e))?;
    let bars = report.bins.iter().filter_map(|b| {
        let mut bar = Rectangle::new(
            [(b.range[0], 0.0), (b.range[1], b.accuracy?)],
            RGBColor(70, 110, 180).filled(),
        );
        bar.set_margin(0, 0, 2, 2);
        Some(bar)
    });
    chart.draw_series(bars).map_err(|e| err(&e))?;
    let gaps = report.bins.iter().filter_map(|b| {
        let (accuracy, confidence) = (b.accuracy?, b.mean_confidence?);
        Some(Rectangle::new(
            [(b.range[0], accuracy), (b.range[1], confidence)],
            RGBColor(220, 80, 60).mix(0.35).filled(),
        ))
    });
    chart.draw_series(gaps).map_err(|e| err(&e))?;
    chart
        .draw_series(LineSeries::new(
            [(0.0, 0.0), (1.0, 1.0)],
            BLACK.stroke_width(2),
        ))
        .map_err(|e| err(&e))?
        .label("perfect calibration");
    let counts = report.bins.iter().filter(|b| b.count > 0).map(|b| {
        let text = match b.count {
            n if n >= 1_000_000 => format!("{:.1}M", n as f64 / 1e6),
            n if n >= 1_000 => format!("{:.0}k", n as f64 / 1e3),
            n => n.to_string(),
        };
        let y = b
            .accuracy
            .unwrap_or(0.0)
            .max(b.mean_confidence.unwrap_or(0.0));
        Text::new(text, (b.range[0] + 0.004, y + 0.02), (FONT_FAMILY, 11))
    });
    chart.draw_series(counts).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ece_is_the_count_weighted_gap() {
        let mut r = Reliability::new(10);
        // 100 pixels at confidence 255 (bin 9), 90 right; 100 at 128 (bin 5), 50 right.
        let gt = vec![5u8; 200];
        let predicted: Vec<u8> = (0..200)
            .map(|i| {
                if i < 90 || (100..150).contains(&i) {
                    5
                } else {
                    6
                }
            })
            .collect();
        let confidence: Vec<u8> = (0..200).map(|i| if i < 100 { 255 } else { 128 }).collect();
        r.add(&gt, &predicted, &confidence);
        // Pixels whose GT is no ScanNet class do not count.
        r.add(&[13], &[13], &[0]);
        assert_eq!(r.count.iter().sum::<u64>(), 200);
        let expected = 0.5 * 0.1 + 0.5 * (128.0 / 255.0 - 0.5f64).abs();
        assert!((r.ece() - expected).abs() < 1e-9, "{}", r.ece());
        assert!((r.accuracy() - 0.7).abs() < 1e-9);
    }

    #[test]
    fn fitted_map_is_monotone_and_pools_violators() {
        let mut r = Reliability::new(MAP_BINS);
        // Bin 3 more accurate than bin 4: pooled to their weighted mean; empty bins follow.
        for (bin, n, right) in [(3, 100, 80), (4, 300, 40), (10, 100, 90)] {
            let c = ((bin as f32 + 0.5) / MAP_BINS as f32 * 255.0) as u8;
            let gt = vec![1u8; n];
            let predicted: Vec<u8> = (0..n).map(|i| if i < right { 1 } else { 2 }).collect();
            r.add(&gt, &predicted, &vec![c; n]);
        }
        let map = r.fit_map();
        assert!(map.windows(2).all(|w| w[0] <= w[1]), "{map:?}");
        assert!((map[0] - 0.3).abs() < 1e-6 && (map[4] - 0.3).abs() < 1e-6);
        assert!((map[9] - 0.3).abs() < 1e-6 && (map[10] - 0.9).abs() < 1e-6);
        assert!((map[15] - 0.9).abs() < 1e-6);
    }
}
