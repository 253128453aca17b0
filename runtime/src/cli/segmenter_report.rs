//! `svseg segmenter-report`: the simulated 2D segmenter scored on procedural rooms. Per profile
//! it writes `<out>/<profile>/segmenter.json` (2D pixel accuracy, mIoU, ECE, reliability bins
//! and the confidence map these rooms fit) and `<out>/<profile>/reliability.png`. Run on the
//! calibration rooms 500-599 it gives the maps stored in `segmenter.rs`; on 600 and up, held-out
//! figures.

use super::CliResult;
use crate::synth::scannet_depth_intrinsics;
use crate::synth::segmenter::calibration::{measure, plot_reliability};
use crate::synth::segmenter::Profile;
use std::path::PathBuf;
use svseg_core::Intrinsics;

/// Arguments of `svseg segmenter-report`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Profiles to score.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "good,typical,hard"
    )]
    pub profile: Vec<Profile>,
    /// Procedural room seeds: a list and ranges, e.g. `600,601` or `500-599`.
    #[arg(long, default_value = "600-602")]
    pub seeds: String,
    /// Frames per room, spread evenly over a 300-frame walk.
    #[arg(long, default_value_t = 12)]
    pub frames: usize,
    /// Render at 320 × 240 instead of 640 × 480 (the segmenter's errors scale with the image).
    #[arg(long)]
    pub half_resolution: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Seeds from `600,601` or `500-599` or a mix of both.
fn parse_seeds(text: &str) -> Result<Vec<u64>, String> {
    let mut seeds = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let bad = |_| format!("--seeds: `{part}` is not a seed or a range `a-b`");
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (
                    a.parse::<u64>().map_err(bad)?,
                    b.parse::<u64>().map_err(bad)?,
                );
                seeds.extend(a..=b);
            }
            None => seeds.push(part.parse().map_err(bad)?),
        }
    }
    if seeds.is_empty() {
        return Err("--seeds: no seeds".into());
    }
    Ok(seeds)
}

/// Renders the rooms, scores the profiles and writes their reports and plots.
pub fn run(args: &Args) -> CliResult {
    let seeds = parse_seeds(&args.seeds)?;
    let k = scannet_depth_intrinsics();
    let intrinsics = if args.half_resolution {
        Intrinsics {
            fx: k.fx / 2.0,
            fy: k.fy / 2.0,
            cx: (k.cx + 0.5) / 2.0 - 0.5,
            cy: (k.cy + 0.5) / 2.0 - 0.5,
            width: k.width / 2,
            height: k.height / 2,
        }
    } else {
        k
    };
    let reports = measure(&args.profile, &seeds, args.frames, &intrinsics)?;
    for report in &reports {
        let name = serde_json::to_value(report.profile)?;
        let dir = args.out.join(name.as_str().unwrap_or("profile"));
        std::fs::create_dir_all(&dir)?;
        std::fs::write(
            dir.join("segmenter.json"),
            serde_json::to_string_pretty(report)?,
        )?;
        plot_reliability(&dir.join("reliability.png"), report)?;
        let map: Vec<String> = report
            .fitted_map
            .iter()
            .map(|v| format!("{v:.4}"))
            .collect();
        println!(
            "{:?}: pixel accuracy {:.1} %, mIoU {:.1} %, ECE {:.4} over {} rooms x {} frames at {}x{}; in {}\n  fitted map: [{}]",
            report.profile,
            report.pixel_accuracy_percent,
            report.miou_percent,
            report.ece,
            seeds.len(),
            args.frames,
            intrinsics.width,
            intrinsics.height,
            dir.display(),
            map.join(", ")
        );
    }
    Ok(())
}
