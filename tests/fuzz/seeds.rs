//! Valid seed inputs, written at test time: a one-frame ScanNet export from the synthetic
//! stream writer (32 × 24), and small 7-Scenes, ICL-NUIM, TUM, `.sens`, npy, Pointcept, PLY,
//! eval, weights and samples inputs encoded here.

use super::mutate::Repair;
use std::path::{Path, PathBuf};
use svseg_core::model::samples::{SampleHeader, SampleWriter};
use svseg_core::model::{format::Precision, Architecture, ModelWeights};
use svseg_core::{Intrinsics, Pose};
use svseg_runtime::points::{write_points_ply, LabelledPoints};
use svseg_runtime::synth::segmenter::Prediction;
use svseg_runtime::synth::write::StreamWriter;
use svseg_runtime::synth::RenderedFrame;

/// Which file of the folder is mutated, its header offsets and its checksum repair.
pub struct Seed {
    pub file: PathBuf,
    pub hot: Vec<usize>,
    pub repair: Repair,
}

const W: u32 = 32;
const H: u32 = 24;
/// PNG IHDR: width, height, bit depth, colour type, compression, filter, interlace.
const PNG_HOT: [usize; 7] = [16, 20, 24, 25, 26, 27, 28];

fn seed(file: &str, hot: &[usize], repair: Repair) -> Seed {
    Seed {
        file: file.into(),
        hot: hot.to_vec(),
        repair,
    }
}

fn intrinsics() -> Intrinsics {
    Intrinsics {
        fx: 30.0,
        fy: 30.0,
        cx: 15.5,
        cy: 11.5,
        width: W,
        height: H,
    }
}

/// A grey PNG of `w` × `h` with the given bit depth and pixel bytes.
pub fn png(w: u32, h: u32, depth: png::BitDepth, colour: png::ColorType, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, w, h);
        e.set_color(colour);
        e.set_depth(depth);
        let mut writer = e.write_header().unwrap();
        writer.write_image_data(data).unwrap();
    }
    out
}

fn grey16(w: u32, h: u32, value: impl Fn(usize) -> u16) -> Vec<u8> {
    let data: Vec<u8> = (0..(w * h) as usize)
        .flat_map(|i| value(i).to_be_bytes())
        .collect();
    png(
        w,
        h,
        png::BitDepth::Sixteen,
        png::ColorType::Grayscale,
        &data,
    )
}

/// `frames` frames of a ScanNet export with labels, 2D labels and confidences.
fn scannet_frames(root: &Path, frames: usize) {
    let writer = StreamWriter::create(root, &intrinsics()).unwrap();
    let n = (W * H) as usize;
    let frame = RenderedFrame {
        width: W,
        height: H,
        depth_mm: (0..n).map(|i| 800 + (i % 97) as u16 * 10).collect(),
        colour: (0..n).map(|i| [(i % 251) as u8, 90, 200]).collect(),
        label: (0..n).map(|i| (i % 40) as u8).collect(),
        ..Default::default()
    };
    let prediction = Prediction {
        label: (0..n).map(|i| (i % 20) as u8 + 1).collect(),
        confidence: (0..n).map(|i| (i % 256) as u8).collect(),
    };
    for i in 0..frames {
        writer
            .write_frame(i, &frame, &prediction, &Pose::identity())
            .unwrap();
    }
}

/// One frame: the mutated file is frame 0's, a second frame would only cost time.
fn scannet(root: &Path) {
    scannet_frames(root, 1);
}

pub fn scannet_depth(root: &Path) -> Seed {
    scannet(root);
    seed("depth/0.png", &PNG_HOT, Repair::Png)
}

/// Offsets of the SOF0 height and width of a JPEG.
fn jpeg_hot(bytes: &[u8]) -> Vec<usize> {
    let sof = bytes
        .windows(2)
        .position(|w| w == [0xff, 0xc0])
        .unwrap_or(0);
    vec![sof + 2, sof + 4, sof + 5, sof + 7, sof + 9]
}

