#![allow(non_snake_case)]
//! Frame-to-model tracking on the analytic room: poses within a centimetre of the rendered
//! ones over a walk, the same poses for 1 and 2 threads, and the "lost" outcomes.

use nalgebra::Isometry3;
use svseg_core::config::Config;
use svseg_core::integrate::Integrator;
use svseg_core::track::{Lost, TrackReport, Tracker, TrackingConfig};
use svseg_core::{Frame, VoxelMap};
use svseg_test_support::room;

fn frame<'a>(s: &'a room::Shot, T_W_C: Isometry3<f32>) -> Frame<'a> {
    Frame {
        depth: &s.depth,
        depth_unit_m: 0.001,
        colour: Some(&s.colour),
        T_W_C,
        intrinsics: room::K,
    }
}

/// Tracks every frame after the first from the previous estimate and fuses it at the estimate;
/// returns the reports.
fn walk(shots: &[room::Shot]) -> Vec<TrackReport> {
    walk_with(shots, &TrackingConfig::default())
}

/// [`walk`] with the given tracking settings.
fn walk_with(shots: &[room::Shot], tracking: &TrackingConfig) -> Vec<TrackReport> {
    walk_remembering(shots, tracking, true)
}

/// [`walk_with`]; a tracker that does not `remember` is new at every frame, so it knows no
/// earlier motion to predict from.
fn walk_remembering(
    shots: &[room::Shot],
    tracking: &TrackingConfig,
    remember: bool,
) -> Vec<TrackReport> {
    let config = Config::with_voxel_size(0.02);
    let mut map = VoxelMap::new(&config.map).unwrap();
    let mut integrator = Integrator::new(map.capacity()).unwrap();
    let mut tracker = Tracker::new();
    let mut pose = shots[0].pose;
    let mut reports = Vec::new();
    for (i, s) in shots.iter().enumerate() {
        if i > 0 {
            if !remember {
                tracker = Tracker::new();
            }
            let r = tracker
                .track(&map, &frame(s, pose), &pose, &config.integration, tracking)
                .unwrap();
            pose = r.T_W_C;
            reports.push(r);
        }
        integrator
            .integrate_depth(&mut map, &frame(s, pose), &config.integration)
            .unwrap();
    }
    reports
}

#[test]
fn tracked_poses_stay_within_a_centimetre_of_the_rendered_ones() {
    check_walk(&TrackingConfig::default());
}

/// The photometric term, weighted as Open3D's hybrid odometry, keeps the walk as close; a
/// negative or NaN weight is refused.
#[test]
fn photometric_tracking_stays_within_a_centimetre_and_bad_weights_are_refused() {
    let hybrid = TrackingConfig {
        photometric_weight: 0.033,
        ..TrackingConfig::default()
    };
    assert_eq!(hybrid.validate(), Ok(()));
    check_walk(&hybrid);
    for w in [-0.1, f32::NAN] {
        let bad = TrackingConfig {
            photometric_weight: w,
            ..TrackingConfig::default()
        };
        assert_eq!(
            bad.validate(),
            Err(svseg_core::Error::InvalidConfig(
                "tracking.photometric_weight"
            ))
        );
    }
}

/// A 16-shot walk tracked with `tracking` stays within a centimetre and half a degree.
fn check_walk(tracking: &TrackingConfig) {
    let shots = room::shots(16);
    let reports = walk_with(&shots, tracking);
    let mut worst = (0f32, 0f32);
    for (r, s) in reports.iter().zip(&shots[1..]) {
        assert_eq!(r.lost, None, "{r:?}");
        let dt = (r.T_W_C.translation.vector - s.pose.translation.vector).norm();
        let dr = r.T_W_C.rotation.angle_to(&s.pose.rotation).to_degrees();
        worst = (worst.0.max(dt), worst.1.max(dr));
    }
    let step = (shots[1].pose.translation.vector - shots[0].pose.translation.vector).norm();
    eprintln!(
        "worst error {:.2} mm, {:.3}°; step {:.1} mm",
        worst.0 * 1e3,
        worst.1,
        step * 1e3
    );
    assert!(worst.0 < 0.01 && worst.1 < 0.5, "{worst:?}");
}

/// The worst position error of a walk's reports against its shots, metres, and the lost count.
fn worst_error_m(reports: &[TrackReport], shots: &[room::Shot]) -> (f32, usize) {
    let errors = reports
        .iter()
        .zip(&shots[1..])
        .map(|(r, s)| (r.T_W_C.translation.vector - s.pose.translation.vector).norm());
    let lost = reports.iter().filter(|r| r.lost.is_some()).count();
    (errors.fold(0.0, f32::max), lost)
}

/// A fast walk (the room walk in 7 shots: 6 cm and about 10° a frame): ICP started from the
/// constant-velocity prediction follows it within 2 mm; started from the last pose, as a
/// tracker that knows no earlier motion does, it falls decimetres behind.
#[test]
fn a_fast_walk_is_followed_from_the_constant_velocity_prediction() {
    let shots = room::shots(7);
    let tracking = TrackingConfig::default();
    let predicted = worst_error_m(&walk_remembering(&shots, &tracking, true), &shots);
    let unpredicted = worst_error_m(&walk_remembering(&shots, &tracking, false), &shots);
    eprintln!("predicted {predicted:?}, unpredicted {unpredicted:?}");
    assert!(predicted.0 < 0.002 && predicted.1 == 0, "{predicted:?}");
    assert!(unpredicted.0 > 0.1, "{unpredicted:?}");
}

#[test]
fn one_and_two_threads_track_to_the_same_pose() {
    let shots = room::shots(6);
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let hybrid = TrackingConfig {
            photometric_weight: 0.033,
            ..TrackingConfig::default()
        };
        pool.install(|| [walk(&shots), walk_with(&shots, &hybrid)].concat())
    };
    let (one, two) = (run(1), run(2));
    for (a, b) in one.iter().zip(&two) {
        assert_eq!(a.T_W_C.to_homogeneous(), b.T_W_C.to_homogeneous());
        assert_eq!(a.iterations, b.iterations);
    }
}

#[test]
fn an_empty_map_or_an_empty_frame_is_lost_and_keeps_the_last_pose() {
    let shots = room::shots(2);
    let config = Config::with_voxel_size(0.02);
    let mut map = VoxelMap::new(&config.map).unwrap();
    let mut tracker = Tracker::new();
    let tracking = TrackingConfig::default();
    let last = shots[0].pose;
    let r = tracker
        .track(
            &map,
            &frame(&shots[1], last),
            &last,
            &config.integration,
            &tracking,
        )
        .unwrap();
    assert_eq!((r.lost, r.T_W_C), (Some(Lost::NoModel), last));
    let mut integrator = Integrator::new(map.capacity()).unwrap();
    integrator
        .integrate_depth(&mut map, &frame(&shots[0], last), &config.integration)
        .unwrap();
    let mut blank = shots[1].clone();
    blank.depth.iter_mut().for_each(|d| *d = 0);
    let r = tracker
        .track(
            &map,
            &frame(&blank, last),
            &last,
            &config.integration,
            &tracking,
        )
        .unwrap();
    assert!(
        matches!(r.lost, Some(Lost::Degenerate | Lost::TooFewInliers)),
        "{r:?}"
    );
    assert_eq!(r.T_W_C, last);
}
