//! 7-Scenes layout: `frame-NNNNNN.color.jpg`, `.depth.png` (millimetres, 0 and 65535
//! invalid), `.pose.txt` (4x4 camera-to-world) and `camera-intrinsics.txt` (3x3).
//!
//! The images are 640x480 (Kinect v1; the intrinsics file gives no size). The original
//! Microsoft release has no `camera-intrinsics.txt` (tsdf-fusion-python added it); without it
//! the published calibration fx = fy = 585, cx = 320, cy = 240 is used. 7-Scenes ships colour
//! and depth uncalibrated against each other, so colour is used as if registered (a copy), as
//! the dataset's own tools do.
//!
//! A folder with no `.pose.txt` file at all has no poses; once one is there, every frame needs
//! its own (a missing one is `MissingPose`).

use super::buffers::{FrameBuffers, LabelSlot};
use super::error::DatasetError;
use super::pose::parse_numbers;
use super::register::ColourCalibration;
use super::{check_index, file_numbers, intrinsics_from_matrix, numbered_files};
use super::{validate_intrinsics, FilePath, Format, Sequence};
use std::path::{Path, PathBuf};
use svseg_core::{Intrinsics, Pose};

/// Image size of every 7-Scenes sequence.
const SIZE_PX: (u32, u32) = (640, 480);
/// The calibration published with 7-Scenes, row-major 3x3.
const PUBLISHED_INTRINSICS: [f64; 9] = [585.0, 0.0, 320.0, 0.0, 585.0, 240.0, 0.0, 0.0, 1.0];

/// A 7-Scenes sequence folder.
#[derive(Debug, Clone)]
pub struct SevenScenes {
    root: PathBuf,
    frame_numbers: Vec<u64>,
    intrinsics: Intrinsics,
    /// Some `frame-*.pose.txt` exists.
    has_poses: bool,
    path: FilePath,
}

impl SevenScenes {
    /// Opens the folder: reads the intrinsics (or takes the published ones), lists the depth
    /// frames and whether there are pose files.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let path = root.join("camera-intrinsics.txt");
        let mut k = PUBLISHED_INTRINSICS;
        if path.exists() {
            let text = std::fs::read_to_string(&path).map_err(|e| DatasetError::io(&path, e))?;
            parse_numbers(&path, &text, 1, &mut k)?;
        }
        let intrinsics = intrinsics_from_matrix(&k, 3, SIZE_PX.0, SIZE_PX.1);
        validate_intrinsics(&path, &intrinsics)?;
        Ok(Self {
            root: root.to_path_buf(),
            frame_numbers: numbered_files(root, "frame-", ".depth.png")?,
            intrinsics,
            has_poses: !file_numbers(root, "frame-", ".pose.txt")?.is_empty(),
            path: FilePath::default(),
        })
    }

    /// `frame-NNNNNN.<suffix>` of frame `number`, in the kept path buffer.
    fn file(&mut self, number: u64, suffix: &str) -> &Path {
        self.path
            .join(&self.root, format_args!("frame-{number:06}.{suffix}"))
    }
}

impl Sequence for SevenScenes {
    fn format(&self) -> Format {
        Format::SevenScenes
    }

    fn len(&self) -> usize {
        self.frame_numbers.len()
    }

    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn depth_unit_m(&self) -> f32 {
        0.001
    }

    fn has_poses(&self) -> bool {
        self.has_poses
    }

