//! ScanNet frames exported by SensReader: `color/<i>.jpg`, `depth/<i>.png` (millimetres),
//! `pose/<i>.txt` (4x4 camera-to-world, `-inf` where tracking was lost), `intrinsic/
//! intrinsic_{depth,color}.txt` (4x4) and optional `intrinsic/extrinsic_{color,depth}.txt`.
//! Frames are numbered without padding: 0, 1, 2, ... (or 0, 10, 20, ... when exported with a
//! frame skip); sequence index i is the i-th number present in `depth/`. Without a `pose/`
//! folder the export has no poses; with one, every frame needs its file (a missing one is
//! `MissingPose`).
//!
//! Optional labels at depth resolution (8- or 16-bit grey PNG): `label-nyu40/<i>.png` (ground
//! truth), `labels2d/<i>.png` and `labels2d/<i>-conf.png` (a 2D segmenter's classes and
//! confidences). Class ids are bytes: a 16-bit id above 255 is `LabelOutOfRange`; a 16-bit
//! confidence is scaled to 0..=255. ScanNet's own `label-filt/<i>.png` (ScanNet ids, 16-bit as
//! exported) is read only through a [`LabelMapping`] given with
//! [`ScanNetExport::with_label_mapping`], which maps every id.

use super::buffers::{FrameBuffers, LabelSlot};
use super::decode::{image_size, read_file_into};
use super::error::DatasetError;
use super::labels::LabelMapping;
use super::pose::{parse_matrix4, pose_from_matrix};
use super::register::ColourCalibration;
use super::{check_index, intrinsics_from_matrix, numbered_files, validate_intrinsics};
use super::{FilePath, Format, Sequence};
use std::path::{Path, PathBuf};
use svseg_core::{Intrinsics, Pose};

/// Where ground-truth labels come from.
#[derive(Debug, Clone)]
enum GroundTruth {
    None,
    Nyu40,
    Mapped(LabelMapping),
}

/// A ScanNet export folder.
#[derive(Debug, Clone)]
pub struct ScanNetExport {
    root: PathBuf,
    /// File numbers of the frames, ascending.
    frame_numbers: Vec<u64>,
    intrinsics: Intrinsics,
    calibration: ColourCalibration,
    ground_truth: GroundTruth,
    has_labels2d: bool,
    has_confidence: bool,
    /// `pose/` exists.
    has_poses: bool,
    path: FilePath,
}

impl ScanNetExport {
    /// Opens the folder: intrinsics, extrinsics, image sizes (from the first frame's
    /// headers), the frame numbers and which pose and label folders exist.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let frame_numbers = numbered_files(&root.join("depth"), "", ".png")?;
        let first = frame_numbers.first().copied().unwrap_or(0);
        let mut bytes = Vec::new();
        let depth0 = root.join(format!("depth/{first}.png"));
        read_file_into(&depth0, &mut bytes)?;
        let (w_d, h_d) = image_size(&depth0, &bytes)?;
        let colour0 = root.join(format!("color/{first}.jpg"));
        read_file_into(&colour0, &mut bytes)?;
        let (w_c, h_c) = image_size(&colour0, &bytes)?;
        let intrinsics = read_intrinsics(&root.join("intrinsic/intrinsic_depth.txt"), w_d, h_d)?;
        let colour_intrinsics =
            read_intrinsics(&root.join("intrinsic/intrinsic_color.txt"), w_c, h_c)?;
        let E_colour = read_extrinsic(&root.join("intrinsic/extrinsic_color.txt"))?;
        let E_depth = read_extrinsic(&root.join("intrinsic/extrinsic_depth.txt"))?;
        let ground_truth = if root.join("label-nyu40").is_dir() {
            GroundTruth::Nyu40
        } else {
            GroundTruth::None
        };
        Ok(Self {
            has_confidence: root.join(format!("labels2d/{first}-conf.png")).is_file(),
            root: root.to_path_buf(),
            frame_numbers,
            intrinsics,
            calibration: ColourCalibration {
                intrinsics: colour_intrinsics,
                T_C_D: E_colour.inverse() * E_depth,
            },
            ground_truth,
            has_labels2d: root.join("labels2d").is_dir(),
            has_poses: root.join("pose").exists(),
            path: FilePath::default(),
        })
    }

    /// Reads ground truth from `label-filt/` through `mapping` (ScanNet ids to NYU40) instead
    /// of `label-nyu40/`.
    pub fn with_label_mapping(mut self, mapping: LabelMapping) -> Self {
        self.ground_truth = GroundTruth::Mapped(mapping);
        self
    }

    /// Colour intrinsics and colour-from-depth transform used for registration.
    pub fn colour_calibration(&self) -> ColourCalibration {
        self.calibration
    }

    /// `<folder>/<number><suffix>`, in the kept path buffer.
    fn file(&mut self, folder: &str, number: u64, suffix: &str) -> &Path {
        self.path
            .join(&self.root, format_args!("{folder}/{number}{suffix}"))
    }
}

fn read_intrinsics(path: &Path, width: u32, height: u32) -> Result<Intrinsics, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    let m = parse_matrix4(path, &text, 1)?;
    let row_major: Vec<f64> = m.transpose().iter().copied().collect();
    let k = intrinsics_from_matrix(&row_major, 4, width, height);
    validate_intrinsics(path, &k)?;
    Ok(k)
}

/// An optional extrinsic (camera to rig); identity when the file is absent.
fn read_extrinsic(path: &Path) -> Result<Pose, DatasetError> {
    if !path.exists() {
        return Ok(Pose::identity());
    }
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    pose_from_matrix(path, &parse_matrix4(path, &text, 1)?)
}

impl Sequence for ScanNetExport {
    fn format(&self) -> Format {
        Format::ScanNetExport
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
        let (k, number) = (self.intrinsics, self.frame_numbers[index]);
        let (unit, calibration) = (self.depth_unit_m(), self.calibration);
        if self.has_poses {
            out.load_pose_file(self.file("pose", number, ".txt"))?;
        } else {
            out.T_W_C = Pose::identity();
        }
        out.load_depth_png(self.file("depth", number, ".png"), &k)?;
        out.load_colour(self.file("color", number, ".jpg"), &k, unit, &calibration)?;
        match &self.ground_truth {
            GroundTruth::None => out.clear_labels(LabelSlot::Gt),
            GroundTruth::Nyu40 => {
                out.load_labels(self.file("label-nyu40", number, ".png"), &k, LabelSlot::Gt)?
            }
            GroundTruth::Mapped(mapping) => {
                // Not `self.file`: `mapping` borrows `self.ground_truth`.
                let path = self
                    .path
                    .join(&self.root, format_args!("label-filt/{number}.png"));
                out.load_mapped_labels(path, &k, mapping)?
            }
        }
        if self.has_labels2d {
            out.load_labels(self.file("labels2d", number, ".png"), &k, LabelSlot::TwoD)?;
        } else {
            out.clear_labels(LabelSlot::TwoD);
        }
        if self.has_confidence {
            let path = self.file("labels2d", number, "-conf.png");
            out.load_labels(path, &k, LabelSlot::Confidence)?;
        } else {
            out.clear_labels(LabelSlot::Confidence);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
