//! Issue 3's acceptance tests for synthetic labelled streams: labels and geometry agree with
//! the ground-truth points, segmenter profiles land in their mIoU bands with calibrated
//! confidence, streams are
//! deterministic per seed and for any thread count.
#![allow(non_snake_case)]

use nalgebra::{Point3, Vector3};
use svseg_core::{Intrinsics, Pose};
use svseg_runtime::points::LabelledPoints;
use svseg_runtime::synth::raycast::raycast_frame;
use svseg_runtime::synth::room::generate_room;
use svseg_runtime::synth::sample::sample_surface;
use svseg_runtime::synth::scan::scan_walk;
use svseg_runtime::synth::segmenter::calibration::measure;
use svseg_runtime::synth::segmenter::{Prediction, Profile};
use svseg_runtime::synth::splat::{splat_frame, SplatScene};
use svseg_runtime::synth::stream::{render_labelled, room_walk, write_stream, StreamOptions};
use svseg_runtime::synth::{scannet_depth_intrinsics, RenderedFrame};

/// ScanNet's depth camera at 320 × 240.
fn half_resolution() -> Intrinsics {
    let k = scannet_depth_intrinsics();
    Intrinsics {
        fx: k.fx / 2.0,
        fy: k.fy / 2.0,
        cx: (k.cx + 0.5) / 2.0 - 0.5,
        cy: (k.cy + 0.5) / 2.0 - 0.5,
        width: k.width / 2,
        height: k.height / 2,
    }
}

/// Projects GT points into a rendered frame. Returns (points whose pixel depth agrees with
/// them, of those the ones whose pixel label equals theirs, |clean depth − point z| and
/// |sensor depth − point z| in mm of those).
fn agreement(
    points: &LabelledPoints,
    frame: &RenderedFrame,
    k: &Intrinsics,
    T_W_C: &Pose,
) -> (usize, usize, Vec<f32>, Vec<f32>) {
    let T_C_W = T_W_C.inverse();
    let (mut matched, mut agree, mut clean_mm, mut sensor_mm) = (0, 0, Vec::new(), Vec::new());
    for (p, &label) in points.positions_m.iter().zip(&points.labels) {
        let p_C = T_C_W * Point3::from(Vector3::from(*p));
        let Some((u, v)) = k.project(&p_C) else {
            continue;
        };
        let (u, v) = (u.round(), v.round());
        if u < 0.0 || v < 0.0 || u >= k.width as f32 || v >= k.height as f32 {
            continue;
        }
        let i = v as usize * k.width as usize + u as usize;
        let depth_m = frame.depth_mm[i] as f32 / 1000.0;
        let sigma_m = 0.0012 + 0.0019 * (p_C.z - 0.4).powi(2);
        if depth_m == 0.0 || (depth_m - p_C.z).abs() > (3.0 * sigma_m).max(0.015) {
            continue;
        }
        matched += 1;
        agree += usize::from(u32::from(frame.label[i]) == label);
        clean_mm.push((frame.range_m[i] - p_C.z).abs() * 1000.0);
        sensor_mm.push((depth_m - p_C.z).abs() * 1000.0);
    }
    (matched, agree, clean_mm, sensor_mm)
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f32::NAN)
}

fn options(seed: u64, profile: Profile, intrinsics: Intrinsics) -> StreamOptions {
    StreamOptions {
        seed,
        profile,
        intrinsics,
    }
}

#[test]
fn procedural_labels_and_depth_agree_with_gt_points() {
    let scene = generate_room(11);
    let gt = sample_surface(&scene, 0.03);
    let k = half_resolution();
    let poses = room_walk(&scene, 200).unwrap();
    let render = |T_W_C: &Pose, f: &mut RenderedFrame| raycast_frame(&scene, &k, T_W_C, f);
    let (mut frame, mut prediction) = (RenderedFrame::default(), Prediction::default());
    let (mut matched, mut agree, mut clean, mut sensor) = (0, 0, Vec::new(), Vec::new());
    for (i, T_W_C) in poses.iter().enumerate().step_by(40) {
        render_labelled(
            &render,
            T_W_C,
            &options(11, Profile::Clean, k),
            i as u64,
            &mut frame,
            &mut prediction,
        );
        let (m, a, c, s) = agreement(&gt, &frame, &k, T_W_C);
        (matched, agree) = (matched + m, agree + a);
        clean.extend(c);
        sensor.extend(s);
        assert_eq!(prediction.label, frame.label, "clean profile is exact");
    }
    let share = agree as f64 / matched as f64;
    let (clean_mm, sensor_mm) = (median(clean), median(sensor));
    eprintln!(
        "procedural: {agree}/{matched} = {:.2} % labels agree; median depth error {clean_mm:.2} mm clean, {sensor_mm:.2} mm with sensor noise",
        100.0 * share
    );
    assert!(matched > 10_000 && share >= 0.98);
    // Clean depth is exact up to the point's offset from the pixel centre on slanted surfaces;
    // sensor depth adds σ(z) ≈ 3-14 mm at 1.5-3 m (median |error| ≈ 0.67σ).
    assert!(clean_mm < 4.0 && sensor_mm < 15.0);
}

