//! `svseg demo`: the built-in default, offline. Renders procedural room 4 along a survey (turns
//! on standing spots covering its floor, 5 frames a second, so 400 frames see about 85 % of
//! its surface) at 320×240 (the training rooms' size; 640×480 takes 2.3× the CPU, mostly in
//! rendering) with the `typical` simulated 2D segmenter, then runs the engine (SVConv with the
//! shipped default weights, else `psf`, the best mode without weights, said on screen) and
//! `maxpool` (the 2D labels max-pooled into the map: what the engine must beat) over it, and
//! prints one block:
//! how much of the room was reconstructed, the 2D input's mIoU, both modes' mIoU and the gain.
//! Writes everything `svseg compare` writes: the table, the labelled maps side by side, the
//! curves, and each mode's mesh, evaluation and pictures in its own folder.

use super::compare::{compare_modes, Args as CompareArgs, ModeRow};
use super::synth::{run as synth, Args as SynthArgs};
use super::CliResult;
use crate::online;
use crate::synth::segmenter::Profile;
use crate::synth::trajectory::PathKind;
use clap::Parser;
use std::path::PathBuf;
use svseg_core::Mode;

/// Arguments of `svseg demo` (all optional).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder: `stream/` (the rendered frames), the comparison and one folder per mode.
    #[arg(long, default_value = "target/demo")]
    pub out: PathBuf,
    /// Frames to render and process.
    #[arg(long, default_value_t = 400)]
    pub frames: usize,
    /// Run integration and the Supervoxel-CNN on a GPU (see `svseg run --gpu`).
    #[arg(long)]
    pub gpu: bool,
}

/// The demo's procedural room (4.7 × 6.3 m, 61 primitives): the survey reconstructs 86 % of its
/// ground-truth points in 400 frames (rooms 0, 3 and 8: 84, 85 and 82 %).
const DEMO_ROOM: u64 = 4;

/// The demo's image size: a minute's work on 2 cores, where 640×480 takes 2.3× the CPU.
const DEMO_SIZE: (u32, u32) = (320, 240);

/// `svseg compare`'s arguments parsed from a command line, so the demo runs at the CLI's
/// defaults.
#[derive(Parser)]
struct CompareLine {
    #[command(flatten)]
    args: CompareArgs,
}

/// Runs the demo.
pub fn run(args: &Args) -> CliResult {
    let weights = online::default_weights();
    let engine = if weights.is_some() {
        Mode::SvConv
    } else {
        Mode::Psf
    };
    match &weights {
        Some(w) => println!("svseg demo: mode svconv with {}", w.display()),
        None => println!(
            "svseg demo: no default weights (weights/svconv-default.svw), so mode psf \
             (supervoxel Bayes fusion + CRF)"
        ),
    }
    let stream = args.out.join("stream");
    let info = synth(&SynthArgs {
        seed: DEMO_ROOM,
        out: stream.clone(),
        frames: args.frames,
        profile: Profile::Typical,
        gt_spacing_m: 0.02,
        path: Some(PathKind::Survey),
        fps: 5,
        width: DEMO_SIZE.0,
        height: DEMO_SIZE.1,
    })?;
    let modes = format!("{},{}", Mode::MaxPool.name(), engine.name());
    let mut words = vec![
        "compare".as_ref(),
        stream.as_os_str(),
        "--out".as_ref(),
        args.out.as_os_str(),
        "--modes".as_ref(),
        modes.as_ref(),
    ];
    if args.gpu {
        words.push("--gpu".as_ref());
    }
    let line = CompareLine::try_parse_from(words)?;
    let rows = compare_modes(&line.args)?;
    let [maxpool, ours] = &rows[..] else {
        return Err("the demo's comparison did not return its two modes".into());
    };
    print_headline(info.miou_2d_percent, maxpool, ours);
    println!("{}: {}", ours.mode, ours.compute);
    println!(
        "outputs in {}: compare.md, compare_map_top.png, compare_map_oblique.png, \
         compare_miou_over_frames.png; {}/ and {}/ each hold mesh.ply (labelled), \
         prediction.txt, classes.md, map_top.png, stage_times.png, frames.jsonl, ...",
        args.out.display(),
        args.out.join(ours.mode.as_str()).display(),
        args.out.join(maxpool.mode.as_str()).display(),
    );
    Ok(())
}

/// The demo's one block of figures (percent).
fn print_headline(miou_2d_percent: f64, maxpool: &ModeRow, ours: &ModeRow) {
    println!();
    println!(
        "  room reconstructed      {:5.1} % of its ground-truth points",
        100.0 * ours.reconstructed_share
    );
    println!("  2D segmenter (input)    mIoU {miou_2d_percent:5.1} % per pixel");
    println!(
        "  maxpool (2D labels)     mIoU {:5.1} % reconstructed part, {:5.1} % whole room",
        100.0 * maxpool.miou,
        100.0 * maxpool.miou_all
    );
    println!(
        "  {:<23} mIoU {:5.1} % reconstructed part, {:5.1} % whole room, {:.0} fps",
        ours.mode,
        100.0 * ours.miou,
        100.0 * ours.miou_all,
        ours.fps
    );
    println!(
        "  gain over maxpool       {:+5.1} mIoU points",
        100.0 * (ours.miou - maxpool.miou)
    );
    println!();
}
