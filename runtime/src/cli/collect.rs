//! `svseg collect <dataset> --out FILE [--mode svconv|svconv-no-bp|...]`: training samples
//! from a labelled stream (its 2D labels, `--labels-gt` or `--simulate PROFILE`) and its GT
//! points; see `svseg_runtime::collect`.

use super::run::{parse_mode, StreamArgs};
use super::CliResult;
use crate::collect::collect_samples;
use std::path::PathBuf;
use svseg_core::model::LabelWeighting;
use svseg_core::segment::Mode;

/// `--label-weighting` values.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum Weighting {
    /// One per labelled member voxel (the ablation).
    Count,
    /// `1 + max(W, 0)` per labelled member voxel, W the max-pooling confidence (the paper).
    Fusion,
    /// The members' fused Bayes posterior (the `psf` rule); labels are fused by Bayes.
    Posterior,
}

/// Arguments of `svseg collect`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub stream: StreamArgs,
    /// Samples file to write (`SVSEGSMP` format, see `svseg_core::model::samples`).
    #[arg(long)]
    pub out: PathBuf,
    /// The SVConv mode the samples are for (decides the supervoxels and feature groups).
    #[arg(long, value_parser = parse_mode, default_value = "svconv")]
    pub mode: Mode,
    /// Write the supervoxels that changed every N frames (and all of them at the end).
    #[arg(long, default_value_t = 10)]
    pub every: usize,
    /// Weighting of the label distribution P(s) in the features; the trained model keeps it.
    #[arg(long, value_enum, default_value = "fusion")]
    pub label_weighting: Weighting,
}

/// Runs the command and prints what was written.
pub fn run(args: &Args) -> CliResult {
    let weighting = match args.label_weighting {
        Weighting::Count => LabelWeighting::VoxelCount,
        Weighting::Fusion => LabelWeighting::FusionWeight,
        Weighting::Posterior => LabelWeighting::Posterior,
    };
    let spec = args.stream.spec(args.mode);
    let bar = indicatif::ProgressBar::new(spec.frames.unwrap_or(0) as u64);
    let report = collect_samples(&spec, args.every, weighting, &args.out, &mut || bar.inc(1))?;
    bar.finish_and_clear();
    println!(
        "{}: {} samples from {} frames ({} supervoxels without GT skipped); per class {:?}",
        args.out.display(),
        report.samples,
        report.frames,
        report.without_gt,
        report.per_class
    );
    Ok(())
}