#[test]
fn splatted_scannet_labels_and_depth_agree_with_its_vertices() {
    let Some(data) = svseg_runtime::shared_data_dir() else {
        eprintln!("skipped: no shared data folder (../shared/data)");
        return;
    };
    let path = data.join("scannet-scene0000/scene0000_00_vert_all.npy");
    let (points, scene) = SplatScene::read(&path).unwrap();
    let k = half_resolution();
    let poses = scan_walk(&scene.positions_m, 3, 150, &path).unwrap();
    let render = |T_W_C: &Pose, f: &mut RenderedFrame| splat_frame(&scene, &k, T_W_C, f);
    let (mut frame, mut prediction) = (RenderedFrame::default(), Prediction::default());
    let (mut matched, mut agree, mut clean, mut sensor, mut covered) =
        (0, 0, Vec::new(), Vec::new(), 0usize);
    for (i, T_W_C) in poses.iter().enumerate().step_by(30) {
        render_labelled(
            &render,
            T_W_C,
            &options(3, Profile::Clean, k),
            i as u64,
            &mut frame,
            &mut prediction,
        );
        let (m, a, c, s) = agreement(&points, &frame, &k, T_W_C);
        (matched, agree) = (matched + m, agree + a);
        clean.extend(c);
        sensor.extend(s);
        covered += frame.range_m.iter().filter(|&&z| z > 0.0).count();
    }
    let share = agree as f64 / matched as f64;
    let (clean_mm, sensor_mm) = (median(clean), median(sensor));
    let coverage = covered as f64 / (5.0 * k.pixel_count() as f64);
    eprintln!(
        "scene0000_00 splatted: {agree}/{matched} = {:.2} % labels agree; median depth error {clean_mm:.2} mm clean, \
         {sensor_mm:.2} mm with sensor noise; {:.1} % pixels covered",
        100.0 * share,
        100.0 * coverage
    );
    assert!(matched > 5_000 && share >= 0.98);
    assert!(clean_mm < 4.0 && sensor_mm < 15.0);
    assert!(coverage > 0.9);
}

/// Every profile on held-out procedural rooms 600-609 (the confidence maps are fitted on rooms
/// 500-599), 4 half-resolution frames spread over a 300-frame walk in each (ten layouts, so the
/// figures do not hinge on one room): 2D mIoU in the
/// profile's band and the confidence calibrated (ECE over 15 bins ≤ 0.1). The segmenter's error
/// sizes are relative to the image, so resolution does not change them.
#[test]
fn segmenter_profiles_land_in_their_miou_bands() {
    let profiles = [
        Profile::Clean,
        Profile::Good,
        Profile::Typical,
        Profile::Hard,
    ];
    let reports = measure(
        &profiles,
        &(600..610).collect::<Vec<_>>(),
        4,
        &half_resolution(),
    )
    .unwrap();
    for r in &reports {
        eprintln!(
            "{:?}: 2D pixel accuracy {:.1} %, mIoU {:.1} %, ECE {:.3}",
            r.profile, r.pixel_accuracy_percent, r.miou_percent, r.ece
        );
    }
    let [clean, good, typical, hard] = &reports[..] else {
        panic!("one report per profile");
    };
    assert_eq!((clean.miou_percent, clean.ece), (100.0, 0.0));
    assert!(
        (62.0..=72.0).contains(&good.miou_percent),
        "good {}",
        good.miou_percent
    );
    assert!(
        (52.0..=60.0).contains(&typical.miou_percent),
        "typical {}",
        typical.miou_percent
    );
    assert!(
        (35.0..=45.0).contains(&hard.miou_percent),
        "hard {}",
        hard.miou_percent
    );
    assert!(good.miou_percent > typical.miou_percent && typical.miou_percent > hard.miou_percent);
    for r in &reports {
        assert!(r.ece <= 0.1, "{:?}: ECE {}", r.profile, r.ece);
    }
}

