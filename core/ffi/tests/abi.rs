#![allow(non_snake_case)]
//! The C ABI called as C calls it: defaults, status codes for NULL and mis-sized arguments,
//! a bad pose leaving the map as it was, the export's capacity protocol, label queries, the f32
//! depth path, identical results for 1 and 2 threads, and tracking and eviction switched on.

mod common;

use common::*;
use std::ffi::CStr;
use std::ptr;
use svseg_core::Config;
use svseg_ffi::SvsegMode::*;
use svseg_ffi::SvsegStatus::*;
use svseg_ffi::*;

#[test]
fn defaults_are_the_core_defaults() {
    let c = config(SVSEG_MODE_SVCONV, 0);
    let mut d = std::mem::MaybeUninit::<SvsegConfig>::uninit();
    // SAFETY: a valid out-pointer.
    assert_eq!(unsafe { svseg_config_default(d.as_mut_ptr()) }, SVSEG_OK);
    // SAFETY: filled above.
    let d = unsafe { d.assume_init() };
    let core = Config::default();
    assert_eq!(d.mode, SVSEG_MODE_SVCONV as i32);
    assert_eq!(d.voxel_size_m, core.map.voxel_size_m);
    assert_eq!(d.truncation_m, 0.0, "0: four voxels, the core's default");
    assert_eq!(4.0 * d.voxel_size_m, core.integration.truncation_m);
    assert_eq!(d.max_blocks, core.map.max_blocks);
    assert_eq!(d.max_weight, u32::from(core.integration.max_weight));
    assert_eq!(d.max_depth_m, core.integration.max_depth_m);
    assert_eq!(d.min_depth_m, core.integration.min_depth_m);
    assert_eq!(d.max_surface_voxels, core.supervoxel.max_surface_voxels);
    assert_eq!(d.max_supervoxels, core.supervoxel.max_supervoxels);
    assert_eq!(d.supervoxel_size_m, core.supervoxel.supervoxel_size_m);
    assert_eq!(d.keyframe_every, core.labels.keyframes.every_n_frames);
    assert_eq!(d.sf_max_voxels, core.labels.sf_max_voxels);
    assert_eq!(d.max_predicted, core.segment.max_predicted);
    assert_eq!(d.batch, core.segment.batch);
    assert_eq!(d.temporal_window, u32::from(core.segment.temporal_window));
    assert_eq!(d.fill_radius_vox, u32::from(core.segment.fill_radius_vox));
    assert_eq!(d.memory_limit_bytes, core.memory_limit_bytes);
    assert_eq!((d.threads, d.clock_us), (0, None));
    assert_eq!((d.track, d.photometric_weight), (0, 0.0));
    assert_eq!((d.evict, d.keep_radius_m), (0, 0.0));
    assert_eq!(c.batch, d.batch);
    // SAFETY: NULL is refused.
    assert_eq!(
        unsafe { svseg_config_default(ptr::null_mut()) },
        SVSEG_ERR_NULL
    );
}

#[test]
fn create_refuses_bad_configurations_and_weights() {
    let mut engine = ptr::null_mut();
    let try_create = |c: &SvsegConfig, w: &[u8], out: &mut *mut SvsegEngine| {
        // SAFETY: valid pointers.
        unsafe { svseg_engine_create(c, w.as_ptr(), w.len(), out) }
    };
    let svconv = config(SVSEG_MODE_SVCONV, 1);
    assert_eq!(try_create(&svconv, &[], &mut engine), SVSEG_ERR_MODEL);
    assert!(engine.is_null());
    assert_eq!(
        try_create(&svconv, b"not weights", &mut engine),
        SVSEG_ERR_WEIGHTS
    );
    let mut c = config(SVSEG_MODE_PSF, 1);
    c.mode = 42;
    assert_eq!(try_create(&c, &[], &mut engine), SVSEG_ERR_CONFIG);
    c = config(SVSEG_MODE_PSF, 1);
    c.voxel_size_m = f32::NAN;
    assert_eq!(try_create(&c, &[], &mut engine), SVSEG_ERR_CONFIG);
    c = config(SVSEG_MODE_PSF, 1);
    c.threads = 100_000;
    assert_eq!(try_create(&c, &[], &mut engine), SVSEG_ERR_CONFIG);
    c = config(SVSEG_MODE_PSF, 1);
    c.memory_limit_bytes = 1 << 20;
    assert_eq!(try_create(&c, &[], &mut engine), SVSEG_ERR_MEMORY_BUDGET);
    // SAFETY: NULL config, NULL out, NULL weights with a length: all refused.
    unsafe {
        let psf = config(SVSEG_MODE_PSF, 1);
        assert_eq!(
            svseg_engine_create(ptr::null(), ptr::null(), 0, &mut engine),
            SVSEG_ERR_NULL
        );
        assert_eq!(
            svseg_engine_create(&psf, ptr::null(), 0, ptr::null_mut()),
            SVSEG_ERR_NULL
        );
        assert_eq!(
            svseg_engine_create(&psf, ptr::null(), 8, &mut engine),
            SVSEG_ERR_NULL
        );
        svseg_engine_destroy(ptr::null_mut());
    }
}

