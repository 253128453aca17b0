//! ScanNet export tests on a folder written from 7-Scenes frames: colour upsampled to 1280x960
//! so registration runs, synthetic label images, a lost-tracking pose and a label-filt mapping.

use super::*;
use crate::dataset::open;
use crate::dataset::test_support::{
    assert_pose_matches, decode_jpeg, decode_png16, read_matrix, seven_scenes_dir, write_png16,
    write_png8,
};
use nalgebra::Matrix4;

const FRAMES: usize = 4;
/// Pose of frame 0: 30 degrees about z, translation (1, 2, 3), written with 17 digits.
fn pose0() -> Matrix4<f64> {
    let (s, c) = std::f64::consts::FRAC_PI_6.sin_cos();
    Matrix4::from_row_slice(&[
        c, -s, 0.0, 1.0, s, c, 0.0, 2.0, 0.0, 0.0, 1.0, 3.0, 0.0, 0.0, 0.0, 1.0,
    ])
}

fn write_matrix(path: &Path, m: &Matrix4<f64>) {
    let rows: Vec<String> = (0..4)
        .map(|r| {
            (0..4)
                .map(|c| format!("{:.17e}", m[(r, c)]))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    std::fs::write(path, rows.join("\n") + "\n").unwrap();
}

fn label_pattern(i: usize, salt: usize) -> Vec<u8> {
    (0..640 * 480)
        .map(|p| ((p % 640 + p / 640 + i + salt) % 41) as u8)
        .collect()
}

/// Writes the export; returns the 1280x960 colour JPEG bytes of each frame.
fn write_export(src: &Path, dst: &Path) -> Vec<Vec<u8>> {
    for sub in [
        "color",
        "depth",
        "pose",
        "intrinsic",
        "label-nyu40",
        "labels2d",
        "label-filt",
    ] {
        std::fs::create_dir(dst.join(sub)).unwrap();
    }
    let k_d = "585 0 320 0\n0 585 240 0\n0 0 1 0\n0 0 0 1\n";
    // Twice the depth focal length; cx = 2 * 320 + 0.75 keeps pixel centres off rounding ties.
    let k_c = "1170 0 640.75 0\n0 1170 480.75 0\n0 0 1 0\n0 0 0 1\n";
    std::fs::write(dst.join("intrinsic/intrinsic_depth.txt"), k_d).unwrap();
    std::fs::write(dst.join("intrinsic/intrinsic_color.txt"), k_c).unwrap();
    write_matrix(
        &dst.join("intrinsic/extrinsic_color.txt"),
        &Matrix4::identity(),
    );
    let mut jpegs = Vec::new();
    for i in 0..FRAMES {
        let seven = |suffix: &str| src.join(format!("frame-{i:06}.{suffix}"));
        std::fs::copy(seven("depth.png"), dst.join(format!("depth/{i}.png"))).unwrap();
        let (_, small) = decode_jpeg(&std::fs::read(seven("color.jpg")).unwrap());
        let big: Vec<u8> = (0..1280 * 960)
            .flat_map(|p| small[(p / 1280 / 2) * 640 + (p % 1280) / 2])
            .collect();
        let mut bytes = Vec::new();
        let encoder = jpeg_encoder::Encoder::new(&mut bytes, 95);
        encoder
            .encode(&big, 1280, 960, jpeg_encoder::ColorType::Rgb)
            .unwrap();
        std::fs::write(dst.join(format!("color/{i}.jpg")), &bytes).unwrap();
        jpegs.push(bytes);
        let pose = if i == 0 {
            pose0()
        } else {
            read_matrix(&seven("pose.txt"))
        };
        write_matrix(&dst.join(format!("pose/{i}.txt")), &pose);
        write_png8(
            &dst.join(format!("label-nyu40/{i}.png")),
            640,
            480,
            &label_pattern(i, 0),
        );
        write_png8(
            &dst.join(format!("labels2d/{i}.png")),
            640,
            480,
            &label_pattern(i, 1),
        );
        write_png8(
            &dst.join(format!("labels2d/{i}-conf.png")),
            640,
            480,
            &label_pattern(i, 2),
        );
        // ScanNet ids 1 wall, 2 chair, 22 books in stripes.
        let ids: Vec<u16> = (0..640 * 480).map(|p| [1, 2, 22][(p % 640) % 3]).collect();
        write_png16(&dst.join(format!("label-filt/{i}.png")), 640, 480, &ids);
    }
    // Lost tracking, as ScanNet writes it.
    std::fs::write(dst.join("pose/2.txt"), "-inf -inf -inf -inf\n".repeat(4)).unwrap();
    jpegs
}

#[test]
fn reads_written_export_with_registration_and_labels() {
    let Some(src) = seven_scenes_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let jpegs = write_export(&src, tmp.path());
    let mut sequence = open(tmp.path(), None).unwrap();
    assert_eq!(sequence.format(), Format::ScanNetExport);
    assert_eq!(sequence.len(), FRAMES);
    assert!(sequence.has_poses());
    let k = sequence.intrinsics();
    assert_eq!((k.fx, k.cx, k.width, k.height), (585.0, 320.0, 640, 480));
    let mut buffers = FrameBuffers::new();
    for i in [0, 1, 3] {
        sequence.read_frame(i, &mut buffers).unwrap();
        let (_, depth) = decode_png16(&src.join(format!("frame-{i:06}.depth.png")));
        assert_eq!(buffers.depth.len(), depth.len());
        assert!(buffers
            .depth
            .iter()
            .zip(&depth)
            .all(|(&a, &b)| a == if b == u16::MAX { 0 } else { b }));
        // Registration with identity extrinsics: depth pixel (u, v) -> colour (2u+1, 2v+1).
        let (_, big) = decode_jpeg(&jpegs[i]);
        assert_eq!(buffers.colour.len(), 640 * 480);
        for (p, c) in buffers.colour.iter().enumerate() {
            let (u, v) = (p % 640, p / 640);
            assert_eq!(
                *c,
                big[(2 * v + 1) * 1280 + 2 * u + 1],
                "frame {i} pixel {u},{v}"
            );
        }
        assert_eq!(buffers.labels_gt.as_deref(), Some(&label_pattern(i, 0)[..]));
        assert_eq!(buffers.labels2d.as_deref(), Some(&label_pattern(i, 1)[..]));
        assert_eq!(
            buffers.labels2d_confidence.as_deref(),
            Some(&label_pattern(i, 2)[..])
        );
        buffers
            .frame(k, sequence.depth_unit_m())
            .validate()
            .unwrap();
    }
    sequence.read_frame(0, &mut buffers).unwrap();
    assert_eq!(buffers.depth[240 * 640 + 320], 1382);
    assert_pose_matches(&buffers.T_W_C, &pose0(), 1e-6, 1e-6);
    let lost = sequence.read_frame(2, &mut buffers).unwrap_err();
    assert!(
        matches!(&lost, DatasetError::NonFinitePose { path } if *path == tmp.path().join("pose/2.txt")),
        "{lost}"
    );
    assert!(lost.is_lost_tracking());
    // Skipping it, the next frame reads as before.
    sequence.read_frame(3, &mut buffers).unwrap();
    assert_eq!(buffers.labels_gt.as_deref(), Some(&label_pattern(3, 0)[..]));
}

#[test]
fn label_filt_is_read_only_through_the_mapping() {
    let (Some(src), Some(data)) = (seven_scenes_dir(), crate::shared_data_dir()) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    write_export(&src, tmp.path());
    let tsv = data.join("scannet-meta/scannetv2-labels.combined.tsv");
    let mapping = LabelMapping::from_scannet_tsv(&tsv).unwrap();
    let mut sequence = ScanNetExport::open(tmp.path())
        .unwrap()
        .with_label_mapping(mapping);
    let mut buffers = FrameBuffers::new();
    sequence.read_frame(1, &mut buffers).unwrap();
    let expected: Vec<u8> = (0..640 * 480).map(|p| [1, 5, 23][(p % 640) % 3]).collect();
    assert_eq!(buffers.labels_gt, Some(expected));

    // An id the table does not list is an error naming the image.
    let unknown = tmp.path().join("label-filt/3.png");
    write_png16(&unknown, 640, 480, &vec![5000; 640 * 480]);
    let err = sequence.read_frame(3, &mut buffers).unwrap_err();
    assert!(
        matches!(&err, DatasetError::UnmappedLabel { path, id: 5000 } if *path == unknown),
        "{err}"
    );
}

#[test]
fn extrinsic_offset_moves_the_colour_lookup() {
    let Some(src) = seven_scenes_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    write_export(&src, tmp.path());
    // Depth camera 0.1 m along +x of the rig, colour at the rig origin.
    let mut e_depth = Matrix4::identity();
    e_depth[(0, 3)] = 0.1;
    write_matrix(&tmp.path().join("intrinsic/extrinsic_depth.txt"), &e_depth);
    let sequence = ScanNetExport::open(tmp.path()).unwrap();
    let t = sequence.colour_calibration().T_C_D.translation.vector;
    assert!(
        (t - nalgebra::Vector3::new(0.1, 0.0, 0.0)).norm() < 1e-7,
        "{t}"
    );
}

#[test]
fn frame_numbers_with_gaps_are_followed() {
    let Some(src) = seven_scenes_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    write_export(&src, tmp.path());
    for file in [
        "depth/1.png",
        "color/1.jpg",
        "pose/1.txt",
        "label-nyu40/1.png",
    ] {
        std::fs::remove_file(tmp.path().join(file)).unwrap();
    }
    let mut sequence = ScanNetExport::open(tmp.path()).unwrap();
    assert_eq!(sequence.len(), 3);
    let mut buffers = FrameBuffers::new();
    let lost = sequence.read_frame(1, &mut buffers).unwrap_err();
    assert!(matches!(&lost, DatasetError::NonFinitePose { path } if path.ends_with("pose/2.txt")));
    sequence.read_frame(2, &mut buffers).unwrap();
    assert_eq!(buffers.labels_gt.as_deref(), Some(&label_pattern(3, 0)[..]));
}

#[test]
fn sixteen_bit_label_images_read_like_eight_bit_ones() {
    let (Some(src), Some(data)) = (seven_scenes_dir(), crate::shared_data_dir()) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    write_export(&src, tmp.path());
    let wide = |v: &[u8]| -> Vec<u16> { v.iter().map(|&x| u16::from(x)).collect() };
    let file = |name: &str| tmp.path().join(name);
    write_png16(
        &file("label-nyu40/1.png"),
        640,
        480,
        &wide(&label_pattern(1, 0)),
    );
    write_png16(
        &file("labels2d/1.png"),
        640,
        480,
        &wide(&label_pattern(1, 1)),
    );
    // Confidence c (0..=40) written as c * 257: scaled back to exactly c.
    let conf16: Vec<u16> = label_pattern(1, 2)
        .iter()
        .map(|&c| u16::from(c) * 257)
        .collect();
    write_png16(&file("labels2d/1-conf.png"), 640, 480, &conf16);
    let mut sequence = ScanNetExport::open(tmp.path()).unwrap();
    let mut buffers = FrameBuffers::new();
    sequence.read_frame(1, &mut buffers).unwrap();
    assert_eq!(buffers.labels_gt.as_deref(), Some(&label_pattern(1, 0)[..]));
    assert_eq!(buffers.labels2d.as_deref(), Some(&label_pattern(1, 1)[..]));
    assert_eq!(
        buffers.labels2d_confidence.as_deref(),
        Some(&label_pattern(1, 2)[..])
    );

    // A 16-bit class id above 255 in labels2d/ is an error naming the image.
    let mut big = wide(&label_pattern(3, 1));
    big[1000] = 300;
    write_png16(&file("labels2d/3.png"), 640, 480, &big);
    let err = sequence.read_frame(3, &mut buffers).unwrap_err();
    assert!(
        matches!(&err, DatasetError::LabelOutOfRange { path, id: 300 } if *path == file("labels2d/3.png")),
        "{err}"
    );

    // An 8-bit label-filt image goes through the mapping like a 16-bit one.
    let ids: Vec<u8> = (0..640 * 480).map(|p| [1, 2, 22][(p % 640) % 3]).collect();
    write_png8(&file("label-filt/0.png"), 640, 480, &ids);
    let tsv = data.join("scannet-meta/scannetv2-labels.combined.tsv");
    let mapping = LabelMapping::from_scannet_tsv(&tsv).unwrap();
    let mut sequence = sequence.with_label_mapping(mapping);
    sequence.read_frame(0, &mut buffers).unwrap();
    let expected: Vec<u8> = (0..640 * 480).map(|p| [1, 5, 23][(p % 640) % 3]).collect();
    assert_eq!(buffers.labels_gt, Some(expected));
}

/// A two-frame 64x48 export with no `pose/` folder: depth 1 m everywhere, grey colour.
fn write_posefree_export(dst: &Path) {
    for sub in ["color", "depth", "intrinsic"] {
        std::fs::create_dir(dst.join(sub)).unwrap();
    }
    let k = "58.5 0 32 0\n0 58.5 24 0\n0 0 1 0\n0 0 0 1\n";
    std::fs::write(dst.join("intrinsic/intrinsic_depth.txt"), k).unwrap();
    std::fs::write(dst.join("intrinsic/intrinsic_color.txt"), k).unwrap();
    let mut jpeg = Vec::new();
    jpeg_encoder::Encoder::new(&mut jpeg, 95)
        .encode(&[128; 64 * 48 * 3], 64, 48, jpeg_encoder::ColorType::Rgb)
        .unwrap();
    for i in 0..2 {
        write_png16(
            &dst.join(format!("depth/{i}.png")),
            64,
            48,
            &[1000; 64 * 48],
        );
        std::fs::write(dst.join(format!("color/{i}.jpg")), &jpeg).unwrap();
    }
}

#[test]
fn an_export_without_a_pose_folder_is_detected_and_reads_identity_poses() {
    let tmp = tempfile::tempdir().unwrap();
    write_posefree_export(tmp.path());
    let mut sequence = open(tmp.path(), None).unwrap();
    assert_eq!(
        (sequence.format(), sequence.len()),
        (Format::ScanNetExport, 2)
    );
    assert!(!sequence.has_poses());
    let mut buffers = FrameBuffers::new();
    for i in 0..2 {
        buffers.T_W_C = Pose::translation(1.0, 2.0, 3.0);
        sequence.read_frame(i, &mut buffers).unwrap();
        assert_eq!(buffers.T_W_C, Pose::identity());
        assert_eq!(buffers.depth, [1000; 64 * 48]);
    }

    // With a `pose/` folder every frame needs its file.
    std::fs::create_dir(tmp.path().join("pose")).unwrap();
    write_matrix(&tmp.path().join("pose/0.txt"), &pose0());
    let mut sequence = open(tmp.path(), None).unwrap();
    assert!(sequence.has_poses());
    sequence.read_frame(0, &mut buffers).unwrap();
    assert_pose_matches(&buffers.T_W_C, &pose0(), 1e-6, 1e-6);
    let err = sequence.read_frame(1, &mut buffers).unwrap_err();
    assert!(
        matches!(&err, DatasetError::MissingPose { path } if *path == tmp.path().join("pose/1.txt")),
        "{err}"
    );
}
