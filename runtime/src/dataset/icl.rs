//! ICL-NUIM in the Open3D layout: `color/` and `depth/` (frames in sorted file-name order,
//! depth in millimetres), `trajectory.log` (per frame an `i i+1 n` line, then the 4x4
//! camera-to-world matrix) and `camera_primesense.json` (column-major `intrinsic_matrix`,
//! `width`, `height`). The renderer's colour and depth share one camera: colour is copied.
//! Without `trajectory.log` the folder has no poses; a trajectory shorter than the frames
//! is `MissingPose` for the frames past its end.

use super::buffers::{FrameBuffers, LabelSlot};
use super::error::DatasetError;
use super::pose::{parse_matrix4, pose_from_matrix};
use super::register::ColourCalibration;
use super::{check_index, validate_intrinsics, Format, Sequence};
use nalgebra::Matrix4;
use std::path::{Path, PathBuf};
use svseg_core::{Intrinsics, Pose};

/// An ICL-NUIM / Open3D RGB-D folder.
#[derive(Debug, Clone)]
pub struct IclNuim {
    root: PathBuf,
    colour_files: Vec<PathBuf>,
    depth_files: Vec<PathBuf>,
    /// One camera-to-world matrix per frame, validated when the frame is read; `None` without
    /// `trajectory.log`.
    trajectory: Option<Vec<Matrix4<f64>>>,
    /// `trajectory.log`, which pose errors name.
    trajectory_path: PathBuf,
    intrinsics: Intrinsics,
}

#[derive(serde::Deserialize)]
struct CameraJson {
    width: u32,
    height: u32,
    intrinsic_matrix: [f64; 9],
}

impl IclNuim {
    /// Opens the folder: camera json, trajectory (when there is one) and the two image lists.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let intrinsics = read_camera_json(&root.join("camera_primesense.json"))?;
        let colour_files = sorted_files(&root.join("color"))?;
        let depth_files = sorted_files(&root.join("depth"))?;
        if colour_files.len() != depth_files.len() {
            let msg = format!(
                "{} colour images but {} depth images",
                colour_files.len(),
                depth_files.len()
            );
            return Err(DatasetError::parse(root, 0, msg));
        }
        if depth_files.is_empty() {
            return Err(DatasetError::Empty {
                path: root.join("depth"),
            });
        }
        let trajectory_path = root.join("trajectory.log");
        let trajectory = match trajectory_path.exists() {
            true => Some(read_trajectory(&trajectory_path)?),
            false => None,
        };
        Ok(Self {
            root: root.to_path_buf(),
            colour_files,
            depth_files,
            trajectory,
            trajectory_path,
            intrinsics,
        })
    }
}

fn read_camera_json(path: &Path) -> Result<Intrinsics, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    let camera: CameraJson = serde_json::from_str(&text)
        .map_err(|e| DatasetError::parse(path, e.line(), e.to_string()))?;
    // Column-major 3x3: [fx 0 0, 0 fy 0, cx cy 1].
    let k = camera.intrinsic_matrix;
    let intrinsics = Intrinsics {
        fx: k[0] as f32,
        fy: k[4] as f32,
        cx: k[6] as f32,
        cy: k[7] as f32,
        width: camera.width,
        height: camera.height,
    };
    validate_intrinsics(path, &intrinsics)?;
    Ok(intrinsics)
}

/// Reads every `i i+1 n` + 4x4 block of an Open3D `.log` trajectory.
fn read_trajectory(path: &Path) -> Result<Vec<Matrix4<f64>>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .collect();
    lines
        .chunks(5)
        .map(|block| {
            let (header_index, _) = block[0];
            if block.len() != 5 {
                return Err(DatasetError::parse(
                    path,
                    header_index + 1,
                    "incomplete pose block",
                ));
            }
            let body: String = block[1..].iter().map(|(_, l)| format!("{l}\n")).collect();
            parse_matrix4(path, &body, 1).map_err(|_| {
                DatasetError::parse(path, header_index + 2, "expected a 4x4 matrix of numbers")
            })
        })
        .collect()
}