#[test]
fn every_status_has_a_static_message() {
    for code in -1..20 {
        let message = svseg_error_message(code);
        assert!(!message.is_null());
        // SAFETY: a static NUL-terminated string.
        let text = unsafe { CStr::from_ptr(message) }.to_str().unwrap();
        assert!(!text.is_empty());
    }
    // SAFETY: as above.
    let ok = unsafe { CStr::from_ptr(svseg_error_message(SVSEG_OK as i32)) };
    assert_eq!(ok.to_str().unwrap(), "ok");
}

#[test]
fn null_handles_buffers_and_wrong_sizes_are_codes() {
    let engine = create(&config(SVSEG_MODE_PSF, 1));
    let images = images(0);
    let f = frame(&images);
    let depth = &images.depth_mm;
    let mut report = SvsegFrameReport::default();
    let run = |engine, depth: *const u16, len, f: &SvsegFrame, report: &mut SvsegFrameReport| {
        // SAFETY: every non-NULL buffer has its stated length.
        unsafe { svseg_engine_process(engine, depth, len, 0.001, f, report) }
    };
    let n = depth.len();
    assert_eq!(
        run(ptr::null_mut(), depth.as_ptr(), n, &f, &mut report),
        SVSEG_ERR_NULL
    );
    assert_eq!(run(engine, ptr::null(), n, &f, &mut report), SVSEG_ERR_NULL);
    assert_eq!(
        run(engine, depth.as_ptr(), n - 1, &f, &mut report),
        SVSEG_ERR_IMAGE_SIZE
    );
    let mut g = f;
    g.colour_len -= 1;
    assert_eq!(
        run(engine, depth.as_ptr(), n, &g, &mut report),
        SVSEG_ERR_IMAGE_SIZE
    );
    g = f;
    g.colour_len -= 3;
    assert_eq!(
        run(engine, depth.as_ptr(), n, &g, &mut report),
        SVSEG_ERR_IMAGE_SIZE
    );
    g = f;
    g.labels_len += 1;
    assert_eq!(
        run(engine, depth.as_ptr(), n, &g, &mut report),
        SVSEG_ERR_IMAGE_SIZE
    );
    g = f;
    g.confidence = ptr::null();
    assert_eq!(
        run(engine, depth.as_ptr(), n, &g, &mut report),
        SVSEG_ERR_NULL
    );
    g.confidence_len = 0;
    g.labels = ptr::null();
    g.labels_len = 0;
    g.confidence = images.confidence.as_ptr();
    g.confidence_len = n;
    assert_eq!(
        run(engine, depth.as_ptr(), n, &g, &mut report),
        SVSEG_ERR_ARGUMENT
    );
    g = f;
    g.intrinsics.fx = 0.0;
    assert_eq!(
        run(engine, depth.as_ptr(), n, &g, &mut report),
        SVSEG_ERR_INTRINSICS
    );
    // SAFETY: a misaligned u16 pointer is refused before it is read.
    let odd = unsafe { (depth.as_ptr() as *const u8).add(1) } as *const u16;
    assert_eq!(run(engine, odd, n - 1, &f, &mut report), SVSEG_ERR_ARGUMENT);
    // SAFETY: NULL frame / unit 0 / a NULL report is allowed.
    unsafe {
        let p = depth.as_ptr();
        assert_eq!(
            svseg_engine_process(engine, p, n, 0.001, ptr::null(), &mut report),
            SVSEG_ERR_NULL
        );
        assert_eq!(
            svseg_engine_process(engine, p, n, 0.0, &f, &mut report),
            SVSEG_ERR_CONFIG
        );
        assert_eq!(
            svseg_engine_process(engine, p, n, 0.001, &f, ptr::null_mut()),
            SVSEG_OK
        );
    }
    let mut label = 0;
    let mut count = 0;
    // SAFETY: NULL handles and out-pointers are refused; the point is not finite.
    unsafe {
        assert_eq!(
            svseg_label_at(ptr::null_mut(), 0.0, 0.0, 1.5, &mut label),
            SVSEG_ERR_NULL
        );
        assert_eq!(
            svseg_label_at(engine, 0.0, 0.0, 1.5, ptr::null_mut()),
            SVSEG_ERR_NULL
        );
        assert_eq!(
            svseg_label_at(engine, f32::NAN, 0.0, 1.5, &mut label),
            SVSEG_ERR_ARGUMENT
        );
        assert_eq!(
            svseg_voxel_label(ptr::null_mut(), 0, 0, 75, &mut label),
            SVSEG_ERR_NULL
        );
        assert_eq!(
            svseg_surface_count(ptr::null_mut(), &mut count),
            SVSEG_ERR_NULL
        );
        assert_eq!(svseg_surface_count(engine, ptr::null_mut()), SVSEG_ERR_NULL);
        let mut p = [0f32; 3];
        let (mut c, mut l, mut written) = ([0u8; 3], [0u8; 1], 0);
        let (pp, cp, lp) = (p.as_mut_ptr(), c.as_mut_ptr(), l.as_mut_ptr());
        assert_eq!(
            svseg_surface_export(engine, ptr::null_mut(), cp, lp, 1, &mut written),
            SVSEG_ERR_NULL
        );
        assert_eq!(
            svseg_surface_export(engine, pp, cp, lp, 1, ptr::null_mut()),
            SVSEG_ERR_NULL
        );
        assert_eq!(
            svseg_surface_export(ptr::null_mut(), pp, cp, lp, 1, &mut written),
            SVSEG_ERR_NULL
        );
        svseg_engine_destroy(engine);
    }
}

