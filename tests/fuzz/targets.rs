//! The fuzzed parsers: each target builds a valid dataset, file or byte string, names the file
//! (or bytes) that is mutated and how the public reader is driven. File targets overwrite one
//! file of a valid dataset and open and read it as the CLI would; byte targets call the core's
//! decoders directly.

use super::mutate::Repair;
use super::seeds;
use std::io::Cursor;
use std::path::{Path, PathBuf};
use svseg_core::model::samples::SampleReader;
use svseg_core::model::{Model, ModelWeights};
use svseg_runtime::dataset::{self, Format, FrameBuffers};
use svseg_runtime::{eval, points};
use tempfile::TempDir;

/// A target's state across its cases.
pub trait State {
    /// The valid input that is mutated.
    fn seed(&self) -> &[u8];
    /// Offsets of header fields worth setting to extremes.
    fn hot_offsets(&self) -> &[usize];
    /// Checksums to repair after mutation.
    fn repair(&self) -> Repair;
    /// Feeds `input` to the parser; a panic fails the case. True when it was read in full
    /// without error (the seed must be).
    fn run(&mut self, input: &[u8]) -> bool;
}

/// A named target.
pub struct Target {
    pub name: &'static str,
    pub setup: fn() -> Box<dyn State>,
}

/// One file of a dataset folder is replaced by the input, then `read` drives the reader.
struct FileState {
    _dir: TempDir,
    root: PathBuf,
    file: PathBuf,
    seed: Vec<u8>,
    hot: Vec<usize>,
    repair: Repair,
    read: fn(&Path, &mut FrameBuffers) -> bool,
    buffers: FrameBuffers,
}

impl State for FileState {
    fn seed(&self) -> &[u8] {
        &self.seed
    }
    fn hot_offsets(&self) -> &[usize] {
        &self.hot
    }
    fn repair(&self) -> Repair {
        self.repair
    }
    fn run(&mut self, input: &[u8]) -> bool {
        std::fs::write(&self.file, input).unwrap();
        (self.read)(&self.root, &mut self.buffers)
    }
}

/// The input is handed to `run` as bytes.
struct BytesState {
    seed: Vec<u8>,
    hot: Vec<usize>,
    run: fn(&[u8]) -> bool,
}

impl State for BytesState {
    fn seed(&self) -> &[u8] {
        &self.seed
    }
    fn hot_offsets(&self) -> &[usize] {
        &self.hot
    }
    fn repair(&self) -> Repair {
        Repair::None
    }
    fn run(&mut self, input: &[u8]) -> bool {
        (self.run)(input)
    }
}

/// Opens `root` as `format` and reads its first frames; every error is rendered (its
/// `Display` must not panic either).
fn read_dataset(root: &Path, format: Format, buffers: &mut FrameBuffers) -> bool {
    match dataset::open(root, Some(format)) {
        Ok(mut seq) => {
            let mut all = true;
            for i in 0..seq.len().min(2) {
                if let Err(e) = seq.read_frame(i, buffers) {
                    all = ok::<(), _>(Err(e));
                }
            }
            all
        }
        Err(e) => ok::<(), _>(Err(e)),
    }
}

/// Whether `result` is Ok; an error is rendered (its `Display` must not panic either).
fn ok<T, E: std::fmt::Display>(result: Result<T, E>) -> bool {
    result.map_err(|e| e.to_string()).is_ok()
}

fn read_scannet(root: &Path, b: &mut FrameBuffers) -> bool {
    read_dataset(root, Format::ScanNetExport, b)
}
fn read_seven_scenes(root: &Path, b: &mut FrameBuffers) -> bool {
    read_dataset(root, Format::SevenScenes, b)
}
fn read_icl(root: &Path, b: &mut FrameBuffers) -> bool {
    read_dataset(root, Format::IclNuim, b)
}
fn read_tum(root: &Path, b: &mut FrameBuffers) -> bool {
    read_dataset(root, Format::Tum, b)
}
fn read_sens(root: &Path, b: &mut FrameBuffers) -> bool {
    read_dataset(&root.join("scene.sens"), Format::ScanNetSens, b)
}
fn read_npy_pair(root: &Path, _: &mut FrameBuffers) -> bool {
    ok(points::read_points(&root.join("scene_vert_all.npy")))
}
fn read_pointcept(root: &Path, _: &mut FrameBuffers) -> bool {
    ok(points::read_points(root))
}
fn read_ply(root: &Path, _: &mut FrameBuffers) -> bool {
    ok(points::read_points(&root.join("points.ply")))
}
fn read_eval_txt(root: &Path, _: &mut FrameBuffers) -> bool {
    let path = root.join("scene.txt");
    ok(eval::label_files::read_benchmark_txt(&path))
}
fn read_eval_npy(root: &Path, _: &mut FrameBuffers) -> bool {
    let path = root.join("scene.npy");
    ok(eval::label_files::read_label_npy(&path))
}

