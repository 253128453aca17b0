//! `svseg fuse <dataset> --out DIR`: TSDF fusion of a whole RGB-D sequence, writing the mesh
//! and a JSON-lines report with one line per frame. A run that fuses no frame, or skips more
//! than half (`online::MAX_SKIPPED_SHARE`), is an error and writes no mesh. A stream without
//! poses is fused with tracking on (`online::track_when_poseless`).

use super::CliResult;
use crate::dataset::{self, Format, FrameBuffers};
use crate::eval::trajectory::{write_trajectory, Trajectory};
use crate::mesh_io::write_mesh_ply;
use crate::online::EvictTo;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use svseg_core::engine::{Engine, StdClock};
use svseg_core::extract::marching_cubes;
use svseg_core::segment::Mode;
use svseg_core::track::{Lost, TrackingConfig};
use svseg_core::Config;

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
    /// When the map passes 85 % of `--max-blocks`, evict the blocks farthest from the camera
    /// to memory and read them back when the camera returns; the mesh covers every block.
    #[arg(long)]
    pub evict: bool,
    /// `--evict` into this file (created empty) instead of memory.
    #[arg(long, value_name = "FILE")]
    pub evict_to: Option<PathBuf>,
    /// With `--evict`: blocks within this distance of the camera stay, metres [default: 5, or
    /// the least allowed: the depth range + the truncation + a block diagonal].
    #[arg(long)]
    pub keep_radius_m: Option<f32>,
    /// Fuse at most this many frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Worker threads, 1..=256 (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Estimate each frame's pose by frame-to-model tracking; the stream's poses then only
    /// anchor the first frame. A lost frame is not fused. A stream without poses is always
    /// tracked.
    #[arg(long)]
    pub track: bool,
    /// With tracking: weight of a photometric term against the fused colour (Open3D's hybrid
    /// odometry uses about 0.033); 0 tracks on depth alone.
    #[arg(long, default_value_t = 0.0)]
    pub photometric_weight: f32,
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
    map_blocks: u32,
    /// With `--track`: microseconds, ICP iterations, RMS residual (µm) and why it was lost.
    track_us: u64,
    track_iterations: u32,
    track_residual_um: u32,
    track_lost: Option<&'static str>,
    /// With `--evict`: blocks evicted and read back this frame, and held by the store after.
    evicted_blocks: u32,
    reloaded_blocks: u32,
    stored_blocks: u32,
}

/// The fusion-only engine configuration of `args`: depth integration (the max-pooling mode,
/// given no 2D labels), with tracking and eviction as asked.
fn config(args: &Args) -> Config {
    let mut config = Config::with_voxel_size(args.voxel_size_m);
    if let Some(n) = args.max_blocks {
        config.map.max_blocks = n;
    }
    config.segment.mode = Mode::MaxPool;
    config.tracking = args.track.then(|| TrackingConfig {
        photometric_weight: args.photometric_weight,
        ..TrackingConfig::default()
    });
    if args.evict || args.evict_to.is_some() {
        config.eviction = Some(crate::online::eviction_for(&config, args.keep_radius_m));
    }
    config
}

