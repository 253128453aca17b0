//! The `svseg` command line. Each subcommand lives in `svseg_runtime::cli::<name>`.

use clap::{Parser, Subcommand};
use std::process::ExitCode;
use svseg_runtime::cli;

/// svseg: online 3D semantic segmentation of RGB-D streams.
#[derive(Parser)]
#[command(name = "svseg", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The built-in default: render a procedural room and run the engine over it (offline).
    Demo(cli::demo::Args),
    /// TSDF-fuse an RGB-D sequence; write mesh.ply and frames.jsonl.
    Fuse(cli::fuse::Args),
    /// Score predictions against labelled GT points (ScanNet protocol) and write a report.
    Eval(cli::eval::Args),
    /// Score a camera trajectory against ground truth (TUM files): ATE after rigid alignment,
    /// RPE over a frame step.
    EvalTrajectory(cli::eval_trajectory::Args),
    /// Run the online engine over a stream with its 2D labels; write the labelled mesh and,
    /// with ground truth, the benchmark file and the evaluation.
    Run(cli::run::Args),
    /// Write SVConv training samples from a labelled stream (the engine without its network).
    Collect(cli::collect::Args),
    /// Run several modes on one stream; write one table (mAcc, mIoU, fps per mode) and a plot.
    Compare(cli::compare::Args),
    /// Fuse a stream and cluster its surface into supervoxels; write a PLY coloured by
    /// supervoxel and the quality metrics.
    Supervoxels(cli::supervoxels::Args),
    /// Render a procedural room (named by a seed) to a labelled RGB-D stream.
    Synth(cli::synth::Args),
    /// Render a labelled scan to a labelled RGB-D stream by surfel splatting.
    Render(cli::render::Args),
    /// Score the simulated 2D segmenter on procedural rooms: pixel accuracy, mIoU, calibration
    /// (ECE, reliability plot) and the confidence map the rooms fit.
    SegmenterReport(cli::segmenter_report::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Demo(args) => cli::demo::run(args),
        Command::Fuse(args) => cli::fuse::run(args),
        Command::Eval(args) => cli::eval::run(args),
        Command::EvalTrajectory(args) => cli::eval_trajectory::run(args),
        Command::Run(args) => cli::run::run(args),
        Command::Compare(args) => cli::compare::run(args),
        Command::Collect(args) => cli::collect::run(args),
        Command::Supervoxels(args) => cli::supervoxels::run(args),
        Command::Synth(args) => cli::synth::run(args).map(drop),
        Command::Render(args) => cli::render::run(args),
        Command::SegmenterReport(args) => cli::segmenter_report::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("svseg: error: {e}");
            let mut source = e.source();
            while let Some(s) = source {
                eprintln!("  caused by: {s}");
                source = s.source();
            }
            ExitCode::FAILURE
        }
    }
}
