//! TUM tests on a folder written here from 7-Scenes frames: depth rescaled to TUM's 1/5000 m,
//! colour re-encoded as PNG, poses as quaternions, timestamps jittered for association.

use super::*;
use crate::dataset::open;
use crate::dataset::test_support::{
    assert_pose_matches, decode_jpeg, decode_png16, read_matrix, seven_scenes_dir, write_png16,
    write_png_rgb,
};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};

const FRAMES: usize = 4;

fn depth_timestamp(i: usize) -> f64 {
    1305031102.0 + i as f64 / 30.0
}

/// Writes a TUM folder; frame 2 gets no ground truth within 0.02 s and is dropped.
fn write_tum(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst.join("rgb")).unwrap();
    std::fs::create_dir_all(dst.join("depth")).unwrap();
    let mut rgb_list = String::from("# color images\n# file: 'x.bag'\n# timestamp filename\n");
    let mut depth_list = String::from("# depth maps\n");
    let mut truth = String::from("# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n");
    for i in 0..FRAMES {
        let file = |suffix: &str| src.join(format!("frame-{i:06}.{suffix}"));
        let t = depth_timestamp(i);
        let (_, mm) = decode_png16(&file("depth.png"));
        let tum: Vec<u16> = mm
            .iter()
            .map(|&d| if d == u16::MAX { 0 } else { d * 5 })
            .collect();
        write_png16(&dst.join(format!("depth/{t:.6}.png")), 640, 480, &tum);
        depth_list += &format!("{t:.6} depth/{t:.6}.png\n");
        let tc = t + 0.011;
        let (_, colour) = decode_jpeg(&std::fs::read(file("color.jpg")).unwrap());
        write_png_rgb(&dst.join(format!("rgb/{tc:.6}.png")), 640, 480, &colour);
        rgb_list += &format!("{tc:.6} rgb/{tc:.6}.png\n");
        let m = read_matrix(&file("pose.txt"));
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
        let tg = if i == 2 { t + 0.025 } else { t - 0.004 };
        let (x, y, z) = (m[(0, 3)], m[(1, 3)], m[(2, 3)]);
        truth += &format!(
            "{tg:.4} {x:.7} {y:.7} {z:.7} {:.9} {:.9} {:.9} {:.9}\n",
            q.i, q.j, q.k, q.w
        );
    }
    std::fs::write(dst.join("rgb.txt"), rgb_list).unwrap();
    std::fs::write(dst.join("depth.txt"), depth_list).unwrap();
    std::fs::write(dst.join("groundtruth.txt"), truth).unwrap();
}

#[test]
fn reads_written_freiburg1_folder() {
    let Some(src) = seven_scenes_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("rgbd_dataset_freiburg1_desk");
    write_tum(&src, &root);
    let mut sequence = open(&root, None).unwrap();
    assert_eq!(sequence.format(), Format::Tum);
    assert_eq!(
        sequence.len(),
        FRAMES - 1,
        "frame 2 has no ground truth within 0.02 s"
    );
    let k = sequence.intrinsics();
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (517.3, 516.5, 318.6, 255.3));
    assert_eq!(sequence.depth_unit_m(), 0.0002);
    let mut buffers = FrameBuffers::new();
    for (index, source) in [(0, 0), (1, 1), (2, 3)] {
        sequence.read_frame(index, &mut buffers).unwrap();
        let file = |suffix: &str| src.join(format!("frame-{source:06}.{suffix}"));
        let (_, mm) = decode_png16(&file("depth.png"));
        let centre = 240 * 640 + 320;
        assert_eq!(u32::from(buffers.depth[centre]), u32::from(mm[centre]) * 5);
        if source == 0 {
            assert_eq!(buffers.depth[centre], 1382 * 5);
        }
        let metres = f32::from(buffers.depth[centre]) * sequence.depth_unit_m();
        assert!((metres - f32::from(mm[centre]) * 0.001).abs() < 1e-6);
        let (_, colour) = decode_jpeg(&std::fs::read(file("color.jpg")).unwrap());
        assert_eq!(buffers.colour, colour);
        // Written with 7 decimals (translation) and 9 (quaternion) from the rounded file.
        assert_pose_matches(&buffers.T_W_C, &read_matrix(&file("pose.txt")), 1e-6, 1e-4);
    }
}

