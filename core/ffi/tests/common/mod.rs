//! A small synthetic stream for the ABI tests: a 64×48 camera sliding along a wall with a box
//! on it, the wall labelled NYU40 1 and the box 5.

#![allow(dead_code)] // each test binary uses part of it

use std::ptr;
use svseg_ffi::*;

pub const W: u32 = 64;
pub const H: u32 = 48;
pub const PIXELS: usize = (W * H) as usize;

pub fn intrinsics() -> SvsegIntrinsics {
    SvsegIntrinsics {
        fx: 60.0,
        fy: 60.0,
        cx: 31.5,
        cy: 23.5,
        width: W,
        height: H,
    }
}

/// Row-major `T_W_C`: identity rotation, camera at (`x_m`, 0, 0).
pub fn pose(x_m: f64) -> [f64; 16] {
    [
        1.0, 0.0, 0.0, x_m, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ]
}

/// Frame `i`: depth in mm, colour, labels, confidences.
pub struct Images {
    pub depth_mm: Vec<u16>,
    pub colour: Vec<u8>,
    pub labels: Vec<u8>,
    pub confidence: Vec<u8>,
    pub x_m: f64,
}

pub fn images(i: usize) -> Images {
    let x_m = 0.02 * i as f64;
    let mut out = Images {
        depth_mm: vec![1500; PIXELS],
        colour: vec![0; 3 * PIXELS],
        labels: vec![1; PIXELS],
        confidence: vec![200; PIXELS],
        x_m,
    };
    for v in 0..H as usize {
        for u in 0..W as usize {
            let p = v * W as usize + u;
            // The box: world x in 0.1..0.4 m, y in -0.1..0.2 m, 0.3 m in front of the wall.
            let x_w = x_m + (u as f64 - 31.5) / 60.0 * 1.2;
            let y_w = (v as f64 - 23.5) / 60.0 * 1.2;
            if (0.1..0.4).contains(&x_w) && (-0.1..0.2).contains(&y_w) {
                out.depth_mm[p] = 1200;
                out.labels[p] = 5;
            }
            out.colour[3 * p..3 * p + 3].copy_from_slice(&[(u * 4) as u8, (v * 5) as u8, 90]);
        }
    }
    out
}

/// The frame struct over `images` (colour, labels and confidences present).
pub fn frame(images: &Images) -> SvsegFrame {
    SvsegFrame {
        intrinsics: intrinsics(),
        T_W_C: pose(images.x_m),
        colour_rgb: images.colour.as_ptr(),
        colour_len: images.colour.len(),
        labels: images.labels.as_ptr(),
        labels_len: images.labels.len(),
        confidence: images.confidence.as_ptr(),
        confidence_len: images.confidence.len(),
    }
}

/// The test configuration: 2 cm voxels, small capacities, `mode`, `threads`.
pub fn config(mode: SvsegMode, threads: u32) -> SvsegConfig {
    let mut c = std::mem::MaybeUninit::<SvsegConfig>::uninit();
    // SAFETY: a valid out-pointer; `svseg_config_default` fills every field.
    let mut c = unsafe {
        assert_eq!(svseg_config_default(c.as_mut_ptr()), SvsegStatus::SVSEG_OK);
        c.assume_init()
    };
    c.mode = mode as i32;
    c.voxel_size_m = 0.02;
    c.max_blocks = 2048;
    c.max_surface_voxels = 1 << 16;
    c.max_supervoxels = 1 << 10;
    c.max_predicted = 512;
    c.sf_max_voxels = 1 << 16;
    c.keyframe_every = 2;
    c.threads = threads;
    c
}

pub fn create(config: &SvsegConfig) -> *mut SvsegEngine {
    let mut engine = ptr::null_mut();
    // SAFETY: valid pointers; no weights.
    let code = unsafe { svseg_engine_create(config, ptr::null(), 0, &mut engine) };
    assert_eq!(code, SvsegStatus::SVSEG_OK);
    assert!(!engine.is_null());
    engine
}

/// Processes frame `i` (u16 depth), returning the status and the report.
pub fn process(engine: *mut SvsegEngine, images: &Images) -> (SvsegStatus, SvsegFrameReport) {
    let mut report = SvsegFrameReport::default();
    let f = frame(images);
    // SAFETY: the buffers live for the call and have the stated lengths.
    let code = unsafe {
        svseg_engine_process(
            engine,
            images.depth_mm.as_ptr(),
            images.depth_mm.len(),
            0.001,
            &f,
            &mut report,
        )
    };
    (code, report)
}

/// The labelled surface: positions, colours, labels.
pub fn surface(engine: *mut SvsegEngine) -> (Vec<f32>, Vec<u8>, Vec<u8>) {
    let mut n = 0;
    // SAFETY: a live handle and a valid out-pointer.
    assert_eq!(
        unsafe { svseg_surface_count(engine, &mut n) },
        SvsegStatus::SVSEG_OK
    );
    let (mut p, mut c, mut l) = (vec![0f32; 3 * n], vec![0u8; 3 * n], vec![0u8; n]);
    let mut written = 0;
    // SAFETY: buffers with room for `n` points.
    let code = unsafe {
        svseg_surface_export(
            engine,
            p.as_mut_ptr(),
            c.as_mut_ptr(),
            l.as_mut_ptr(),
            n,
            &mut written,
        )
    };
    assert_eq!(code, SvsegStatus::SVSEG_OK);
    assert_eq!(written, n);
    (p, c, l)
}

/// A report without its times (which vary run to run).
pub fn untimed(mut r: SvsegFrameReport) -> SvsegFrameReport {
    r.integrate_us = 0;
    r.labels_us = 0;
    r.supervoxels_us = 0;
    r.select_us = 0;
    r.predict_us = 0;
    r.crf_us = 0;
    r.commit_us = 0;
    r.track_us = 0;
    r.total_us = 0;
    r
}
