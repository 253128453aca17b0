//! Helpers shared by the reader tests: locating the real data, copying a few frames into a temp
//! folder, and independent encode/decode of the images (straight through the codec crates).

use nalgebra::Matrix4;
use std::path::{Path, PathBuf};
use svseg_core::Pose;

/// `../shared/data/<name>`, or `None` with a message so the test skips.
pub(crate) fn shared_dir(name: &str) -> Option<PathBuf> {
    match crate::shared_data_dir() {
        Some(data) => Some(data.join(name)),
        None => {
            eprintln!("skipping: ../shared/data not found (set SVSEG_SHARED_DATA)");
            None
        }
    }
}

pub(crate) fn seven_scenes_dir() -> Option<PathBuf> {
    shared_dir("7scenes-redkitchen")
}

/// Copies the intrinsics and frames `0..n` of a 7-Scenes folder.
pub(crate) fn copy_seven_scenes(src: &Path, dst: &Path, n: u32) {
    copy_seven_scenes_files(src, dst, n, &["color.jpg", "depth.png", "pose.txt"]);
}

/// [`copy_seven_scenes`] without the pose files: a stream with no poses.
pub(crate) fn copy_seven_scenes_without_poses(src: &Path, dst: &Path, n: u32) {
    copy_seven_scenes_files(src, dst, n, &["color.jpg", "depth.png"]);
}

fn copy_seven_scenes_files(src: &Path, dst: &Path, n: u32, suffixes: &[&str]) {
    std::fs::copy(
        src.join("camera-intrinsics.txt"),
        dst.join("camera-intrinsics.txt"),
    )
    .unwrap();
    for i in 0..n {
        for suffix in suffixes {
            let name = format!("frame-{i:06}.{suffix}");
            std::fs::copy(src.join(&name), dst.join(&name)).unwrap();
        }
    }
}

/// Rewrites `path` keeping only its first `len` bytes.
pub(crate) fn write_truncated(path: &Path, len: usize) {
    let bytes = std::fs::read(path).unwrap();
    std::fs::write(path, &bytes[..len]).unwrap();
}

/// Decodes a 16-bit grey PNG with the png crate alone.
pub(crate) fn decode_png16(path: &Path) -> ((u32, u32), Vec<u16>) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut bytes = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut bytes).unwrap();
    let values = bytes
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    ((info.width, info.height), values)
}

/// Decodes a JPEG to RGB with zune-jpeg's one-call API.
pub(crate) fn decode_jpeg(bytes: &[u8]) -> ((u32, u32), Vec<[u8; 3]>) {
    use zune_jpeg::zune_core::{bytestream::ZCursor, colorspace::ColorSpace, options};
    let opts = options::DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(bytes), opts);
    let rgb = decoder.decode().unwrap();
    let info = decoder.info().unwrap();
    let pixels = rgb.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
    ((u32::from(info.width), u32::from(info.height)), pixels)
}

fn write_png(
    path: &Path,
    w: u32,
    h: u32,
    colour: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut encoder = png::Encoder::new(file, w, h);
    encoder.set_color(colour);
    encoder.set_depth(depth);
    encoder
        .write_header()
        .unwrap()
        .write_image_data(data)
        .unwrap();
}

pub(crate) fn write_png16(path: &Path, w: u32, h: u32, values: &[u16]) {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
    write_png(
        path,
        w,
        h,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &bytes,
    );
}

pub(crate) fn write_png8(path: &Path, w: u32, h: u32, values: &[u8]) {
    write_png(
        path,
        w,
        h,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        values,
    );
}

pub(crate) fn write_png_rgb(path: &Path, w: u32, h: u32, pixels: &[[u8; 3]]) {
    write_png(
        path,
        w,
        h,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        pixels.as_flattened(),
    );
}

/// Reads a 4x4 text matrix with plain `str::parse`.
pub(crate) fn read_matrix(path: &Path) -> Matrix4<f64> {
    let text = std::fs::read_to_string(path).unwrap();
    let values: Vec<f64> = text
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    Matrix4::from_row_slice(&values[..16])
}

/// Asserts that `pose` equals the matrix `m`: translation within `t_tol`, rotation entries
/// within `r_tol`.
pub(crate) fn assert_pose_matches(pose: &Pose, m: &Matrix4<f64>, t_tol: f64, r_tol: f64) {
    let h = pose.to_homogeneous();
    for r in 0..4 {
        for c in 0..4 {
            let tol = if c == 3 { t_tol } else { r_tol };
            let diff = (f64::from(h[(r, c)]) - m[(r, c)]).abs();
            assert!(
                diff <= tol,
                "entry ({r},{c}): {} vs {} ({diff:e})",
                h[(r, c)],
                m[(r, c)]
            );
        }
    }
}

pub(crate) fn assert_pose_matches_file(pose: &Pose, path: &Path, t_tol: f64, r_tol: f64) {
    assert_pose_matches(pose, &read_matrix(path), t_tol, r_tol);
}

/// A valid 1x1 16-bit grey PNG (under 100 bytes) whose header is rewritten to claim `w`x`h`
/// (CRC fixed), so only a size check stands between it and a `w * h` allocation.
pub(crate) fn forged_png16(w: u32, h: u32) -> Vec<u8> {
    let mut bytes = Vec::new();
    let mut encoder = png::Encoder::new(&mut bytes, 1, 1);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Sixteen);
    let mut writer = encoder.write_header().unwrap();
    writer.write_image_data(&[0, 7]).unwrap();
    writer.finish().unwrap();
    // Signature (8), IHDR length and type (8), then width and height; CRC over type + data.
    bytes[16..20].copy_from_slice(&w.to_be_bytes());
    bytes[20..24].copy_from_slice(&h.to_be_bytes());
    let mut crc = flate2::Crc::new();
    crc.update(&bytes[12..29]);
    bytes[29..33].copy_from_slice(&crc.sum().to_be_bytes());
    bytes
}
