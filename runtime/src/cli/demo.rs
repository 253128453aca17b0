//! `svseg demo`: the built-in default, offline. Renders procedural room 0 to a labelled stream
//! with the `typical` simulated 2D segmenter, runs the engine over it with max-pooling label
//! fusion (the most complete mode of this version: supervoxels, SVConv and CRF are not yet in
//! the engine loop), and writes the labelled mesh, the evaluation and the plots.

use super::run::{print_summary, run_stream, Args as RunArgs, Mode};
use super::synth::{run as synth, Args as SynthArgs};
use super::CliResult;
use crate::synth::segmenter::Profile;
use std::path::PathBuf;

/// Arguments of `svseg demo` (all optional).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder: `stream/` (the rendered frames) and the run's outputs.
    #[arg(long, default_value = "target/demo")]
    pub out: PathBuf,
    /// Frames to render and process.
    #[arg(long, default_value_t = 150)]
    pub frames: usize,
}

/// Runs the demo.
pub fn run(args: &Args) -> CliResult {
    println!(
        "svseg demo: procedural room 0, {} frames, 'typical' 2D labels; engine mode 'maxpool' \
         (TSDF fusion + max-pooling label fusion; the supervoxel/SVConv modes are not in the \
         engine yet)",
        args.frames
    );
    let stream = args.out.join("stream");
    synth(&SynthArgs {
        seed: 0,
        out: stream.clone(),
        frames: args.frames,
        profile: Profile::Typical,
        gt_spacing_m: 0.02,
    })?;
    let outcome = run_stream(&RunArgs {
        dataset: stream,
        out: args.out.clone(),
        mode: Mode::Maxpool,
        labels: None,
        labels_gt: false,
        simulate: None,
        seed: 0,
        label_map: None,
        gt: None,
        format: None,
        voxel_size_m: 0.01,
        keyframe_every: 10,
        frames: None,
        threads: None,
    })?;
    print_summary(&outcome);
    println!(
        "outputs in {}: mesh.ply (labelled), prediction.txt, classes.md, confusion.csv, \
         summary.json, class_iou.png, miou_over_frames.png, frames.jsonl",
        args.out.display()
    );
    Ok(())
}
