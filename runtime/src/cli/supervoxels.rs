//! `svseg supervoxels <dataset> --out DIR`: fuse a stream, cluster its surface progressively,
//! and write a PLY coloured by supervoxel and the quality metrics as JSON. Ground truth for
//! purity, boundary recall and under-segmentation is the per-pixel GT (`label-nyu40/`) fused
//! into the voxels by max-pooling; without it those metrics are written as `null` and only the
//! sizes (`sizes`: count, assigned voxels, mean and CV over every assigned voxel) are given.
//! Frames the reader rejects are reported on stderr, skipped and counted (`frames_skipped`); a
//! run that processes none, or skips more than half, is an error and writes nothing. With
//! `--track`, or for a stream without poses, each frame's pose is tracked against the map
//! (`svseg_core::track`); a frame whose tracking is lost is not fused (`frames_lost`).

use super::CliResult;
use crate::dataset::{self, Format, FrameBuffers};
use crate::points::write_points_ply;
use crate::sv_metrics::{supervoxel_metrics, supervoxel_points, supervoxel_sizes};
use std::path::PathBuf;
use svseg_core::integrate::Integrator;
use svseg_core::labels::{LabelFuser, LabelFusionMode, LabelImage};
use svseg_core::supervoxel::{ClusterMethod, Supervoxels};
use svseg_core::track::{Tracker, TrackingConfig};
use svseg_core::{Config, Pose, VoxelMap};

/// Clustering method of `svseg supervoxels`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// Lin et al. 2018 boundary-preserving clustering (the paper's).
    Bp,
    /// VCCS (Papon et al. 2013), the "w/o BP" ablation.
    Vccs,
}

/// Arguments of `svseg supervoxels`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset folder or `.sens` file.
    pub dataset: PathBuf,
    /// Output folder: `supervoxels.ply`, `metrics.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Clustering method.
    #[arg(long, value_enum, default_value = "bp")]
    pub method: Method,
    /// Supervoxel size R, metres: at most 4 m and 1..=256 voxels.
    #[arg(long, default_value_t = 0.25)]
    pub supervoxel_size_m: f32,
    /// Voxel edge length, metres.
    #[arg(long, default_value_t = 0.02)]
    pub voxel_size_m: f32,
    /// Capacity of the block arena (8 KiB per block), 1..=2^28 [default: 65536].
    #[arg(long)]
    pub max_blocks: Option<u32>,
    #[command(flatten)]
    pub overrides: crate::online::SupervoxelOverrides,
    /// Override format detection.
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Process at most this many frames.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Estimate each frame's pose by frame-to-model tracking, as `run --track` does (on for a
    /// stream without poses).
    #[arg(long)]
    pub track: bool,
}