#[test]
fn a_bad_pose_is_refused_and_changes_nothing() {
    let engine = create(&config(SVSEG_MODE_PSF, 1));
    for i in 0..3 {
        assert_eq!(process(engine, &images(i)).0, SVSEG_OK);
    }
    let before = surface(engine);
    let next = images(3);
    let mut report = SvsegFrameReport::default();
    let bad_poses = {
        let mut nan = pose(next.x_m);
        nan[5] = f64::NAN;
        let mut scaled = pose(next.x_m);
        scaled[0] = 2.0;
        let mut far = pose(next.x_m);
        far[3] = 1e6;
        let mut bottom = pose(next.x_m);
        bottom[12] = 0.5;
        let mut reflection = pose(next.x_m);
        reflection[10] = -1.0;
        [nan, scaled, far, bottom, reflection]
    };
    for bad in bad_poses {
        let mut f = frame(&next);
        f.T_W_C = bad;
        let d = &next.depth_mm;
        // SAFETY: buffers with their stated lengths.
        let code =
            unsafe { svseg_engine_process(engine, d.as_ptr(), d.len(), 0.001, &f, &mut report) };
        assert_eq!(code, SVSEG_ERR_POSE);
    }
    assert_eq!(surface(engine), before, "the map changed");
    let (code, report) = process(engine, &next);
    assert_eq!(
        (code, report.frame),
        (SVSEG_OK, 3),
        "refused frames are not counted"
    );
    // SAFETY: a live handle, destroyed once.
    unsafe { svseg_engine_destroy(engine) };
}

