//! `.sens` tests on files written here from 7-Scenes frames (JPEG bytes as-is, depth
//! zlib-compressed): round trip, wrong version, short reads.

use super::*;
use crate::dataset::open;
use crate::dataset::test_support::{
    assert_pose_matches, decode_jpeg, decode_png16, read_matrix, seven_scenes_dir,
};
use std::io::Write;

const FRAMES: usize = 3;

fn put_matrix(out: &mut Vec<u8>, m: &Matrix4<f64>) {
    for r in 0..4 {
        for c in 0..4 {
            out.extend((m[(r, c)] as f32).to_le_bytes());
        }
    }
}

/// Writes a `.sens` of 7-Scenes frames `0..FRAMES`; returns the byte offset where each frame's
/// record starts.
fn write_sens(src: &Path, path: &Path, version: u32) -> Vec<usize> {
    let mut out = Vec::new();
    out.extend(version.to_le_bytes());
    let name = b"Kinect v1 (7-Scenes)";
    out.extend((name.len() as u64).to_le_bytes());
    out.extend(name);
    let k = Matrix4::from_row_slice(&[
        585.0, 0.0, 320.0, 0.0, 0.0, 585.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ]);
    for m in [k, Matrix4::identity(), k, Matrix4::identity()] {
        put_matrix(&mut out, &m);
    }
    out.extend(2i32.to_le_bytes());
    out.extend(1i32.to_le_bytes());
    for v in [640u32, 480, 640, 480] {
        out.extend(v.to_le_bytes());
    }
    out.extend(1000f32.to_le_bytes());
    out.extend((FRAMES as u64).to_le_bytes());
    let mut starts = Vec::new();
    for i in 0..FRAMES {
        starts.push(out.len());
        let file = |suffix: &str| src.join(format!("frame-{i:06}.{suffix}"));
        put_matrix(&mut out, &read_matrix(&file("pose.txt")));
        out.extend((i as u64 * 33_000).to_le_bytes());
        out.extend((i as u64 * 33_000 + 1).to_le_bytes());
        let colour = std::fs::read(file("color.jpg")).unwrap();
        let (_, depth) = decode_png16(&file("depth.png"));
        let raw: Vec<u8> = depth.iter().flat_map(|d| d.to_le_bytes()).collect();
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
        z.write_all(&raw).unwrap();
        let depth_blob = z.finish().unwrap();
        out.extend((colour.len() as u64).to_le_bytes());
        out.extend((depth_blob.len() as u64).to_le_bytes());
        out.extend(&colour);
        out.extend(&depth_blob);
    }
    std::fs::write(path, &out).unwrap();
    starts
}

#[test]
fn round_trip_equals_the_seven_scenes_frames() {
    let Some(src) = seven_scenes_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("scene.sens");
    write_sens(&src, &path, 4);
    let mut sequence = open(&path, None).unwrap();
    assert_eq!(sequence.format(), Format::ScanNetSens);
    assert_eq!(sequence.len(), FRAMES);
    assert!(sequence.has_poses());
    assert_eq!(sequence.depth_unit_m(), 0.001);
    let k = sequence.intrinsics();
    assert_eq!(
        (k.fx, k.fy, k.cx, k.cy, k.width, k.height),
        (585.0, 585.0, 320.0, 240.0, 640, 480)
    );
    let mut buffers = FrameBuffers::new();
    for i in (0..FRAMES).rev() {
        sequence.read_frame(i, &mut buffers).unwrap();
        let file = |suffix: &str| src.join(format!("frame-{i:06}.{suffix}"));
        let (_, depth) = decode_png16(&file("depth.png"));
        let expected: Vec<u16> = depth
            .iter()
            .map(|&d| if d == u16::MAX { 0 } else { d })
            .collect();
        assert_eq!(buffers.depth, expected, "frame {i} depth");
        if i == 0 {
            assert_eq!(buffers.depth[240 * 640 + 320], 1382);
        }
        let (_, colour) = decode_jpeg(&std::fs::read(file("color.jpg")).unwrap());
        assert_eq!(buffers.colour, colour, "frame {i} colour");
        // Stored as f32, then re-orthonormalised (7-Scenes rotations are rounded to ~1e-4).
        assert_pose_matches(&buffers.T_W_C, &read_matrix(&file("pose.txt")), 1e-6, 1e-4);
        assert!(buffers.labels_gt.is_none() && buffers.labels2d.is_none());
    }
}

#[test]
fn wrong_version_is_refused() {
    let Some(src) = seven_scenes_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("old.sens");
    write_sens(&src, &path, 3);
    let err = ScanNetSens::open(&path).unwrap_err();
    assert!(
        matches!(&err, DatasetError::SensVersion { path: p, found: 3 } if *p == path),
        "{err}"
    );
    assert!(err.to_string().contains("old.sens"), "{err}");
}

#[test]
fn short_reads_are_truncation_errors() {
    let Some(src) = seven_scenes_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("cut.sens");
    let starts = write_sens(&src, &path, 4);
    let bytes = std::fs::read(&path).unwrap();

    // Cut in the middle of frame 1's blobs.
    std::fs::write(&path, &bytes[..starts[1] + 96 + 1000]).unwrap();
    let err = ScanNetSens::open(&path).unwrap_err();
    match &err {
        DatasetError::SensTruncated { path: p, part, .. } => {
            assert_eq!((p, part.as_str()), (&path, "frame 1"));
        }
        other => panic!("{other}"),
    }
    // Cut inside frame 2's record header.
    std::fs::write(&path, &bytes[..starts[2] + 20]).unwrap();
    let err = ScanNetSens::open(&path).unwrap_err();
    assert!(
        matches!(&err, DatasetError::SensTruncated { part, offset, .. } if part == "frame 2" && *offset as usize == starts[2] + 20),
        "{err}"
    );
    // Cut inside the file header.
    std::fs::write(&path, &bytes[..40]).unwrap();
    let err = ScanNetSens::open(&path).unwrap_err();
    assert!(
        matches!(&err, DatasetError::SensTruncated { part, .. } if part == "header"),
        "{err}"
    );
}

#[test]
fn corrupt_depth_blob_names_file_and_frame() {
    let Some(src) = seven_scenes_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("bad.sens");
    let starts = write_sens(&src, &path, 4);
    let mut bytes = std::fs::read(&path).unwrap();
    // Frame 0's depth blob follows its colour blob; overwrite the zlib header.
    let colour_len = u64::from_le_bytes(bytes[starts[0] + 80..starts[0] + 88].try_into().unwrap());
    let depth_at = starts[0] + 96 + colour_len as usize;
    bytes[depth_at] = 0xFF;
    bytes[depth_at + 1] = 0xFF;
    std::fs::write(&path, &bytes).unwrap();
    let mut sequence = ScanNetSens::open(&path).unwrap();
    let mut buffers = FrameBuffers::new();
    let err = sequence.read_frame(0, &mut buffers).unwrap_err();
    assert!(
        matches!(&err, DatasetError::SensDepth { path: p, frame: 0, .. } if *p == path),
        "{err}"
    );
    sequence.read_frame(1, &mut buffers).unwrap();
}
