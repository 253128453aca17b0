//! `svseg render`: a labelled scan (ScanNet npy, Pointcept folder or PLY) splatted to a labelled
//! RGB-D stream along an automatic walk or given poses.

use super::CliResult;
use crate::points::read_points;
use crate::synth::scan::{read_poses, scan_walk};
use crate::synth::segmenter::Profile;
use crate::synth::splat::{splat_frame, SplatScene};
use crate::synth::stream::{write_stream, StreamOptions};
use crate::synth::{scannet_depth_intrinsics, RenderedFrame};
use std::path::PathBuf;

/// Arguments of `svseg render`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The scan: `<scene>_vert_all.npy`, a Pointcept folder or a PLY with a `label` property.
    #[arg(long)]
    pub scan: PathBuf,
    /// Output folder (ScanNet exported-frames layout).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of frames (default 300 for the automatic walk, all poses of a pose file).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Simulated 2D segmenter profile.
    #[arg(long, value_enum, default_value_t = Profile::Typical)]
    pub profile: Profile,
    /// Seed of the walk, the sensor noise and the segmenter's errors.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Camera-to-world poses: a file of 4x4 matrices or a ScanNet `pose/` folder.
    #[arg(long)]
    pub poses: Option<PathBuf>,
}

/// Reads, renders and writes the stream.
pub fn run(args: &Args) -> CliResult {
    let points = read_points(&args.scan)?;
    let scene = SplatScene::from_points(&points);
    let mut poses = match &args.poses {
        Some(path) => read_poses(path)?,
        None => scan_walk(
            &scene.positions_m,
            args.seed,
            args.frames.unwrap_or(300),
            &args.scan,
        )?,
    };
    poses.truncate(args.frames.unwrap_or(usize::MAX));
    let intrinsics = scannet_depth_intrinsics();
    let options = StreamOptions {
        seed: args.seed,
        profile: args.profile,
        intrinsics,
    };
    let bar = indicatif::ProgressBar::new(poses.len() as u64);
    let render = |T_W_C: &svseg_core::Pose, frame: &mut RenderedFrame| {
        splat_frame(&scene, &intrinsics, T_W_C, frame)
    };
    let source = args.scan.display().to_string();
    let info = write_stream(
        &args.out,
        &source,
        &render,
        &poses,
        &points,
        &options,
        &mut |_| bar.inc(1),
    )?;
    bar.finish();
    println!(
        "{}: {} points, {} frames in {}, 2D mIoU {:.1} % ({:?})",
        source,
        points.positions_m.len(),
        info.frame_count,
        args.out.display(),
        info.miou_2d_percent,
        args.profile
    );
    Ok(())
}
