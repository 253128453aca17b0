//! `svseg synth`: a procedural room named by a seed, rendered to a labelled RGB-D stream.

use super::CliError;
use crate::synth::room::generate_room;
use crate::synth::sample::sample_surface;
use crate::synth::segmenter::Profile;
use crate::synth::stream::{room_path, write_stream, StreamOptions};
use crate::synth::trajectory::PathKind;
use crate::synth::write::StreamInfo;
use crate::synth::{raycast::raycast_frame, scaled_depth_intrinsics};
use std::path::PathBuf;

/// Arguments of `svseg synth`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Seed naming the room, the walk, the sensor noise and the segmenter's errors.
    #[arg(long)]
    pub seed: u64,
    /// Output folder (ScanNet exported-frames layout).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of frames (30 fps).
    #[arg(long, default_value_t = 300)]
    pub frames: usize,
    /// Simulated 2D segmenter profile.
    #[arg(long, value_enum, default_value_t = Profile::Typical)]
    pub profile: Profile,
    /// Spacing of the ground-truth surface points, metres.
    #[arg(long, default_value_t = 0.02)]
    pub gt_spacing_m: f32,
    /// Kind of camera path (default: drawn from the seed).
    #[arg(long, value_enum)]
    pub path: Option<PathKind>,
    /// Frames per second along the path: the camera moves at walking speed, so a lower rate
    /// covers more of the room in as many frames.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..=120))]
    pub fps: u32,
    /// Image width, pixels (ScanNet's depth intrinsics scaled to it).
    #[arg(long, default_value_t = 640, value_parser = clap::value_parser!(u32).range(16..=4096))]
    pub width: u32,
    /// Image height, pixels (ScanNet's depth intrinsics scaled to it).
    #[arg(long, default_value_t = 480, value_parser = clap::value_parser!(u32).range(16..=4096))]
    pub height: u32,
}

/// Builds, renders and writes the stream; returns what was written.
pub fn run(args: &Args) -> Result<StreamInfo, CliError> {
    let scene = generate_room(args.seed);
    let kind = args.path.unwrap_or(PathKind::for_seed(args.seed));
    let poses = room_path(&scene, kind, args.frames, args.fps as f32)?;
    let gt_points = sample_surface(&scene, args.gt_spacing_m);
    let intrinsics = scaled_depth_intrinsics(args.width, args.height);
    let options = StreamOptions {
        seed: args.seed,
        profile: args.profile,
        intrinsics,
    };
    let bar = indicatif::ProgressBar::new(poses.len() as u64);
    let render = |T_W_C: &svseg_core::Pose, frame: &mut crate::synth::RenderedFrame| {
        raycast_frame(&scene, &intrinsics, T_W_C, frame)
    };
    let info = write_stream(
        &args.out,
        "procedural",
        &render,
        &poses,
        &gt_points,
        &options,
        &mut |_| bar.inc(1),
    )?;
    bar.finish();
    println!(
        "room {} ({:.1} x {:.1} x {:.1} m, {} primitives, {} GT points): {} frames ({:?} path, {}x{}) in {}, 2D mIoU {:.1} % ({:?})",
        args.seed,
        scene.size_m.x,
        scene.size_m.y,
        scene.size_m.z,
        scene.primitives.len(),
        gt_points.positions_m.len(),
        info.frame_count,
        kind,
        args.width,
        args.height,
        args.out.display(),
        info.miou_2d_percent,
        args.profile
    );
    Ok(info)
}