fn sorted_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
        let path = entry.map_err(|e| DatasetError::io(dir, e))?.path();
        if path.is_file() {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

impl Sequence for IclNuim {
    fn format(&self) -> Format {
        Format::IclNuim
    }

    fn len(&self) -> usize {
        self.depth_files.len()
    }

    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn depth_unit_m(&self) -> f32 {
        0.001
    }

    fn has_poses(&self) -> bool {
        self.trajectory.is_some()
    }

    fn read_frame(&mut self, index: usize, out: &mut FrameBuffers) -> Result<(), DatasetError> {
        check_index(&self.root, index, self.len())?;
        out.T_W_C = match &self.trajectory {
            Some(trajectory) => {
                let m = trajectory
                    .get(index)
                    .ok_or_else(|| DatasetError::MissingPose {
                        path: self.trajectory_path.clone(),
                    })?;
                pose_from_matrix(&self.trajectory_path, m)?
            }
            None => Pose::identity(),
        };
        out.load_depth_png(&self.depth_files[index], &self.intrinsics)?;
        let calibration = ColourCalibration {
            intrinsics: self.intrinsics,
            T_C_D: Pose::identity(),
        };
        let unit = self.depth_unit_m();
        out.load_colour(
            &self.colour_files[index],
            &self.intrinsics,
            unit,
            &calibration,
        )?;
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
        assert_pose_matches, decode_png16, shared_dir, write_png16, write_png_rgb,
    };

    #[test]
    fn a_folder_without_trajectory_is_detected_and_reads_identity_poses() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path();
        for sub in ["color", "depth"] {
            std::fs::create_dir(root.join(sub)).unwrap();
        }
        for i in 0..2 {
            write_png16(
                &root.join(format!("depth/{i:05}.png")),
                64,
                48,
                &[1500; 64 * 48],
            );
            let colour = [[1, 2, 3]; 64 * 48];
            write_png_rgb(&root.join(format!("color/{i:05}.png")), 64, 48, &colour);
        }
        let camera = r#"{"width": 64, "height": 48,
            "intrinsic_matrix": [52.5, 0, 0, 0, 52.5, 0, 31.5, 23.5, 1]}"#;
        std::fs::write(root.join("camera_primesense.json"), camera).unwrap();
        let mut sequence = open(root, None).unwrap();
        assert_eq!((sequence.format(), sequence.len()), (Format::IclNuim, 2));
        assert!(!sequence.has_poses());
        let mut buffers = FrameBuffers::new();
        for i in 0..2 {
            buffers.T_W_C = Pose::translation(1.0, 2.0, 3.0);
            sequence.read_frame(i, &mut buffers).unwrap();
            assert_eq!(buffers.T_W_C, Pose::identity());
            assert_eq!(buffers.depth, [1500; 64 * 48]);
        }
        let identity = "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
        std::fs::write(root.join("trajectory.log"), format!("0 0 1\n{identity}")).unwrap();
        assert!(IclNuim::open(root).unwrap().has_poses());
    }

    #[test]
    fn reads_the_five_real_frames() {
        let Some(dir) = shared_dir("icl-livingroom") else {
            return;
        };
        let mut sequence = open(&dir, None).unwrap();
        assert_eq!(sequence.format(), Format::IclNuim);
        assert_eq!(sequence.len(), 5);
        assert!(sequence.has_poses());
        let k = sequence.intrinsics();
        assert_eq!(
            (k.fx, k.fy, k.cx, k.cy, k.width, k.height),
            (525.0, 525.0, 319.5, 239.5, 640, 480)
        );
        let mut buffers = FrameBuffers::new();
        for i in 0..5 {
            sequence.read_frame(i, &mut buffers).unwrap();
            assert_eq!(
                (buffers.depth.len(), buffers.colour.len()),
                (640 * 480, 640 * 480)
            );
        }
        sequence.read_frame(0, &mut buffers).unwrap();
        let (_, raw) = decode_png16(&dir.join("depth/00000.png"));
        assert_eq!(buffers.depth, raw);
        // Values from an independent pure-Python PNG decoder.
        assert_eq!(buffers.depth[240 * 640 + 320], 2195);
        assert_eq!(buffers.depth[100 * 640 + 100], 1370);
        let m = Matrix4::from_row_slice(&[
            -0.2739592186924325,
            0.021819345900466677,
            -0.9614937663021573,
            -0.31057997014702826,
            8.33962904204855e-19,
            -0.9997426093226981,
            -0.02268733357278151,
            0.5730122438481298,
            -0.9617413095492113,
            -0.006215404179813816,
            0.27388870414358013,
            2.1264800183565487,
            0.0,
            0.0,
            0.0,
            1.0,
        ]);
        assert_pose_matches(&buffers.T_W_C, &m, 1e-6, 1e-6);
    }

    #[test]
    fn short_trajectory_is_a_missing_pose() {
        let Some(dir) = shared_dir("icl-livingroom") else {
            return;
        };
        let tmp = tempfile::tempdir().unwrap();
        for sub in ["color", "depth"] {
            std::fs::create_dir(tmp.path().join(sub)).unwrap();
            for name in ["00000", "00001"] {
                let ext = if sub == "color" { "jpg" } else { "png" };
                let file = format!("{sub}/{name}.{ext}");
                std::fs::copy(dir.join(&file), tmp.path().join(&file)).unwrap();
            }
        }
        std::fs::copy(
            dir.join("camera_primesense.json"),
            tmp.path().join("camera_primesense.json"),
        )
        .unwrap();
        let log = std::fs::read_to_string(dir.join("trajectory.log")).unwrap();
        let first: String = log.lines().take(5).map(|l| format!("{l}\n")).collect();
        std::fs::write(tmp.path().join("trajectory.log"), first).unwrap();
        let mut sequence = IclNuim::open(tmp.path()).unwrap();
        let mut buffers = FrameBuffers::new();
        sequence.read_frame(0, &mut buffers).unwrap();
        let err = sequence.read_frame(1, &mut buffers).unwrap_err();
        assert!(
            matches!(&err, DatasetError::MissingPose { path } if *path == tmp.path().join("trajectory.log")),
            "{err}"
        );
    }
}