pub fn scannet_colour(root: &Path) -> Seed {
    scannet(root);
    let bytes = std::fs::read(root.join("color/0.jpg")).unwrap();
    seed("color/0.jpg", &jpeg_hot(&bytes), Repair::None)
}

pub fn scannet_label8(root: &Path) -> Seed {
    scannet(root);
    seed("label-nyu40/0.png", &PNG_HOT, Repair::Png)
}

pub fn scannet_label16(root: &Path) -> Seed {
    scannet(root);
    let bytes = grey16(W, H, |i| (i % 41) as u16);
    std::fs::write(root.join("label-nyu40/0.png"), bytes).unwrap();
    seed("label-nyu40/0.png", &PNG_HOT, Repair::Png)
}

pub fn scannet_labels2d(root: &Path) -> Seed {
    scannet(root);
    seed("labels2d/0.png", &PNG_HOT, Repair::Png)
}

pub fn scannet_conf8(root: &Path) -> Seed {
    scannet(root);
    seed("labels2d/0-conf.png", &PNG_HOT, Repair::Png)
}

pub fn scannet_conf16(root: &Path) -> Seed {
    scannet(root);
    let bytes = grey16(W, H, |i| (i * 300 % 65536) as u16);
    std::fs::write(root.join("labels2d/0-conf.png"), bytes).unwrap();
    seed("labels2d/0-conf.png", &PNG_HOT, Repair::Png)
}

pub fn scannet_pose(root: &Path) -> Seed {
    scannet(root);
    let pose = "0.6 -0.8 0 1.5\n0.8 0.6 0 -2.25\n0 0 1 1.25\n0 0 0 1\n";
    std::fs::write(root.join("pose/0.txt"), pose).unwrap();
    seed("pose/0.txt", &[], Repair::None)
}

pub fn scannet_intrinsics(root: &Path) -> Seed {
    scannet(root);
    seed("intrinsic/intrinsic_depth.txt", &[], Repair::None)
}

/// 7-Scenes: the intrinsics and one frame's files (only `open` reads the intrinsics).
pub fn seven_scenes_intrinsics(root: &Path) -> Seed {
    std::fs::write(
        root.join("camera-intrinsics.txt"),
        "585 0 320\n0 585 240\n0 0 1\n",
    )
    .unwrap();
    let depth = grey16(640, 480, |i| (i % 4000) as u16);
    std::fs::write(root.join("frame-000000.depth.png"), depth).unwrap();
    let pose = "1 0 0 0.5\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    std::fs::write(root.join("frame-000000.pose.txt"), pose).unwrap();
    let colour = png(
        640,
        480,
        png::BitDepth::Eight,
        png::ColorType::Rgb,
        &vec![120; 640 * 480 * 3],
    );
    std::fs::write(root.join("frame-000000.color.jpg"), colour).unwrap();
    seed("camera-intrinsics.txt", &[], Repair::None)
}

/// ICL-NUIM: the ScanNet frames' images under Open3D names, a camera json and a trajectory.
fn icl(root: &Path) {
    let tmp = root.join("scannet");
    std::fs::create_dir_all(&tmp).unwrap();
    scannet_frames(&tmp, 2);
    for sub in ["color", "depth"] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
    }
    for i in 0..2 {
        std::fs::copy(
            tmp.join(format!("color/{i}.jpg")),
            root.join(format!("color/{i:05}.jpg")),
        )
        .unwrap();
        std::fs::copy(
            tmp.join(format!("depth/{i}.png")),
            root.join(format!("depth/{i:05}.png")),
        )
        .unwrap();
    }
    let camera = format!(
        "{{\"width\": {W}, \"height\": {H}, \"intrinsic_matrix\": [30.0, 0, 0, 0, 30.0, 0, 15.5, 11.5, 1]}}"
    );
    std::fs::write(root.join("camera_primesense.json"), camera).unwrap();
    let mut log = String::new();
    for i in 0..2 {
        log += &format!(
            "{i} {i} {}\n1 0 0 {i}\n0 1 0 0\n0 0 1 0.5\n0 0 0 1\n",
            i + 1
        );
    }
    std::fs::write(root.join("trajectory.log"), log).unwrap();
}