#[test]
fn export_reports_the_needed_count_and_labels_agree_with_the_queries() {
    let engine = create(&config(SVSEG_MODE_MAXPOOL, 1));
    for i in 0..4 {
        let (code, report) = process(engine, &images(i));
        assert_eq!(code, SVSEG_OK);
        assert_eq!(report.frame, i as u64);
        assert!(report.map_blocks > 0 && report.refused_blocks == 0);
    }
    let mut n = 0;
    // SAFETY: a live handle, valid out-pointer.
    assert_eq!(unsafe { svseg_surface_count(engine, &mut n) }, SVSEG_OK);
    assert!(n > 100, "{n} surface points");
    let small = n - 1;
    let (mut p, mut c, mut l) = (
        vec![0f32; 3 * small],
        vec![0u8; 3 * small],
        vec![0u8; small],
    );
    let mut written = 0;
    // SAFETY: buffers for `small` points.
    let code = unsafe {
        svseg_surface_export(
            engine,
            p.as_mut_ptr(),
            c.as_mut_ptr(),
            l.as_mut_ptr(),
            small,
            &mut written,
        )
    };
    assert_eq!((code, written), (SVSEG_ERR_CAPACITY, n));
    assert!(l.iter().all(|&x| x == 0), "nothing copied");
    let (points, _, labels) = surface(engine);
    assert_eq!(labels.len(), n);
    let mut classes = [0usize; 256];
    for (xyz, &label) in points.chunks_exact(3).zip(&labels) {
        let mut at = 0;
        // SAFETY: a live handle, valid out-pointer.
        assert_eq!(
            unsafe { svseg_label_at(engine, xyz[0], xyz[1], xyz[2], &mut at) },
            SVSEG_OK
        );
        if at != 0 {
            assert_eq!(
                at, label,
                "the export's label is the query's where it has one"
            );
        }
        classes[label as usize] += 1;
    }
    assert!(classes[1] > 0 && classes[5] > 0, "wall and box labelled");
    // The voxel query agrees with the point query at every labelled point's voxel.
    for xyz in points.chunks_exact(3).step_by(7) {
        let index = [0, 1, 2].map(|k| (xyz[k] / 0.02).round() as i32);
        let (mut by_voxel, mut by_point) = (0, 0);
        // SAFETY: a live handle, valid out-pointers.
        unsafe {
            assert_eq!(
                svseg_voxel_label(engine, index[0], index[1], index[2], &mut by_voxel),
                SVSEG_OK
            );
            assert_eq!(
                svseg_label_at(engine, xyz[0], xyz[1], xyz[2], &mut by_point),
                SVSEG_OK
            );
        }
        assert_eq!(by_voxel, by_point);
    }
    // SAFETY: a live handle, destroyed once.
    unsafe { svseg_engine_destroy(engine) };
}

#[test]
fn metres_and_millimetres_build_the_same_map() {
    let run = |metres: bool| {
        let mut c = config(SVSEG_MODE_MAXPOOL, 1);
        c.depth_f32_unit_m = 0.001;
        let engine = create(&c);
        for i in 0..3 {
            let images = images(i);
            let f = frame(&images);
            let mut report = SvsegFrameReport::default();
            let code = match metres {
                true => {
                    let m: Vec<f32> = images.depth_mm.iter().map(|&d| d as f32 * 0.001).collect();
                    // SAFETY: buffers with their stated lengths.
                    unsafe {
                        svseg_engine_process_f32(engine, m.as_ptr(), m.len(), &f, &mut report)
                    }
                }
                false => process(engine, &images).0,
            };
            assert_eq!(code, SVSEG_OK);
        }
        let out = surface(engine);
        // SAFETY: a live handle, destroyed once.
        unsafe { svseg_engine_destroy(engine) };
        out
    };
    assert_eq!(run(true), run(false));
}

#[test]
fn one_and_two_threads_give_the_same_results() {
    let run = |threads: u32| {
        let engine = create(&config(SVSEG_MODE_PSF, threads));
        let reports: Vec<_> = (0..6)
            .map(|i| {
                let (code, report) = process(engine, &images(i));
                assert_eq!(code, SVSEG_OK);
                untimed(report)
            })
            .collect();
        let out = (reports, surface(engine));
        // SAFETY: a live handle, destroyed once.
        unsafe { svseg_engine_destroy(engine) };
        out
    };
    let (one, two) = (run(1), run(2));
    assert!(
        one.0.last().is_some_and(|r| r.supervoxels > 0),
        "{:?}",
        one.0.last()
    );
    assert_eq!(one, two);
}

