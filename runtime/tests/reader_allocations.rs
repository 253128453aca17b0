//! Readers decode into buffers kept across frames: reading a frame again allocates nothing for
//! its PNGs (the plain-PNG path keeps its inflater) and only what zune-jpeg allocates inside
//! each JPEG decode, which its API gives no way to keep (counted by a global allocator, so
//! this binary holds only these tests, serialised by a mutex).

use std::path::Path;
use svseg_runtime::dataset::{self, FrameBuffers, Sequence};

use svseg_test_support::counting_alloc::{self, CountingAlloc};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;
use counting_alloc::{allocations, serial};

/// Allocations of one zune-jpeg 0.5.15 decode of a 4:2:0 JPEG (7-Scenes): its component
/// table, a coefficient row per component (3), four upsampling rows per component (12) and the
/// upsampler's scratch row. `decode_into` writes the pixels into the kept buffer, but these
/// are `vec!`s made inside each decode; 0.5.17 makes 31 and decodes other pixels.
const JPEG_420_DECODE: usize = 17;
/// The same for a 4:4:4 JPEG (`svseg synth`): the component table and three coefficient rows;
/// nothing is upsampled.
const JPEG_444_DECODE: usize = 4;

/// Reads `index` once to grow the buffers, then again counting; returns the second count.
fn allocations_of_a_second_read(sequence: &mut dyn Sequence, index: usize) -> usize {
    let mut buffers = FrameBuffers::new();
    sequence.read_frame(index, &mut buffers).unwrap();
    let before = allocations();
    sequence.read_frame(index, &mut buffers).unwrap();
    allocations() - before
}

#[test]
fn a_seven_scenes_frame_read_again_allocates_only_inside_zune_jpeg() {
    let _serial = serial();
    let Some(data) = svseg_runtime::shared_data_dir() else {
        eprintln!("skipping: ../shared/data not found (set SVSEG_SHARED_DATA)");
        return;
    };
    let mut sequence = dataset::open(&data.join("7scenes-redkitchen"), None).unwrap();
    // One depth PNG, one 4:2:0 colour JPEG; paths, file bytes, pose text and pixels are reused.
    let n = allocations_of_a_second_read(sequence.as_mut(), 0);
    assert!(n <= JPEG_420_DECODE, "{n} allocations");
}

#[test]
fn a_labelled_frame_read_again_allocates_only_inside_zune_jpeg() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let stream = dir.path().join("stream");
    write_labelled_stream(&stream);
    let mut sequence = dataset::open(&stream, None).unwrap();
    assert!(sequence.len() >= 2);
    // Depth, GT labels, 2D labels and confidences are PNGs; colour is a 4:4:4 JPEG.
    let n = allocations_of_a_second_read(sequence.as_mut(), 1);
    assert!(n <= JPEG_444_DECODE, "{n} allocations");
}

#[test]
fn a_frame_of_pngs_only_read_again_allocates_nothing() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("rgbd_dataset_freiburg1_xyz");
    write_tum_of_pngs(&root);
    let mut sequence = dataset::open(&root, None).unwrap();
    assert_eq!(sequence.format(), dataset::Format::Tum);
    // A 16-bit depth PNG and an RGB colour PNG, 640x480 as TUM has them.
    assert_eq!(allocations_of_a_second_read(sequence.as_mut(), 1), 0);
}

/// A small ScanNet-export stream with every label folder, as `svseg synth` writes it.
fn write_labelled_stream(out: &Path) {
    let args = svseg_runtime::cli::synth::Args {
        seed: 1,
        out: out.to_path_buf(),
        frames: 2,
        profile: svseg_runtime::synth::segmenter::Profile::Typical,
        gt_spacing_m: 0.5,
        path: None,
        fps: 30,
        width: 64,
        height: 48,
    };
    svseg_runtime::cli::synth::run(&args).unwrap();
}

/// A two-frame TUM folder: 16-bit depth and RGB colour PNGs of a gradient, identity poses.
fn write_tum_of_pngs(root: &Path) {
    let (w, h) = (640, 480);
    for folder in ["rgb", "depth"] {
        std::fs::create_dir_all(root.join(folder)).unwrap();
    }
    let (mut rgb, mut depth, mut truth) = (String::new(), String::new(), String::new());
    for i in 0..2 {
        let t = 1305031102.0 + f64::from(i) / 30.0;
        let mm: Vec<u8> = (0..w * h)
            .flat_map(|p| ((5000 + (p % w) * 8 + i) as u16).to_be_bytes())
            .collect();
        let colour: Vec<u8> = (0..w * h * 3).map(|p| (p / 7 + i) as u8).collect();
        let png_path = |folder: &str| format!("{folder}/{t:.6}.png");
        write_png(
            &root.join(png_path("depth")),
            (w, h),
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
            &mm,
        );
        write_png(
            &root.join(png_path("rgb")),
            (w, h),
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &colour,
        );
        depth += &format!("{t:.6} {}\n", png_path("depth"));
        rgb += &format!("{t:.6} {}\n", png_path("rgb"));
        truth += &format!("{t:.4} 0 0 0 0 0 0 1\n");
    }
    std::fs::write(root.join("rgb.txt"), rgb).unwrap();
    std::fs::write(root.join("depth.txt"), depth).unwrap();
    std::fs::write(root.join("groundtruth.txt"), truth).unwrap();
}

fn write_png(
    path: &Path,
    (w, h): (u32, u32),
    colour: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut encoder = png::Encoder::new(file, w, h);
    encoder.set_color(colour);
    encoder.set_depth(depth);
    let mut writer = encoder.write_header().unwrap();
    writer.write_image_data(data).unwrap();
    writer.finish().unwrap();
}