pub fn icl_trajectory(root: &Path) -> Seed {
    icl(root);
    seed("trajectory.log", &[], Repair::None)
}

pub fn icl_camera(root: &Path) -> Seed {
    icl(root);
    seed("camera_primesense.json", &[], Repair::None)
}

/// TUM: one associated frame of 640 × 480 PNGs.
fn tum(root: &Path) {
    for sub in ["rgb", "depth"] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
    }
    let depth = grey16(640, 480, |i| (i % 20000) as u16);
    std::fs::write(root.join("depth/1.0.png"), depth).unwrap();
    let colour = png(
        640,
        480,
        png::BitDepth::Eight,
        png::ColorType::Rgb,
        &vec![80; 640 * 480 * 3],
    );
    std::fs::write(root.join("rgb/1.0.png"), colour).unwrap();
    std::fs::write(root.join("rgb.txt"), "# colour\n1.0 rgb/1.0.png\n").unwrap();
    std::fs::write(
        root.join("depth.txt"),
        "# depth\n1.0 depth/1.0.png\n1.01 depth/1.0.png\n",
    )
    .unwrap();
    std::fs::write(
        root.join("groundtruth.txt"),
        "# tx ty tz qx qy qz qw\n0.99 1.5 -0.5 1.25 0 0 0.38268343 0.92387953\n1.005 1.5 -0.5 1.25 0 0 0 1\n",
    )
    .unwrap();
}

pub fn tum_groundtruth(root: &Path) -> Seed {
    tum(root);
    seed("groundtruth.txt", &[], Repair::None)
}

pub fn tum_depth_list(root: &Path) -> Seed {
    tum(root);
    seed("depth.txt", &[], Repair::None)
}

/// A zlib stream of stored (uncompressed) deflate blocks.
fn zlib_stored(data: &[u8]) -> Vec<u8> {
    let mut out = vec![0x78, 0x01];
    let chunks: Vec<&[u8]> = data.chunks(65535).collect();
    for (i, chunk) in chunks.iter().enumerate() {
        out.push(u8::from(i + 1 == chunks.len()));
        let len = chunk.len() as u16;
        out.extend(len.to_le_bytes());
        out.extend((!len).to_le_bytes());
        out.extend_from_slice(chunk);
    }
    let (mut a, mut b) = (1u32, 0u32);
    for &x in data {
        a = (a + u32::from(x)) % 65521;
        b = (b + a) % 65521;
    }
    out.extend(((b << 16) | a).to_be_bytes());
    out
}