    fn read_frame(&mut self, index: usize, out: &mut FrameBuffers) -> Result<(), DatasetError> {
        check_index(&self.root, index, self.len())?;
        let number = self.frame_numbers[index];
        let calibration = ColourCalibration {
            intrinsics: self.intrinsics,
            T_C_D: Pose::identity(),
        };
        let (k, unit) = (self.intrinsics, self.depth_unit_m());
        if self.has_poses {
            out.load_pose_file(self.file(number, "pose.txt"))?;
        } else {
            out.T_W_C = Pose::identity();
        }
        out.load_depth_png(self.file(number, "depth.png"), &k)?;
        out.load_colour(self.file(number, "color.jpg"), &k, unit, &calibration)?;
        for slot in [LabelSlot::Gt, LabelSlot::TwoD, LabelSlot::Confidence] {
            out.clear_labels(slot);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::open;
    use crate::dataset::test_support::{
        assert_pose_matches_file, copy_seven_scenes, copy_seven_scenes_without_poses, decode_png16,
        seven_scenes_dir, write_truncated,
    };

    #[test]
    fn has_poses_is_whether_any_pose_file_exists() {
        let tmp = tempfile::tempdir().unwrap();
        for i in 0..3 {
            std::fs::write(tmp.path().join(format!("frame-{i:06}.depth.png")), "").unwrap();
        }
        std::fs::write(tmp.path().join("frame-000000.pose.txt.bak"), "").unwrap();
        assert!(!SevenScenes::open(tmp.path()).unwrap().has_poses());
        std::fs::write(tmp.path().join("frame-000002.pose.txt"), "").unwrap();
        assert!(SevenScenes::open(tmp.path()).unwrap().has_poses());
    }

    #[test]
    fn frames_without_pose_files_read_with_the_identity_pose() {
        let Some(dir) = seven_scenes_dir() else {
            return;
        };
        let tmp = tempfile::tempdir().unwrap();
        copy_seven_scenes_without_poses(&dir, tmp.path(), 10);
        let mut sequence = open(tmp.path(), None).unwrap();
        assert_eq!(
            (sequence.format(), sequence.len()),
            (Format::SevenScenes, 10)
        );
        assert!(!sequence.has_poses());
        let mut buffers = FrameBuffers::new();
        for i in 0..10 {
            buffers.T_W_C = Pose::translation(1.0, 2.0, 3.0);
            sequence.read_frame(i, &mut buffers).unwrap();
            assert_eq!(buffers.T_W_C, Pose::identity(), "frame {i}");
            let (_, raw) = decode_png16(&dir.join(format!("frame-{i:06}.depth.png")));
            let valid = |d: &u16| *d != 0 && *d != u16::MAX;
            let expected = raw.iter().filter(|d| valid(d)).count();
            assert_eq!(buffers.depth.iter().filter(|d| **d != 0).count(), expected);
        }
    }

    #[test]
    fn a_partly_posed_folder_reports_the_missing_pose_of_its_frame() {
        let Some(dir) = seven_scenes_dir() else {
            return;
        };
        let tmp = tempfile::tempdir().unwrap();
        copy_seven_scenes(&dir, tmp.path(), 3);
        let missing = tmp.path().join("frame-000001.pose.txt");
        std::fs::remove_file(&missing).unwrap();
        let mut sequence = open(tmp.path(), None).unwrap();
        assert!(sequence.has_poses());
        let mut buffers = FrameBuffers::new();
        sequence.read_frame(0, &mut buffers).unwrap();
        let err = sequence.read_frame(1, &mut buffers).unwrap_err();
        assert!(
            matches!(&err, DatasetError::MissingPose { path } if *path == missing),
            "{err}"
        );
        sequence.read_frame(2, &mut buffers).unwrap();
        assert_pose_matches_file(
            &buffers.T_W_C,
            &dir.join("frame-000002.pose.txt"),
            1e-6,
            1e-4,
        );
    }

    #[test]
    fn reads_all_100_real_frames() {
        let Some(dir) = seven_scenes_dir() else {
            return;
        };
        let mut sequence = open(&dir, None).unwrap();
        assert_eq!(sequence.format(), Format::SevenScenes);
        assert_eq!(sequence.len(), 100);
        assert!(sequence.has_poses());
        let k = sequence.intrinsics();
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (585.0, 585.0, 320.0, 240.0));
        let mut buffers = FrameBuffers::new();
        let mut valid = 0usize;
        for i in 0..sequence.len() {
            sequence.read_frame(i, &mut buffers).unwrap();
            assert_eq!(buffers.depth.len(), 640 * 480);
            assert_eq!(buffers.colour.len(), 640 * 480);
            assert!(buffers.depth.iter().all(|&d| d != u16::MAX));
            valid += buffers.depth.iter().filter(|&&d| d > 0).count();
            buffers
                .frame(k, sequence.depth_unit_m())
                .validate()
                .unwrap();
        }
        assert!(
            valid > 100 * 640 * 480 / 2,
            "most pixels have depth: {valid}"
        );
        sequence.read_frame(0, &mut buffers).unwrap();
        let (_, raw) = decode_png16(&dir.join("frame-000000.depth.png"));
        assert_eq!(buffers.depth, raw, "no 65535 in frame 0, so an exact copy");
        // Values from an independent pure-Python PNG decoder.
        assert_eq!(buffers.depth[240 * 640 + 320], 1382);
        assert_eq!(buffers.depth[100 * 640 + 100], 2215);
        // 7-Scenes rotations are rounded (orthonormal only to 1.1e-4 in frame 0): the
        // translation matches the file exactly, the re-orthonormalised rotation to 1e-4.
        assert_pose_matches_file(
            &buffers.T_W_C,
            &dir.join("frame-000000.pose.txt"),
            1e-6,
            1e-4,
        );
        let past = sequence.read_frame(100, &mut buffers);
        assert!(matches!(
            past,
            Err(DatasetError::FrameIndex {
                index: 100,
                len: 100,
                ..
            })
        ));
    }

    #[test]
    fn missing_intrinsics_file_uses_the_published_calibration() {
        let Some(dir) = seven_scenes_dir() else {
            return;
        };
        let tmp = tempfile::tempdir().unwrap();
        copy_seven_scenes(&dir, tmp.path(), 1);
        std::fs::write(
            tmp.path().join("camera-intrinsics.txt"),
            "500 0 300\n0 501 200\n0 0 1\n",
        )
        .unwrap();
        let k = SevenScenes::open(tmp.path()).unwrap().intrinsics();
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (500.0, 501.0, 300.0, 200.0));
        std::fs::remove_file(tmp.path().join("camera-intrinsics.txt")).unwrap();
        let mut sequence = open(tmp.path(), None).unwrap();
        let k = sequence.intrinsics();
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (585.0, 585.0, 320.0, 240.0));
        sequence.read_frame(0, &mut FrameBuffers::new()).unwrap();
    }

    #[test]
    fn bad_files_give_typed_errors_naming_them() {
        let Some(dir) = seven_scenes_dir() else {
            return;
        };
        let tmp = tempfile::tempdir().unwrap();
        copy_seven_scenes(&dir, tmp.path(), 7);
        let file = |i: u32, suffix: &str| tmp.path().join(format!("frame-{i:06}.{suffix}"));
        write_truncated(&file(0, "depth.png"), 5000);
        write_truncated(&file(1, "color.jpg"), 3000);
        std::fs::remove_file(file(2, "pose.txt")).unwrap();
        std::fs::write(
            file(3, "pose.txt"),
            "nan 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
        )
        .unwrap();
        std::fs::write(
            file(4, "pose.txt"),
            "1 0 0 0\n0 1.1 0 0\n0 0 1 0\n0 0 0 1\n",
        )
        .unwrap();
        crate::dataset::test_support::write_png16(&file(5, "depth.png"), 320, 240, &[1; 320 * 240]);
        let mut jpeg = std::fs::read(file(6, "color.jpg")).unwrap();
        jpeg[2..600].fill(0);
        std::fs::write(file(6, "color.jpg"), jpeg).unwrap();

        let mut sequence = SevenScenes::open(tmp.path()).unwrap();
        let mut buffers = FrameBuffers::new();
        let mut err = |i| sequence.read_frame(i, &mut buffers).unwrap_err();
        let e0 = err(0);
        assert!(
            matches!(&e0, DatasetError::Png { path, .. } if *path == file(0, "depth.png")),
            "{e0}"
        );
        let e1 = err(1);
        assert!(
            matches!(&e1, DatasetError::Jpeg { path, .. } if *path == file(1, "color.jpg")),
            "{e1}"
        );
        let e2 = err(2);
        assert!(
            matches!(&e2, DatasetError::MissingPose { path } if *path == file(2, "pose.txt")),
            "{e2}"
        );
        let e3 = err(3);
        assert!(
            matches!(&e3, DatasetError::NonFinitePose { path } if *path == file(3, "pose.txt")),
            "{e3}"
        );
        let e4 = err(4);
        assert!(
            matches!(&e4, DatasetError::NonRigidPose { path, .. } if *path == file(4, "pose.txt")),
            "{e4}"
        );
        let e5 = err(5);
        assert!(
            matches!(&e5, DatasetError::ImageSize { path, expected: (640, 480), actual: (320, 240) } if *path == file(5, "depth.png")),
            "{e5}"
        );
        let e6 = err(6);
        assert!(
            matches!(&e6, DatasetError::Jpeg { path, .. } if *path == file(6, "color.jpg")),
            "{e6}"
        );
        for e in [e0, e1, e2, e3, e4, e5, e6] {
            assert!(
                e.to_string().contains(&*tmp.path().to_string_lossy()),
                "{e}"
            );
        }
    }
}