/// Runs the command.
pub fn run(args: &Args) -> CliResult {
    let mut config = Config::with_voxel_size(args.voxel_size_m);
    if let Some(n) = args.max_blocks {
        config.map.max_blocks = n;
    }
    config.supervoxel.supervoxel_size_m = args.supervoxel_size_m;
    args.overrides.apply(&mut config.supervoxel);
    config.labels.keyframes.every_n_frames = 1;
    config.tracking = args.track.then(TrackingConfig::default);
    config.validate()?;
    let mut sequence = dataset::open(&args.dataset, args.format)?;
    if crate::online::track_when_poseless(&mut config, sequence.has_poses()) {
        eprintln!("{}", crate::online::POSELESS_LINE);
    }
    let mut tracker = config.tracking.as_ref().map(|t| (Tracker::new(), t));
    let mut T_W_last: Option<Pose> = None;
    let mut lost = 0usize;
    let mut map = VoxelMap::new(&config.map)?;
    let mut integrator = Integrator::new(map.capacity())?;
    let mut labels = LabelFuser::new(&config.labels, LabelFusionMode::MaxPool)?;
    let method = match args.method {
        Method::Bp => ClusterMethod::BoundaryPreserving,
        Method::Vccs => ClusterMethod::Vccs,
    };
    let mut supervoxels =
        Supervoxels::new(&config.supervoxel, method, map.capacity(), labels.classes())?;
    let (k, unit) = (sequence.intrinsics(), sequence.depth_unit_m());
    let mut buffers = FrameBuffers::new();
    let count = args
        .frames
        .map_or(sequence.len(), |n| n.min(sequence.len()));
    let bar = indicatif::ProgressBar::new(count as u64);
    let mut times_ms = Vec::with_capacity(count);
    let mut skipped = Vec::new();
    for index in 0..count {
        bar.inc(1);
        if let Err(e) = sequence.read_frame(index, &mut buffers) {
            bar.suspend(|| eprintln!("frame {index} skipped: {e}"));
            skipped.push((index, e.to_string()));
            continue;
        }
        let mut frame = buffers.frame(k, unit);
        if let (Some((tracker, tracking)), Some(last)) = (&mut tracker, &T_W_last) {
            let r = tracker.track(&map, &frame, last, &config.integration, tracking)?;
            if let Some(why) = r.lost {
                bar.suspend(|| eprintln!("frame {index} not fused: tracking {}", why.name()));
                lost += 1;
                continue;
            }
            frame.T_W_C = r.T_W_C;
        }
        T_W_last = Some(frame.T_W_C);
        integrator.integrate_depth(&mut map, &frame, &config.integration)?;
        let gt = buffers.labels_gt.as_deref().map(|ids| LabelImage {
            ids,
            confidence: None,
        });
        labels.fuse_labels(
            &mut map,
            &frame,
            gt.as_ref(),
            &config.labels,
            &config.integration,
        )?;
        let start = std::time::Instant::now();
        supervoxels.update(&mut map, integrator.touched_blocks());
        times_ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    bar.finish_and_clear();
    crate::online::check_skipped(&args.dataset, count, &skipped)?;
    std::fs::create_dir_all(&args.out)?;
    write_points_ply(&args.out.join("supervoxels.ply"), &supervoxel_points(&map))?;
    let metrics = supervoxel_metrics(&map, |_, v| v.label);
    let sizes = supervoxel_sizes(&map);
    let labelled = metrics.voxels > 0;
    times_ms.sort_by(f64::total_cmp);
    let median_ms = times_ms.get(times_ms.len() / 2).copied().unwrap_or(0.0);
    let json = serde_json::json!({
        "method": format!("{:?}", args.method),
        "supervoxel_size_m": decimal(args.supervoxel_size_m),
        "voxel_size_m": decimal(args.voxel_size_m),
        "recluster_changes": decimal(config.supervoxel.recluster_changes),
        "recluster_thickness_m": decimal(config.supervoxel.recluster_thickness_m),
        "drift_test_period_scans": config.supervoxel.drift_test_period_scans,
        "frames": count,
        "frames_skipped": skipped.len(),
        "frames_lost": lost,
        "median_update_ms": median_ms,
        "metrics": labelled.then_some(metrics),
        "sizes": sizes,
    });
    std::fs::write(
        args.out.join("metrics.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )?;
    let quality = match labelled {
        true => format!(
            "purity {:.4}, boundary recall {:.4}, under-segmentation {:.4}",
            metrics.label_purity, metrics.boundary_recall, metrics.undersegmentation_error
        ),
        false => "no ground-truth labels".to_string(),
    };
    println!(
        "{} of {count} frames, {:?}: {} supervoxels, {quality}, size CV {:.3}; \
         median update {median_ms:.1} ms -> {}",
        count - skipped.len(),
        args.method,
        sizes.count,
        sizes.size_cv,
        args.out.display()
    );
    Ok(())
}

/// `x` as the f64 of its shortest decimal form, so 0.02 is written as 0.02 and not as
/// 0.019999999552965164 (the f32's exact value).
fn decimal(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(f64::from(x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::test_support::{copy_seven_scenes, seven_scenes_dir};

    fn args(dataset: PathBuf, out: PathBuf, track: bool) -> Args {
        Args {
            dataset,
            out,
            method: Method::Bp,
            supervoxel_size_m: 0.25,
            voxel_size_m: 0.04,
            max_blocks: None,
            overrides: crate::online::SupervoxelOverrides::default(),
            format: None,
            frames: None,
            track,
        }
    }

    fn metrics(out: &std::path::Path) -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap()
    }

    /// Thirty kitchen frames without their pose files are tracked (none lost, anchored at the
    /// identity), and their supervoxels cover as many voxels, within 3 %, as those of the same
    /// frames at their poses relative to the first; so do `--track`'s on the posed frames. The
    /// check can fail: the frames all posed at the identity (what an untracked poseless stream
    /// would fuse) smear the surface over 20 % more voxels.
    #[test]
    fn a_stream_without_poses_is_tracked_and_clusters_as_the_posed_one() {
        let Some(src) = seven_scenes_dir() else {
            return;
        };
        let tmp = tempfile::tempdir().unwrap();
        let dirs = ["relative", "poseless", "identity"].map(|name| tmp.path().join(name));
        for dir in &dirs {
            std::fs::create_dir(dir).unwrap();
            copy_seven_scenes(&src, dir, FRAMES);
        }
        let pose = |i: u32| format!("frame-{i:06}.pose.txt");
        let (mut sequence, mut buffers) = (dataset::open(&src, None).unwrap(), FrameBuffers::new());
        let mut read = |i: u32| {
            sequence.read_frame(i as usize, &mut buffers).unwrap();
            buffers.T_W_C.to_homogeneous().cast::<f64>()
        };
        let write = |dir: &PathBuf, i: u32, m: nalgebra::Matrix4<f64>| {
            let rows = m
                .row_iter()
                .map(|r| format!("{} {} {} {}\n", r[0], r[1], r[2], r[3]));
            std::fs::write(dir.join(pose(i)), rows.collect::<String>()).unwrap();
        };
        let T_0_W = read(0).try_inverse().unwrap();
        for i in 0..FRAMES {
            let T_W_i = read(i);
            write(&dirs[0], i, T_0_W * T_W_i);
            std::fs::remove_file(dirs[1].join(pose(i))).unwrap();
            write(&dirs[2], i, nalgebra::Matrix4::identity());
        }
        let runs = [(0, false), (1, false), (2, false), (0, true)].map(|(d, track)| {
            let out = tmp.path().join(format!("out-{d}-{track}"));
            run(&args(dirs[d].clone(), out.clone(), track)).unwrap();
            metrics(&out)
        });
        let voxels = |m: &serde_json::Value| m["sizes"]["voxels"].as_u64().unwrap() as f64;
        let off = |m: &serde_json::Value| voxels(m) / voxels(&runs[0]) - 1.0;
        assert!(voxels(&runs[0]) > 1000.0, "{}", runs[0]);
        for tracked in [&runs[1], &runs[3]] {
            assert_eq!(tracked["frames_lost"], 0, "{tracked}");
            assert!(off(tracked).abs() <= 0.03, "{tracked} vs {}", runs[0]);
        }
        assert!(off(&runs[2]) > 0.1, "{} vs {}", runs[2], runs[0]);
    }

    const FRAMES: u32 = 30;
}
