//! `svseg fuse <dataset> --out DIR`: TSDF fusion of a whole RGB-D sequence, writing the mesh
//! and a JSON-lines report with one line per frame. A run that fuses no frame, or skips more
//! than half (`online::MAX_SKIPPED_SHARE`), is an error and writes no mesh.

use super::CliResult;
use crate::dataset::{self, Format, FrameBuffers};
use crate::eval::trajectory::{write_trajectory, Trajectory};
use crate::mesh_io::write_mesh_ply;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;
use svseg_core::extract::marching_cubes;
use svseg_core::integrate::Integrator;
use svseg_core::track::{Lost, Tracker, TrackingConfig};
use svseg_core::{Config, VoxelMap};

/// Arguments of `svseg fuse`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset folder or `.sens` file (format detected unless `--format` is given).
    pub dataset: PathBuf,
    /// Output folder (created): `mesh.ply`, `frames.jsonl`, `trajectory.txt` (the poses
    /// fused, TUM format, timestamps = frame indices).
    #[arg(long)]
    pub out: PathBuf,
    /// Override format detection.
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Voxel edge length, metres (truncation stays 4 voxels).
    #[arg(long, default_value_t = 0.01)]
    pub voxel_size_m: f32,
    /// Capacity of the block arena (8 KiB per block), 1..=2^28 [default: 65536].
    #[arg(long)]
    pub max_blocks: Option<u32>,
    /// Fuse at most this many frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Worker threads, 1..=256 (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Estimate each frame's pose by frame-to-model tracking; the stream's poses then only
    /// anchor the first frame. A lost frame is not fused.
    #[arg(long)]
    pub track: bool,
}

/// One line of `frames.jsonl`.
#[derive(Serialize)]
struct FrameLine<'a> {
    frame: usize,
    /// Why the frame was skipped (a reader error such as a lost-tracking pose), if it was.
    skipped: Option<&'a str>,
    integration_us: u64,
    valid_pixels: u32,
    touched_blocks: u32,
    allocated_blocks: u32,
    refused_blocks: u32,
    voxel_updates: u64,
    map_blocks: usize,
    /// With `--track`: microseconds, ICP iterations, RMS residual (µm) and why it was lost.
    track_us: u64,
    track_iterations: u32,
    track_residual_um: u32,
    track_lost: Option<&'static str>,
}

