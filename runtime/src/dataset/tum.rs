//! TUM RGB-D: `rgb.txt` and `depth.txt` (`timestamp filename` per line, `#` comments),
//! `groundtruth.txt` (`timestamp tx ty tz qx qy qz qw`, camera-to-world), depth PNGs with
//! factor 5000 (0.2 mm per unit), colour PNGs already registered to depth (same camera).
//!
//! Frames follow `depth.txt`; each takes the nearest colour and ground-truth timestamps, and is
//! dropped when either is more than 0.02 s away (the TUM `associate.py` rule, nearest rather
//! than their interpolation). Intrinsics come from the folder name: `freiburg1`, `freiburg2`
//! or `freiburg3` give that camera's calibration from the TUM site, anything else the ROS
//! defaults fx = fy = 525, cx = 319.5, cy = 239.5. Images are 640x480. Without
//! `groundtruth.txt` the folder has no poses and frames associate with colour alone.

use super::buffers::{FrameBuffers, LabelSlot};
use super::error::DatasetError;
use super::pose::pose_from_quaternion;
use super::register::ColourCalibration;
use super::{check_index, Format, Sequence};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};
use svseg_core::{Intrinsics, Pose};

/// Largest accepted timestamp difference, seconds.
pub const MAX_TIME_DIFFERENCE_S: f64 = 0.02;

/// One associated frame.
#[derive(Debug, Clone)]
struct TumFrame {
    depth: PathBuf,
    colour: PathBuf,
    /// `tx ty tz qx qy qz qw`, checked when the frame is read; `None` without ground truth.
    pose: Option<[f64; 7]>,
}

/// A TUM RGB-D sequence folder.
#[derive(Debug, Clone)]
pub struct Tum {
    root: PathBuf,
    /// `groundtruth.txt`, which pose errors name.
    gt_path: PathBuf,
    /// `groundtruth.txt` exists.
    has_poses: bool,
    frames: Vec<TumFrame>,
    intrinsics: Intrinsics,
}

impl Tum {
    /// Opens the folder: parses the lists (ground truth when there is some) and associates
    /// them by timestamp.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let depth = read_list(&root.join("depth.txt"), 1)?;
        let colour = read_list(&root.join("rgb.txt"), 1)?;
        let gt_path = root.join("groundtruth.txt");
        let has_poses = gt_path.exists();
        let truth = match has_poses {
            true => Some(read_list(&gt_path, 7)?),
            false => None,
        };
        let mut frames = Vec::new();
        for (t, depth_fields, _) in &depth {
            let Some(c) = nearest(&colour, *t) else {
                continue;
            };
            let pose = match &truth {
                Some(truth) => match nearest(truth, *t) {
                    Some(g) => Some(parse_pose(&gt_path, g)?),
                    None => continue,
                },
                None => None,
            };
            frames.push(TumFrame {
                depth: root.join(&depth_fields[0]),
                colour: root.join(&c.1[0]),
                pose,
            });
        }
        if frames.is_empty() {
            return Err(DatasetError::Empty {
                path: root.to_path_buf(),
            });
        }
        Ok(Self {
            root: root.to_path_buf(),
            gt_path,
            has_poses,
            frames,
            intrinsics: intrinsics_for(root),
        })
    }
}

/// The 7 numbers of a ground-truth entry of `gt_path`.
fn parse_pose(gt_path: &Path, entry: &Entry) -> Result<[f64; 7], DatasetError> {
    let mut pose = [0.0; 7];
    for (value, field) in pose.iter_mut().zip(&entry.1) {
        *value = field.parse().map_err(|_| {
            DatasetError::parse(gt_path, entry.2, format!("not a number: {field:?}"))
        })?;
    }
    Ok(pose)
}

/// A list entry: timestamp, the remaining fields and the 1-based line number.
pub(crate) type Entry = (f64, Vec<String>, usize);

/// Parses `timestamp field...` lines with exactly `fields` fields after the timestamp.
pub(crate) fn read_list(path: &Path, fields: usize) -> Result<Vec<Entry>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    let mut entries = Vec::new();
    for (index, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut tokens = line.split_whitespace();
        let t = tokens.next().and_then(|t| t.parse::<f64>().ok());
        let rest: Vec<String> = tokens.map(str::to_owned).collect();
        match t {
            Some(t) if t.is_finite() && rest.len() == fields => entries.push((t, rest, index + 1)),
            _ => {
                let msg = format!("expected a timestamp and {fields} fields");
                return Err(DatasetError::parse(path, index + 1, msg));
            }
        }
    }
    entries.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(entries)
}

/// The entry nearest to `t` within `MAX_TIME_DIFFERENCE_S` (`entries` sorted by time).
pub(crate) fn nearest(entries: &[Entry], t: f64) -> Option<&Entry> {
    let after = entries.partition_point(|e| e.0 < t);
    let candidates = [after.checked_sub(1), Some(after)];
    candidates
        .into_iter()
        .flatten()
        .filter_map(|i| entries.get(i))
        .filter(|e| (e.0 - t).abs() <= MAX_TIME_DIFFERENCE_S)
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
}

/// Published calibration of the camera named in the folder (`rgbd_dataset_freiburgN_...`).
fn intrinsics_for(root: &Path) -> Intrinsics {
    let name = root
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let (fx, fy, cx, cy) = if name.contains("freiburg1") {
        (517.3, 516.5, 318.6, 255.3)
    } else if name.contains("freiburg2") {
        (520.9, 521.0, 325.1, 249.7)
    } else if name.contains("freiburg3") {
        (535.4, 539.2, 320.1, 247.6)
    } else {
        (525.0, 525.0, 319.5, 239.5)
    };
    Intrinsics {
        fx,
        fy,
        cx,
        cy,
        width: 640,
        height: 480,
    }
}

impl Sequence for Tum {
    fn format(&self) -> Format {
        Format::Tum
    }

    fn len(&self) -> usize {
        self.frames.len()
    }

    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn depth_unit_m(&self) -> f32 {
        1.0 / 5000.0
    }

    fn has_poses(&self) -> bool {
        self.has_poses
    }

    fn read_frame(&mut self, index: usize, out: &mut FrameBuffers) -> Result<(), DatasetError> {
        check_index(&self.root, index, self.len())?;
        let frame = &self.frames[index];
        out.T_W_C = match frame.pose {
            Some([tx, ty, tz, qx, qy, qz, qw]) => {
                let t = Vector3::new(tx, ty, tz);
                pose_from_quaternion(&self.gt_path, &t, [qx, qy, qz, qw])?
            }
            None => Pose::identity(),
        };
        out.load_depth_png(&frame.depth, &self.intrinsics)?;
        let calibration = ColourCalibration {
            intrinsics: self.intrinsics,
            T_C_D: Pose::identity(),
        };
        let unit = self.depth_unit_m();
        out.load_colour(&frame.colour, &self.intrinsics, unit, &calibration)?;
        for slot in [LabelSlot::Gt, LabelSlot::TwoD, LabelSlot::Confidence] {
            out.clear_labels(slot);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