/// With `track`, the engine estimates the poses after the first (the given ones are wrong on
/// purpose: the camera stands still) and `svseg_engine_pose` returns the estimate; before any
/// frame there is no pose.
#[test]
fn a_tracking_engine_keeps_a_still_camera_and_reports_its_pose() {
    let mut c = config(SVSEG_MODE_MAXPOOL, 1);
    c.track = 1;
    let engine = create(&c);
    let mut T_W_C = [0.0; 16];
    // SAFETY: a live handle and a writable matrix.
    assert_eq!(
        unsafe { svseg_engine_pose(engine, &mut T_W_C) },
        SVSEG_ERR_NO_POSE
    );
    // SAFETY: NULL is refused.
    assert_eq!(
        unsafe { svseg_engine_pose(engine, ptr::null_mut()) },
        SVSEG_ERR_NULL
    );
    let mut worst_m = 0f64;
    for i in 0..6 {
        let mut still = images(0);
        still.x_m = 0.05 * i as f64; // ignored after the first frame
        let (code, report) = process(engine, &still);
        assert_eq!(code, SVSEG_OK);
        assert_eq!(report.track_lost, 0, "frame {i}");
        assert_eq!(report.track_iterations > 0, i > 0, "frame {i}");
        // SAFETY: as above.
        assert_eq!(unsafe { svseg_engine_pose(engine, &mut T_W_C) }, SVSEG_OK);
        assert_eq!(
            [T_W_C[12], T_W_C[13], T_W_C[14], T_W_C[15]],
            [0.0, 0.0, 0.0, 1.0]
        );
        worst_m = worst_m.max((T_W_C[3].powi(2) + T_W_C[7].powi(2) + T_W_C[11].powi(2)).sqrt());
    }
    eprintln!("worst position error {:.2} mm", worst_m * 1e3);
    assert!(worst_m < 0.005, "{worst_m}");
    // SAFETY: a live handle.
    unsafe { svseg_engine_destroy(engine) };
    // Without tracking the pose is the last frame's given one.
    let engine = create(&config(SVSEG_MODE_MAXPOOL, 1));
    assert_eq!(process(engine, &images(3)).0, SVSEG_OK);
    // SAFETY: as above.
    assert_eq!(unsafe { svseg_engine_pose(engine, &mut T_W_C) }, SVSEG_OK);
    assert!((T_W_C[3] - images(3).x_m).abs() < 1e-6, "{}", T_W_C[3]);
    // SAFETY: a live handle.
    unsafe { svseg_engine_destroy(engine) };
    // A bad photometric weight is a configuration error.
    c.photometric_weight = -1.0;
    let mut e = ptr::null_mut();
    // SAFETY: valid pointers; no weights.
    let code = unsafe { svseg_engine_create(&c, ptr::null(), 0, &mut e) };
    assert_eq!((code, e.is_null()), (SVSEG_ERR_CONFIG, true));
}

/// With `evict`, a slide longer than the map evicts and reads back blocks, and the exported
/// surface equals the one of a map large enough for the whole slide; a keep radius below the
/// least allowed is refused.
#[test]
fn an_evicting_engine_exports_the_whole_slide() {
    // Depth up to 2 m: the least keep radius is then 2.36 m, about 340 blocks of the wall.
    let run = |max_blocks: u32, evict: u32| {
        let mut c = config(SVSEG_MODE_MAXPOOL, 1);
        (c.max_blocks, c.evict, c.max_depth_m) = (max_blocks, evict, 2.0);
        c.keep_radius_m = if evict == 0 { 0.0 } else { 2.5 };
        let engine = create(&c);
        let (mut evicted, mut stored) = (0, 0);
        for i in (0..400).chain((0..400).rev()).step_by(2) {
            let (code, report) = process(engine, &images(i));
            assert_eq!(code, SVSEG_OK);
            assert_eq!(
                (report.refused_blocks, report.store_errors),
                (0, 0),
                "frame {i}"
            );
            evicted += report.evicted_blocks;
            stored = report.stored_blocks;
        }
        let surface = surface(engine);
        // SAFETY: a live handle.
        unsafe { svseg_engine_destroy(engine) };
        (surface, evicted, stored)
    };
    let (unbounded, none, _) = run(2048, 0);
    let (bounded, evicted, stored) = run(500, 1);
    eprintln!("{evicted} blocks evicted, {stored} stored at the end");
    assert_eq!(none, 0);
    assert!(evicted > 100 && stored > 0, "{evicted} {stored}");
    assert!(unbounded.0.len() > 3000);
    assert_eq!(bounded, unbounded);
    let mut c = config(SVSEG_MODE_MAXPOOL, 1);
    (c.evict, c.keep_radius_m) = (1, 1.0);
    let mut e = ptr::null_mut();
    // SAFETY: valid pointers; no weights.
    let code = unsafe { svseg_engine_create(&c, ptr::null(), 0, &mut e) };
    assert_eq!((code, e.is_null()), (SVSEG_ERR_CONFIG, true));
}