/// The confidence is evidence, not an oracle: it ranks right above wrong pixels (wrong ones are
/// clearly less confident on average), yet plenty of wrong pixels are confident and right ones
/// unsure: it is not a function of whether the label is right.
#[test]
fn segmenter_confidence_is_informative_but_no_oracle() {
    let k = half_resolution();
    let scene = generate_room(600);
    let poses = room_walk(&scene, 300).unwrap();
    let render = |T_W_C: &Pose, f: &mut RenderedFrame| raycast_frame(&scene, &k, T_W_C, f);
    let (mut frame, mut prediction) = (RenderedFrame::default(), Prediction::default());
    let (mut right, mut wrong) = (Vec::new(), Vec::new());
    for (i, T_W_C) in poses.iter().enumerate().step_by(50) {
        render_labelled(
            &render,
            T_W_C,
            &options(600, Profile::Typical, k),
            i as u64,
            &mut frame,
            &mut prediction,
        );
        for ((&g, &p), &c) in frame
            .label
            .iter()
            .zip(&prediction.label)
            .zip(&prediction.confidence)
        {
            if g != 0 {
                if g == p {
                    right.push(c as f64)
                } else {
                    wrong.push(c as f64)
                }
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let share_above =
        |v: &[f64], t: f64| v.iter().filter(|&&c| c > t).count() as f64 / v.len() as f64;
    let (mean_right, mean_wrong) = (mean(&right), mean(&wrong));
    let (confident_wrong, unsure_right) =
        (share_above(&wrong, 178.0), 1.0 - share_above(&right, 178.0));
    eprintln!(
        "typical: mean confidence {mean_right:.0} right, {mean_wrong:.0} wrong; {:.1} % of wrong pixels over 0.7, {:.1} % of right ones at most 0.7",
        100.0 * confident_wrong,
        100.0 * unsure_right
    );
    assert!(mean_right > mean_wrong + 25.0);
    assert!(confident_wrong > 0.1 && unsure_right > 0.03);
}

/// FNV-1a over every file of a stream folder, in sorted path order.
fn folder_hash(dir: &std::path::Path) -> u64 {
    let mut files: Vec<_> = walk_files(dir);
    files.sort();
    files.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, f| {
        std::fs::read(f)
            .unwrap()
            .iter()
            .fold(h, |h, &b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
    })
}

fn walk_files(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .flat_map(|e| {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk_files(&p)
            } else {
                vec![p]
            }
        })
        .collect()
}

#[test]
fn streams_are_identical_per_seed_and_thread_count() {
    let k = half_resolution();
    let make = |seed: u64, threads: usize, dir: &std::path::Path| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let scene = generate_room(seed);
            let poses = room_walk(&scene, 40).unwrap();
            let gt = sample_surface(&scene, 0.05);
            let render = |T_W_C: &Pose, f: &mut RenderedFrame| raycast_frame(&scene, &k, T_W_C, f);
            let poses: Vec<Pose> = poses.into_iter().step_by(10).collect();
            write_stream(
                dir,
                "procedural",
                &render,
                &poses,
                &gt,
                &options(seed, Profile::Typical, k),
                &mut |_| (),
            )
            .unwrap()
        });
        folder_hash(dir)
    };
    let dirs: Vec<_> = (0..3).map(|_| tempfile::tempdir().unwrap()).collect();
    let one = make(7, 1, dirs[0].path());
    let two = make(7, 2, dirs[1].path());
    let other = make(8, 2, dirs[2].path());
    assert_eq!(one, two);
    assert_ne!(one, other);
    let names = [
        "color/3.jpg",
        "depth/3.png",
        "pose/3.txt",
        "label-nyu40/0.png",
        "labels2d/2.png",
        "labels2d/2-conf.png",
    ];
    for name in names.iter().chain(&[
        "intrinsic/intrinsic_depth.txt",
        "intrinsic/extrinsic_color.txt",
        "gt_points.ply",
        "stream.json",
    ]) {
        assert!(dirs[0].path().join(name).is_file(), "{name} missing");
    }
}