/// Runs the command.
pub fn run(args: &Args) -> CliResult {
    let mut config = Config::with_voxel_size(args.voxel_size_m);
    if let Some(n) = args.max_blocks {
        config.map.max_blocks = n;
    }
    config.validate()?;
    let pool = crate::online::thread_pool(args.threads)?;
    let mut sequence = dataset::open(&args.dataset, args.format)?;
    std::fs::create_dir_all(&args.out)?;
    let mut report = std::io::BufWriter::new(std::fs::File::create(args.out.join("frames.jsonl"))?);
    let mut map = VoxelMap::new(&config.map)?;
    let mut integrator = Integrator::new(map.capacity())?;
    let mut buffers = FrameBuffers::new();
    let count = args
        .frames
        .map_or(sequence.len(), |n| n.min(sequence.len()));
    let bar = ProgressBar::new(count as u64).with_style(ProgressStyle::with_template(
        "{bar:40} {pos}/{len} frames {per_sec} eta {eta}",
    )?);
    let (intrinsics, unit) = (sequence.intrinsics(), sequence.depth_unit_m());
    let mut times_us = Vec::with_capacity(count);
    let mut skipped = Vec::new();
    let mut trajectory = Trajectory::default();
    let tracking = TrackingConfig::default();
    let mut tracker = args.track.then(Tracker::new);
    let mut last_pose = None;
    for index in 0..count {
        bar.inc(1);
        let mut line = FrameLine {
            frame: index,
            skipped: None,
            integration_us: 0,
            valid_pixels: 0,
            touched_blocks: 0,
            allocated_blocks: 0,
            refused_blocks: 0,
            voxel_updates: 0,
            map_blocks: map.block_count(),
            track_us: 0,
            track_iterations: 0,
            track_residual_um: 0,
            track_lost: None,
        };
        let reason;
        match sequence.read_frame(index, &mut buffers) {
            Err(e) => {
                reason = e.to_string();
                line.skipped = Some(&reason);
                skipped.push((index, reason.clone()));
            }
            Ok(()) => {
                let mut frame = buffers.frame(intrinsics, unit);
                let anchored = map.block_count() > 0;
                if let (Some(tracker), Some(last), true) = (&mut tracker, last_pose, anchored) {
                    let start = Instant::now();
                    let r = pool.install(|| {
                        tracker.track(&map, &frame, &last, &config.integration, &tracking)
                    })?;
                    line.track_us = start.elapsed().as_micros() as u64;
                    line.track_iterations = r.iterations;
                    line.track_residual_um = (r.residual_m * 1e6).round() as u32;
                    line.track_lost = r.lost.map(Lost::name);
                    frame.T_W_C = r.T_W_C;
                }
                if line.track_lost.is_some() {
                    serde_json::to_writer(&mut report, &line)?;
                    report.write_all(b"\n")?;
                    continue;
                }
                last_pose = Some(frame.T_W_C);
                let start = Instant::now();
                let r = pool.install(|| {
                    integrator.integrate_depth(&mut map, &frame, &config.integration)
                })?;
                line.integration_us = start.elapsed().as_micros() as u64;
                times_us.push(line.integration_us);
                line.valid_pixels = r.valid_pixels;
                line.touched_blocks = r.touched_blocks;
                line.allocated_blocks = r.allocated_blocks;
                line.refused_blocks = r.refused_blocks;
                line.voxel_updates = r.voxel_updates;
                line.map_blocks = map.block_count();
                trajectory.push(index as f64, &frame.T_W_C);
            }
        }
        serde_json::to_writer(&mut report, &line)?;
        report.write_all(b"\n")?;
    }
    bar.finish_and_clear();
    report.flush()?;
    crate::online::check_skipped(&args.dataset, count, &skipped)?;
    write_trajectory(&args.out.join("trajectory.txt"), &trajectory)?;
    let mesh = marching_cubes(&map, 1);
    let mesh_path = args.out.join("mesh.ply");
    write_mesh_ply(&mesh_path, &mesh)?;
    times_us.sort_unstable();
    let median_ms = times_us
        .get(times_us.len() / 2)
        .map_or(0.0, |&t| t as f64 / 1e3);
    println!(
        "fused {} of {count} frames ({} skipped) at {} m voxels: median {median_ms:.2} ms \
         per frame, {} blocks ({:.0} MiB), mesh {} vertices / {} triangles -> {}",
        count - skipped.len(),
        skipped.len(),
        args.voxel_size_m,
        map.block_count(),
        map.block_count() as f64 * 8192.0 / (1 << 20) as f64,
        mesh.positions.len(),
        mesh.triangles.len(),
        mesh_path.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first `n` 7-Scenes frames copied into a temporary folder, and `fuse` arguments for
    /// it at 4 cm on 1 thread; `None` without ../shared/data.
    fn copied_frames(n: u32) -> Option<(tempfile::TempDir, PathBuf, Args)> {
        let src = crate::dataset::test_support::seven_scenes_dir()?;
        let tmp = tempfile::tempdir().unwrap();
        let stream = tmp.path().join("stream");
        std::fs::create_dir(&stream).unwrap();
        crate::dataset::test_support::copy_seven_scenes(&src, &stream, n);
        let args = Args {
            dataset: stream.clone(),
            out: tmp.path().join("out"),
            format: None,
            voxel_size_m: 0.04,
            max_blocks: None,
            frames: None,
            threads: Some(1),
            track: false,
        };
        Some((tmp, stream, args))
    }

    #[test]
    fn a_run_that_fuses_no_frame_fails_and_writes_no_mesh() {
        let Some((_tmp, stream, args)) = copied_frames(2) else {
            return;
        };
        for i in 0..2 {
            std::fs::write(stream.join(format!("frame-{i:06}.depth.png")), b"garbage").unwrap();
        }
        let err = run(&args).unwrap_err();
        let stream_error = err.downcast_ref::<crate::online::StreamError>();
        assert!(
            matches!(
                stream_error,
                Some(crate::online::StreamError::NoFrames { frames: 2, .. })
            ),
            "{err}"
        );
        assert!(!args.out.join("mesh.ply").exists());
        assert!(
            args.out.join("frames.jsonl").is_file(),
            "the per-frame reasons stay"
        );
    }

    /// `trajectory.txt` holds the pose of every fused frame (TUM format, frame indices as
    /// timestamps): the dataset's poses within the printed digits, so its ATE against the
    /// same poses is 0.
    #[test]
    fn fuse_writes_the_fused_poses_as_a_tum_trajectory() {
        use crate::eval::trajectory::{read_trajectory, trajectory_errors};
        let Some((_tmp, stream, args)) = copied_frames(4) else {
            return;
        };
        run(&args).unwrap();
        let written = read_trajectory(&args.out.join("trajectory.txt")).unwrap();
        assert_eq!(written.timestamps, [0.0, 1.0, 2.0, 3.0]);
        let mut sequence = dataset::open(&stream, None).unwrap();
        let mut truth = Trajectory::default();
        let mut buffers = FrameBuffers::new();
        for i in 0..4 {
            sequence.read_frame(i, &mut buffers).unwrap();
            truth.push(i as f64, &buffers.T_W_C);
        }
        for (a, b) in written.poses.iter().zip(&truth.poses) {
            assert!((a.translation.vector - b.translation.vector).norm() < 2e-6);
            assert!(a.rotation.angle_to(&b.rotation) < 1e-6);
        }
        let errors = trajectory_errors(&truth, &written, 1).unwrap();
        assert!(errors.ate_rmse_m < 2e-6, "{errors:?}");
    }
}