/// A file target over the dataset `make` writes into a fresh folder.
fn file_target(
    make: fn(&Path) -> seeds::Seed,
    read: fn(&Path, &mut FrameBuffers) -> bool,
) -> Box<dyn State> {
    let dir = tempfile::Builder::new()
        .prefix("svseg-fuzz-")
        .tempdir()
        .unwrap();
    let root = dir.path().to_path_buf();
    let seed = make(&root);
    let file = root.join(&seed.file);
    let bytes = std::fs::read(&file).unwrap();
    Box::new(FileState {
        _dir: dir,
        root,
        file,
        hot: seed.hot,
        repair: seed.repair,
        seed: bytes,
        read,
        buffers: FrameBuffers::new(),
    })
}

fn weights(input: &[u8]) -> bool {
    match ModelWeights::from_bytes(input) {
        Ok(w) => ok(Model::new(&w)),
        Err(e) => ok::<(), _>(Err(e)),
    }
}

fn samples(input: &[u8]) -> bool {
    let mut reader = match SampleReader::new(Cursor::new(input)) {
        Ok(r) => r,
        Err(e) => return ok::<(), _>(Err(e)),
    };
    let header = reader.header().clone();
    let mut d = vec![0.0; header.displacement_len()];
    let mut x = vec![0.0; header.feature_len()];
    loop {
        match reader.read(&mut d, &mut x) {
            Ok(Some(_)) => {}
            Ok(None) => return true,
            Err(e) => return ok::<(), _>(Err(e)),
        }
    }
}

macro_rules! file {
    ($name:literal, $make:expr, $read:expr) => {
        Target {
            name: $name,
            setup: || file_target($make, $read),
        }
    };
}

pub static ALL: &[Target] = &[
    file!("depth_png", seeds::scannet_depth, read_scannet),
    file!("colour_jpeg", seeds::scannet_colour, read_scannet),
    file!("label_png8", seeds::scannet_label8, read_scannet),
    file!("label_png16", seeds::scannet_label16, read_scannet),
    file!("labels2d_png", seeds::scannet_labels2d, read_scannet),
    file!("confidence_png8", seeds::scannet_conf8, read_scannet),
    file!("confidence_png16", seeds::scannet_conf16, read_scannet),
    file!("pose_txt", seeds::scannet_pose, read_scannet),
    file!("intrinsics_txt", seeds::scannet_intrinsics, read_scannet),
    file!(
        "seven_scenes_intrinsics",
        seeds::seven_scenes_intrinsics,
        read_seven_scenes
    ),
    file!("trajectory_log", seeds::icl_trajectory, read_icl),
    file!("camera_json", seeds::icl_camera, read_icl),
    file!("tum_groundtruth", seeds::tum_groundtruth, read_tum),
    file!("tum_depth_list", seeds::tum_depth_list, read_tum),
    file!("sens", seeds::sens, read_sens),
    file!("npy_vertices", seeds::npy_vertices, read_npy_pair),
    file!("npy_labels", seeds::npy_labels, read_npy_pair),
    file!("pointcept_coord", seeds::pointcept_coord, read_pointcept),
    file!(
        "pointcept_segment",
        seeds::pointcept_segment,
        read_pointcept
    ),
    file!("ply_binary", seeds::ply_binary, read_ply),
    file!("ply_ascii", seeds::ply_ascii, read_ply),
    file!("eval_txt", seeds::eval_txt, read_eval_txt),
    file!("eval_npy", seeds::eval_npy, read_eval_npy),
    Target {
        name: "weights_f32",
        setup: || {
            let seed = seeds::weights(false);
            Box::new(BytesState {
                hot: (8..48).collect(),
                seed,
                run: weights,
            })
        },
    },
    Target {
        name: "weights_f16",
        setup: || {
            let seed = seeds::weights(true);
            Box::new(BytesState {
                hot: (8..48).collect(),
                seed,
                run: weights,
            })
        },
    },
    Target {
        name: "samples",
        setup: || {
            Box::new(BytesState {
                seed: seeds::samples(),
                hot: vec![8, 12, 16, 20, 24, 28],
                run: samples,
            })
        },
    },
];
