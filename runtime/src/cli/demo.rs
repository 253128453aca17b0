//! `svseg demo`: the built-in default, offline. Renders procedural room 0 to a labelled stream
//! with the `typical` simulated 2D segmenter and runs the full pipeline over it: SVConv with the
//! shipped default weights when they exist, else the best mode available without weights
//! (`psf`: supervoxels, supervoxel Bayes fusion and the CRF), said on screen. Writes the
//! labelled mesh, the evaluation, the plots and pictures of the labelled map.

use super::run::{print_summary, run_stream};
use super::synth::{run as synth, Args as SynthArgs};
use super::CliResult;
use crate::online::{self, RunSpec};
use crate::synth::segmenter::Profile;
use std::path::PathBuf;
use svseg_core::segment::Mode;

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
    let weights = online::default_weights();
    let mode = if weights.is_some() {
        Mode::SvConv
    } else {
        Mode::Psf
    };
    match &weights {
        Some(w) => println!(
            "svseg demo: procedural room 0, {} frames, 'typical' 2D labels; mode svconv with {}",
            args.frames,
            w.display()
        ),
        None => println!(
            "svseg demo: procedural room 0, {} frames, 'typical' 2D labels; no default weights \
             (weights/svconv-default.svw), so mode psf (supervoxel Bayes fusion + CRF)",
            args.frames
        ),
    }
    let stream = args.out.join("stream");
    synth(&SynthArgs {
        seed: 0,
        out: stream.clone(),
        frames: args.frames,
        profile: Profile::Typical,
        gt_spacing_m: 0.02,
        path: None,
        width: 640,
        height: 480,
    })?;
    let mut spec = RunSpec::new(stream, mode);
    spec.weights = weights;
    spec.frames = Some(args.frames);
    let outcome = run_stream(&spec, &args.out)?;
    print_summary(&outcome);
    println!(
        "outputs in {}: mesh.ply (labelled), prediction.txt, classes.md, confusion.csv, \
         summary.json, class_iou.png, miou_over_frames.png, stage_times.png, map_top.png, \
         map_oblique.png, frames.jsonl",
        args.out.display()
    );
    Ok(())
}