#[test]
fn unknown_camera_uses_ros_defaults_and_bad_lines_name_the_file() {
    let Some(src) = seven_scenes_dir() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("my_recording");
    write_tum(&src, &root);
    let sequence = Tum::open(&root).unwrap();
    let k = sequence.intrinsics();
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (525.0, 525.0, 319.5, 239.5));

    let gt = root.join("groundtruth.txt");
    let mut text = std::fs::read_to_string(&gt).unwrap();
    text += "1305031200.0 1 2 3 0 0 0\n";
    std::fs::write(&gt, text).unwrap();
    let err = Tum::open(&root).unwrap_err();
    assert!(
        matches!(&err, DatasetError::Parse { path, line: 7, .. } if *path == gt),
        "{err}"
    );
}

#[test]
fn nearest_respects_the_time_window() {
    let entries: Vec<Entry> = [1.0, 1.05, 1.1].iter().map(|&t| (t, vec![], 0)).collect();
    assert_eq!(nearest(&entries, 1.04).map(|e| e.0), Some(1.05));
    assert_eq!(nearest(&entries, 1.015).map(|e| e.0), Some(1.0));
    assert_eq!(nearest(&entries, 1.025), None);
    assert_eq!(nearest(&entries, 0.5), None);
    assert_eq!(nearest(&entries, 1.11).map(|e| e.0), Some(1.1));
}

#[test]
fn a_folder_without_ground_truth_has_no_poses_and_keeps_every_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    std::fs::create_dir(root.join("rgb")).unwrap();
    std::fs::create_dir(root.join("depth")).unwrap();
    let (mut depth_list, mut rgb_list) = (String::new(), String::new());
    for i in 0..2 {
        let t = depth_timestamp(i);
        let depth = format!("depth/{t:.6}.png");
        write_png16(&root.join(&depth), 640, 480, &vec![5000; 640 * 480]);
        depth_list += &format!("{t:.6} {depth}\n");
        let rgb = format!("rgb/{t:.6}.png");
        write_png_rgb(&root.join(&rgb), 640, 480, &vec![[9, 8, 7]; 640 * 480]);
        rgb_list += &format!("{:.6} {rgb}\n", t + 0.01);
    }
    std::fs::write(root.join("depth.txt"), depth_list).unwrap();
    std::fs::write(root.join("rgb.txt"), rgb_list).unwrap();
    let mut sequence = open(root, None).unwrap();
    assert_eq!((sequence.format(), sequence.len()), (Format::Tum, 2));
    assert!(!sequence.has_poses());
    let mut buffers = FrameBuffers::new();
    for i in 0..2 {
        buffers.T_W_C = Pose::translation(1.0, 2.0, 3.0);
        sequence.read_frame(i, &mut buffers).unwrap();
        assert_eq!(buffers.T_W_C, Pose::identity());
        assert_eq!(buffers.colour[0], [9, 8, 7]);
    }

    // Ground truth near frame 0 only: frame 1 is dropped, as in any posed folder.
    let truth = format!("{:.4} 1 2 3 0 0 0 1\n", depth_timestamp(0));
    std::fs::write(root.join("groundtruth.txt"), truth).unwrap();
    let mut sequence = open(root, None).unwrap();
    assert!(sequence.has_poses());
    assert_eq!(sequence.len(), 1);
    sequence.read_frame(0, &mut buffers).unwrap();
    assert_eq!(buffers.T_W_C, Pose::translation(1.0, 2.0, 3.0));
}