/// A two-frame `.sens` file with the ScanNet frames' JPEG and a stored-zlib depth.
pub fn sens(root: &Path) -> Seed {
    let tmp = root.join("scannet");
    std::fs::create_dir_all(&tmp).unwrap();
    scannet_frames(&tmp, 2);
    let jpeg = std::fs::read(tmp.join("color/0.jpg")).unwrap();
    let depth: Vec<u8> = (0..W * H)
        .flat_map(|i| (900 + i as u16).to_le_bytes())
        .collect();
    let depth = zlib_stored(&depth);
    let mut b = Vec::new();
    let mut hot = Vec::new();
    let f32s = |b: &mut Vec<u8>, v: &[f32]| v.iter().for_each(|x| b.extend(x.to_le_bytes()));
    let k = [
        30.0, 0.0, 15.5, 0.0, 0.0, 30.0, 11.5, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ];
    let identity = [
        1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ];
    hot.push(b.len());
    b.extend(4u32.to_le_bytes());
    hot.push(b.len());
    b.extend(6u64.to_le_bytes());
    b.extend(b"fuzzer");
    for m in [&k, &identity, &k, &identity] {
        hot.push(b.len());
        f32s(&mut b, m);
    }
    for v in [2i32, 1] {
        hot.push(b.len());
        b.extend(v.to_le_bytes());
    }
    for v in [W, H, W, H] {
        hot.push(b.len());
        b.extend(v.to_le_bytes());
    }
    hot.push(b.len());
    b.extend(1000f32.to_le_bytes());
    hot.push(b.len());
    b.extend(2u64.to_le_bytes());
    for _ in 0..2 {
        hot.push(b.len());
        f32s(&mut b, &identity);
        b.extend(0u64.to_le_bytes());
        b.extend(0u64.to_le_bytes());
        hot.push(b.len());
        b.extend((jpeg.len() as u64).to_le_bytes());
        hot.push(b.len());
        b.extend((depth.len() as u64).to_le_bytes());
        b.extend_from_slice(&jpeg);
        hot.push(b.len());
        b.extend_from_slice(&depth);
    }
    std::fs::write(root.join("scene.sens"), b).unwrap();
    seed("scene.sens", &hot, Repair::None)
}

/// An npy file (version 1.0) of `descr` with `shape` holding `data`.
pub fn npy(descr: &str, shape: &[usize], data: &[u8]) -> (Vec<u8>, Vec<usize>) {
    let shape_text = match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_text}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    // Hot: the version, the header length, the dtype letter and the shape digits.
    let hot = vec![
        6,
        7,
        8,
        9,
        10 + 11,
        10 + 12,
        10 + header.find('(').unwrap() + 1,
    ];
    out.extend_from_slice(data);
    (out, hot)
}

const POINTS: usize = 12;

fn coords(columns: usize) -> Vec<u8> {
    (0..POINTS * columns)
        .flat_map(|i| {
            let v = if i % columns >= 3 {
                (i * 37 % 256) as f32
            } else {
                i as f32 * 0.1
            };
            v.to_le_bytes()
        })
        .collect()
}

fn write_npy_pair(root: &Path) -> (Vec<usize>, Vec<usize>) {
    let (vert, vert_hot) = npy("<f4", &[POINTS, 6], &coords(6));
    std::fs::write(root.join("scene_vert_all.npy"), vert).unwrap();
    let labels: Vec<u8> = (0..POINTS as u32)
        .flat_map(|i| (i % 40).to_le_bytes())
        .collect();
    let (lab, lab_hot) = npy("<u4", &[POINTS], &labels);
    std::fs::write(root.join("scene_sem_label_all.npy"), lab).unwrap();
    (vert_hot, lab_hot)
}

pub fn npy_vertices(root: &Path) -> Seed {
    let (hot, _) = write_npy_pair(root);
    seed("scene_vert_all.npy", &hot, Repair::None)
}

pub fn npy_labels(root: &Path) -> Seed {
    let (_, hot) = write_npy_pair(root);
    seed("scene_sem_label_all.npy", &hot, Repair::None)
}

fn pointcept(root: &Path) -> (Vec<usize>, Vec<usize>) {
    let (coord, coord_hot) = npy("<f4", &[POINTS, 3], &coords(3));
    std::fs::write(root.join("coord.npy"), coord).unwrap();
    let colour: Vec<u8> = (0..POINTS * 3).map(|i| (i * 7) as u8).collect();
    std::fs::write(root.join("color.npy"), npy("|u1", &[POINTS, 3], &colour).0).unwrap();
    let normal: Vec<u8> = (0..POINTS * 3)
        .flat_map(|i| f32::from(u8::from(i % 3 == 2)).to_le_bytes())
        .collect();
    std::fs::write(root.join("normal.npy"), npy("<f4", &[POINTS, 3], &normal).0).unwrap();
    let segment: Vec<u8> = (0..POINTS as i64)
        .flat_map(|i| (i % 21 - 1).to_le_bytes())
        .collect();
    let (seg, seg_hot) = npy("<i8", &[POINTS], &segment);
    std::fs::write(root.join("segment20.npy"), seg).unwrap();
    (coord_hot, seg_hot)
}

