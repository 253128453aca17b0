//! `svseg collect <dataset> --out FILE [--mode svconv|svconv-no-bp|...]`: training samples
//! from a labelled stream (its 2D labels, `--labels-gt` or `--simulate PROFILE`) and its GT
//! points; see `svseg_runtime::collect`.

use super::run::{parse_mode, StreamArgs};
use super::CliResult;
use crate::collect::collect_samples;
use std::path::PathBuf;
use svseg_core::segment::Mode;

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
}

/// Runs the command and prints what was written.
pub fn run(args: &Args) -> CliResult {
    let report = collect_samples(&args.stream.spec(args.mode), args.every, &args.out)?;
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
