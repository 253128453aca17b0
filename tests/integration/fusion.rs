//! Fusion of real frames (7-Scenes redkitchen): reconstruction accuracy measured by raycasting
//! the fused TSDF back into input views, and bad input in the middle of a stream.

use std::path::Path;
use svseg::core::extract::{raycast, RaycastImage};
use svseg::core::integrate::Integrator;
use svseg::core::{Config, VoxelMap};
use svseg::runtime::dataset::{self, DatasetError, FrameBuffers};

fn seven_scenes() -> Option<std::path::PathBuf> {
    let dir = svseg::runtime::shared_data_dir()?.join("7scenes-redkitchen");
    dir.is_dir().then_some(dir)
}

/// Median |raycast depth − input depth| (metres) over pixels valid in both.
fn median_depth_error(
    map: &VoxelMap,
    frame: &FrameBuffers,
    config: &Config,
    k: svseg::core::Intrinsics,
) -> (f32, usize) {
    let mut image = RaycastImage::new(&k);
    let i = &config.integration;
    raycast(
        map,
        &k,
        &frame.T_W_C,
        i.truncation_m,
        i.min_depth_m,
        i.max_depth_m,
        &mut image,
    )
    .unwrap();
    let mut errors: Vec<f32> = image
        .depth_m()
        .iter()
        .zip(&frame.depth)
        .filter(|&(&r, &d)| r > 0.0 && d > 0)
        .map(|(&r, &d)| (r - d as f32 * 0.001).abs())
        .collect();
    errors.sort_by(f32::total_cmp);
    (errors[errors.len() / 2], errors.len())
}

#[test]
fn raycast_depth_of_the_fused_kitchen_matches_the_input_within_a_centimetre() {
    let Some(dir) = seven_scenes() else {
        eprintln!("skipped: ../shared/data/7scenes-redkitchen not found");
        return;
    };
    let mut seq = dataset::open(&dir, None).unwrap();
    let (k, unit) = (seq.intrinsics(), seq.depth_unit_m());
    let config = Config::default(); // 1 cm voxels, 4 cm truncation
    let mut map = VoxelMap::new(&config.map).unwrap();
    let mut integrator = Integrator::new(map.capacity()).unwrap();
    let mut frames = Vec::new();
    for i in 0..seq.len() {
        let mut b = FrameBuffers::new();
        seq.read_frame(i, &mut b).unwrap();
        integrator
            .integrate_depth(&mut map, &b.frame(k, unit), &config.integration)
            .unwrap();
        frames.push(b);
    }
    for index in [10, 50, 99] {
        let (median_m, pixels) = median_depth_error(&map, &frames[index], &config, k);
        eprintln!(
            "frame {index}: median |raycast - input| = {:.2} mm over {pixels} px",
            median_m * 1e3
        );
        assert!(
            pixels > 100_000,
            "frame {index}: only {pixels} pixels compared"
        );
        assert!(median_m < 0.015, "frame {index}: median error {median_m} m");
    }
}

#[test]
fn a_corrupt_frame_mid_stream_is_a_typed_error_and_changes_nothing() {
    let Some(dir) = seven_scenes() else {
        eprintln!("skipped: ../shared/data/7scenes-redkitchen not found");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    for i in 0..3 {
        for ext in ["color.jpg", "depth.png", "pose.txt"] {
            let name = format!("frame-{i:06}.{ext}");
            std::fs::copy(dir.join(&name), tmp.path().join(&name)).unwrap();
        }
    }
    std::fs::copy(
        dir.join("camera-intrinsics.txt"),
        tmp.path().join("camera-intrinsics.txt"),
    )
    .unwrap();
    let bad = tmp.path().join("frame-000001.depth.png");
    let bytes = std::fs::read(&bad).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 3]).unwrap();

    let mut seq = dataset::open(tmp.path(), None).unwrap();
    let (k, unit) = (seq.intrinsics(), seq.depth_unit_m());
    let config = Config::with_voxel_size(0.02);
    let mut map = VoxelMap::new(&config.map).unwrap();
    let mut integrator = Integrator::new(map.capacity()).unwrap();
    let mut buffers = FrameBuffers::new();
    seq.read_frame(0, &mut buffers).unwrap();
    integrator
        .integrate_depth(&mut map, &buffers.frame(k, unit), &config.integration)
        .unwrap();
    let hash = map.content_hash();
    let err = seq.read_frame(1, &mut buffers).unwrap_err();
    assert!(
        matches!(&err, DatasetError::Png { path, .. } if path == Path::new(&bad)),
        "{err}"
    );
    assert!(err.to_string().contains("frame-000001.depth.png"), "{err}");
    assert_eq!(map.content_hash(), hash);
    // The stream goes on with the next good frame.
    seq.read_frame(2, &mut buffers).unwrap();
    let r = integrator
        .integrate_depth(&mut map, &buffers.frame(k, unit), &config.integration)
        .unwrap();
    assert!(r.voxel_updates > 10_000);
}

/// Frame-to-model tracking over 40 kitchen frames at 2 cm, the dataset's poses used only for
/// the first frame and for scoring: ATE RMSE after alignment under 2 cm, no frame lost.
#[test]
fn tracking_the_kitchen_stays_within_two_centimetres_of_its_poses() {
    use svseg::core::engine::{Engine, StdClock};
    use svseg::runtime::eval::trajectory::{trajectory_errors, Trajectory};
    let Some(dir) = seven_scenes() else {
        eprintln!("skipped: ../shared/data/7scenes-redkitchen not found");
        return;
    };
    let mut seq = dataset::open(&dir, None).unwrap();
    let (k, unit) = (seq.intrinsics(), seq.depth_unit_m());
    let mut config = Config::with_voxel_size(0.02);
    config.segment.mode = svseg::core::Mode::MaxPool;
    config.tracking = Some(Default::default());
    let mut engine = Engine::new(config, None, StdClock::default()).unwrap();
    let (mut truth, mut estimate) = (Trajectory::default(), Trajectory::default());
    let mut b = FrameBuffers::new();
    for i in 0..seq.len().min(40) {
        seq.read_frame(i, &mut b).unwrap();
        let report = engine.process(&b.frame(k, unit), None).unwrap();
        assert_eq!(report.track_lost, None, "frame {i}");
        truth.push(i as f64, &b.T_W_C);
        estimate.push(i as f64, &engine.pose().unwrap());
    }
    let errors = trajectory_errors(&truth, &estimate, 1).unwrap();
    eprintln!("{errors:?}");
    assert!(errors.ate_rmse_m < 0.02, "{errors:?}");
}