pub fn pointcept_coord(root: &Path) -> Seed {
    let (hot, _) = pointcept(root);
    seed("coord.npy", &hot, Repair::None)
}

pub fn pointcept_segment(root: &Path) -> Seed {
    let (_, hot) = pointcept(root);
    seed("segment20.npy", &hot, Repair::None)
}

fn points() -> LabelledPoints {
    LabelledPoints {
        positions_m: (0..POINTS).map(|i| [i as f32 * 0.1, 0.5, -0.25]).collect(),
        colours: (0..POINTS).map(|i| [i as u8 * 9, 3, 250]).collect(),
        normals: Some(vec![[0.0, 0.0, 1.0]; POINTS]),
        labels: (0..POINTS as u32).map(|i| i % 40).collect(),
    }
}

pub fn ply_binary(root: &Path) -> Seed {
    let path = root.join("points.ply");
    write_points_ply(&path, &points()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let body = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .map_or(0, |p| p + 11);
    seed(
        "points.ply",
        &[body, body + 4, body + 8, body + 12],
        Repair::None,
    )
}

pub fn ply_ascii(root: &Path) -> Seed {
    let p = points();
    let mut text = format!(
        "ply\nformat ascii 1.0\ncomment fuzz seed\nelement vertex {POINTS}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\n\
         property int label\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    );
    for i in 0..POINTS {
        let ([x, y, z], [r, g, b]) = (p.positions_m[i], p.colours[i]);
        text += &format!("{x} {y} {z} {r} {g} {b} {}\n", p.labels[i]);
    }
    text += "3 0 1 2\n";
    std::fs::write(root.join("points.ply"), text).unwrap();
    seed("points.ply", &[], Repair::None)
}

pub fn eval_txt(root: &Path) -> Seed {
    let text: String = (0..POINTS).map(|i| format!("{}\n", i % 40)).collect();
    std::fs::write(root.join("scene.txt"), text).unwrap();
    seed("scene.txt", &[], Repair::None)
}

pub fn eval_npy(root: &Path) -> Seed {
    let labels: Vec<u8> = (0..POINTS as i32)
        .flat_map(|i| (i % 40).to_le_bytes())
        .collect();
    let (bytes, hot) = npy("<i4", &[POINTS], &labels);
    std::fs::write(root.join("scene.npy"), bytes).unwrap();
    seed("scene.npy", &hot, Repair::None)
}

/// A small seeded model's weights file.
pub fn weights(half: bool) -> Vec<u8> {
    let arch = Architecture {
        k_neighbours: 3,
        classes: 4,
        weight_net_widths: vec![3, 8, 5],
        mlp_widths: vec![13 * 5, 7, 4],
    };
    let precision = if half { Precision::F16 } else { Precision::F32 };
    ModelWeights::seeded(arch, 11)
        .to_bytes_with(precision)
        .unwrap()
}

/// A samples file of three records (K = 3, M = 4).
pub fn samples() -> Vec<u8> {
    let header = SampleHeader {
        k: 3,
        classes: 4,
        class_map_nyu40: vec![1, 2, 5, 39],
        label_weighting: Default::default(),
    };
    let (d_len, x_len) = (header.displacement_len(), header.feature_len());
    let mut writer = SampleWriter::new(Vec::new(), header).unwrap();
    for r in 0..3 {
        // The first neighbour is the supervoxel itself: displacement 0.
        let d: Vec<f32> = (0..d_len)
            .map(|i| (i / 3 * (i + r)) as f32 * 0.01)
            .collect();
        let x: Vec<f32> = (0..x_len).map(|i| (i * r) as f32 * 0.1).collect();
        writer.write(&d, &x, r as u16, 1.0 + r as f32).unwrap();
    }
    writer.finish().unwrap()
}