/// Runs the command.
pub fn run(args: &Args) -> CliResult {
    let mut config = config(args);
    config.validate()?;
    let pool = crate::online::thread_pool(args.threads)?;
    let mut sequence = dataset::open(&args.dataset, args.format)?;
    let poseless = crate::online::track_when_poseless(&mut config, sequence.has_poses());
    std::fs::create_dir_all(&args.out)?;
    let mut report = std::io::BufWriter::new(std::fs::File::create(args.out.join("frames.jsonl"))?);
    let mut engine = Engine::new(config, None, StdClock::default())?;
    let evict_to = args.evict_to.clone().map(EvictTo::File);
    if let Some(EvictTo::File(path)) = &evict_to {
        let store = crate::block_file::FileStore::create(path)
            .map_err(|e| format!("--evict-to {}: {e}", path.display()))?;
        engine.set_block_store(Box::new(store))?;
    }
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
    for index in 0..count {
        bar.inc(1);
        let reason;
        let line = match sequence.read_frame(index, &mut buffers) {
            Err(e) => {
                reason = e.to_string();
                skipped.push((index, reason.clone()));
                FrameLine {
                    skipped: Some(&reason),
                    ..FrameLine::empty(index, engine.map().live_block_count() as u32)
                }
            }
            Ok(()) => {
                let frame = buffers.frame(intrinsics, unit);
                let r = pool.install(|| engine.process(&frame, None))?;
                if r.track_lost.is_none() {
                    times_us.push(r.integrate_us);
                    if let Some(pose) = engine.pose() {
                        trajectory.push(index as f64, &pose);
                    }
                }
                FrameLine {
                    integration_us: r.integrate_us,
                    valid_pixels: r.integration.valid_pixels,
                    touched_blocks: r.integration.touched_blocks,
                    allocated_blocks: r.integration.allocated_blocks,
                    refused_blocks: r.integration.refused_blocks,
                    voxel_updates: r.integration.voxel_updates,
                    track_us: r.track_us,
                    track_iterations: r.track_iterations,
                    track_residual_um: r.track_residual_um,
                    track_lost: r.track_lost.map(Lost::name),
                    evicted_blocks: r.eviction.evicted_blocks,
                    reloaded_blocks: r.eviction.reloaded_blocks,
                    stored_blocks: r.eviction.stored_blocks,
                    ..FrameLine::empty(index, r.map_blocks)
                }
            }
        };
        serde_json::to_writer(&mut report, &line)?;
        report.write_all(b"\n")?;
    }
    bar.finish_and_clear();
    report.flush()?;
    crate::online::check_skipped(&args.dataset, count, &skipped)?;
    write_trajectory(&args.out.join("trajectory.txt"), &trajectory)?;
    let map = engine.whole_map()?;
    let mesh = marching_cubes(&map, 1);
    let mesh_path = args.out.join("mesh.ply");
    write_mesh_ply(&mesh_path, &mesh)?;
    times_us.sort_unstable();
    let median_ms = times_us
        .get(times_us.len() / 2)
        .map_or(0.0, |&t| t as f64 / 1e3);
    let blocks = map.live_block_count();
    println!(
        "fused {} of {count} frames ({} skipped) at {} m voxels: median {median_ms:.2} ms \
         per frame, {blocks} blocks ({:.0} MiB), mesh {} vertices / {} triangles -> {}",
        count - skipped.len(),
        skipped.len(),
        args.voxel_size_m,
        blocks as f64 * 8192.0 / (1 << 20) as f64,
        mesh.positions.len(),
        mesh.triangles.len(),
        mesh_path.display()
    );
    if poseless {
        println!("  {}", crate::online::POSELESS_LINE);
    }
    if let Some(store) = engine.block_store() {
        println!(
            "  eviction: map peak {} of {} blocks, {} stored at the end",
            engine.map().block_count(),
            engine.config().map.max_blocks,
            store.len()
        );
    }
    Ok(())
}

impl FrameLine<'_> {
    /// The line of a frame that fused nothing, with `map_blocks` blocks in the map.
    fn empty(frame: usize, map_blocks: u32) -> Self {
        FrameLine {
            frame,
            skipped: None,
            integration_us: 0,
            valid_pixels: 0,
            touched_blocks: 0,
            allocated_blocks: 0,
            refused_blocks: 0,
            voxel_updates: 0,
            map_blocks,
            track_us: 0,
            track_iterations: 0,
            track_residual_um: 0,
            track_lost: None,
            evicted_blocks: 0,
            reloaded_blocks: 0,
            stored_blocks: 0,
        }
    }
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
            evict: false,
            evict_to: None,
            keep_radius_m: None,
            frames: None,
            threads: Some(1),
            track: false,
            photometric_weight: 0.0,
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

    /// Ten kitchen frames without their pose files: tracked from the identity, every frame
    /// kept, and the trajectory within 2 cm of the dataset's poses after rigid alignment.
    #[test]
    fn a_stream_without_poses_is_tracked_from_the_identity() {
        use crate::eval::trajectory::{read_trajectory, trajectory_errors};
        let Some((_tmp, stream, args)) = copied_frames(10) else {
            return;
        };
        for i in 0..10 {
            std::fs::remove_file(stream.join(format!("frame-{i:06}.pose.txt"))).unwrap();
        }
        assert!(!dataset::open(&stream, None).unwrap().has_poses());
        run(&args).unwrap();
        let written = read_trajectory(&args.out.join("trajectory.txt")).unwrap();
        let indices: Vec<f64> = (0..10).map(f64::from).collect();
        assert_eq!(written.timestamps, indices, "no frame lost");
        let first = &written.poses[0];
        assert!(first.translation.vector.norm() < 1e-6 && first.rotation.angle() < 1e-6);

        let src = crate::dataset::test_support::seven_scenes_dir().unwrap();
        let mut sequence = dataset::open(&src, None).unwrap();
        let (mut truth, mut buffers) = (Trajectory::default(), FrameBuffers::new());
        for i in 0..10 {
            sequence.read_frame(i, &mut buffers).unwrap();
            truth.push(i as f64, &buffers.T_W_C);
        }
        let errors = trajectory_errors(&truth, &written, 1).unwrap();
        eprintln!("ATE over 10 poseless frames: {errors:?}");
        assert_eq!(errors.matched, 10);
        assert!(errors.ate_rmse_m < 0.02, "{errors:?}");
    }
}
