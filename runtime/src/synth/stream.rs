//! A whole labelled stream: render each pose, add sensor noise, run the simulated segmenter,
//! score it, and write everything with [`StreamWriter`]. The procedural-room entry points build
//! the room's free floor grid and a camera path of the seed's kind (or a chosen one).

use super::noise::add_sensor_noise;
use super::primitive::Scene;
use super::segmenter::{
    accumulate, mean_iou_20, simulate_segmenter, Confusion2d, Prediction, Profile,
};
use super::trajectory::{camera_path, FreeGrid, PathKind};
use super::write::{StreamInfo, StreamWriter};
use super::{RenderedFrame, SynthError};
use crate::points::LabelledPoints;
use nalgebra::Vector3;
use std::path::Path;
use svseg_core::{Intrinsics, Pose};

/// Frames per second of every synthetic walk.
pub const FPS: f32 = 30.0;

/// How a stream is made.
#[derive(Debug, Clone, Copy)]
pub struct StreamOptions {
    /// Names the noise and segmenter draws (and, for rooms, the room and the walk).
    pub seed: u64,
    /// Simulated segmenter profile.
    pub profile: Profile,
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
}

/// Renders, perturbs, segments and writes every pose to `dir`. `render` draws a clean frame;
/// `on_frame` is told each finished frame index (for a progress bar). Returns what
/// `stream.json` records.
pub fn write_stream(
    dir: &Path,
    source: &str,
    render: &(dyn Fn(&Pose, &mut RenderedFrame) + Sync),
    poses: &[Pose],
    gt_points: &LabelledPoints,
    options: &StreamOptions,
    on_frame: &mut dyn FnMut(usize),
) -> Result<StreamInfo, SynthError> {
    let writer = StreamWriter::create(dir, &options.intrinsics)?;
    writer.write_gt_points(gt_points)?;
    let mut confusion: Confusion2d = [[0; 41]; 41];
    // Two buffers: frame i is encoded and written while frame i + 1 renders.
    let (mut current, mut next) = (
        (RenderedFrame::default(), Prediction::default()),
        (RenderedFrame::default(), Prediction::default()),
    );
    if let Some(first) = poses.first() {
        render_labelled(render, first, options, 0, &mut current.0, &mut current.1);
    }
    for (index, T_W_C) in poses.iter().enumerate() {
        accumulate(&mut confusion, &current.0.label, &current.1.label);
        let (written, ()) = rayon::join(
            || writer.write_frame(index, &current.0, &current.1, T_W_C),
            || {
                if let Some(pose) = poses.get(index + 1) {
                    render_labelled(
                        render,
                        pose,
                        options,
                        index as u64 + 1,
                        &mut next.0,
                        &mut next.1,
                    );
                }
            },
        );
        written?;
        std::mem::swap(&mut current, &mut next);
        on_frame(index);
    }
    let k = &options.intrinsics;
    let info = StreamInfo {
        source: source.into(),
        seed: options.seed,
        profile: options.profile,
        frame_count: poses.len(),
        intrinsics: [k.fx, k.fy, k.cx, k.cy],
        image_size: [k.width, k.height],
        miou_2d_percent: 100.0 * mean_iou_20(&confusion),
    };
    writer.finish(&info)?;
    Ok(info)
}

/// One frame in memory: clean render, sensor noise, simulated prediction.
pub fn render_labelled(
    render: &(dyn Fn(&Pose, &mut RenderedFrame) + Sync),
    T_W_C: &Pose,
    options: &StreamOptions,
    index: u64,
    frame: &mut RenderedFrame,
    prediction: &mut Prediction,
) {
    render(T_W_C, frame);
    add_sensor_noise(frame, options.seed, index);
    simulate_segmenter(frame, options.profile, options.seed, index, prediction);
}

/// Floor cells of a room at least `clearance_m` from every wall and object (the floor and the
/// ceiling do not block), checked at knee, hip and chest height on a 10 cm grid.
pub fn room_free_grid(scene: &Scene, clearance_m: f32) -> FreeGrid {
    let cell_m = 0.1;
    let nx = (scene.size_m.x / cell_m).ceil() as usize;
    let ny = (scene.size_m.y / cell_m).ceil() as usize;
    FreeGrid::from_fn([0.0, 0.0], cell_m, nx, ny, |x, y| {
        scene
            .primitives
            .iter()
            .filter(|p| p.label != 2 && p.label != 0)
            .all(|p| {
                [0.3, 0.9, 1.5]
                    .iter()
                    .all(|&z| !p.shape.contains(&Vector3::new(x, y, z), clearance_m))
            })
    })
}

/// The camera path through the room of `scene` for `frames` frames, of the kind its seed
/// names ([`PathKind::for_seed`]).
pub fn room_walk(scene: &Scene, frames: usize) -> Result<Vec<Pose>, SynthError> {
    room_path(scene, PathKind::for_seed(scene.seed), frames, FPS)
}

/// A camera path of `kind` through the room of `scene`: `frames` frames taken `fps` times a
/// second (fewer a second cover more of the room in as many frames).
pub fn room_path(
    scene: &Scene,
    kind: PathKind,
    frames: usize,
    fps: f32,
) -> Result<Vec<Pose>, SynthError> {
    let grid = room_free_grid(scene, kind.clearance_m());
    camera_path(kind, &grid, scene.seed, frames, fps).ok_or_else(|| SynthError::NoFreeSpace {
        what: format!("procedural room {}", scene.seed),
    })
}
