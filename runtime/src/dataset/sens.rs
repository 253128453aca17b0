//! ScanNet `.sens` files (version 4): a header with the sensor name, colour and depth
//! calibration, compression ids, image sizes, depth shift and frame count, then per frame a
//! 4x4 f32 camera-to-world pose, two u64 timestamps, two u64 byte counts and the colour (JPEG)
//! and depth (zlib of little-endian u16) blobs. Little-endian throughout.
//!
//! `open` walks the frame headers once to index the blobs, so a file cut short anywhere is
//! refused up front; frames are then read by seeking. IMU data after the frames is ignored.
//! Every frame carries a pose, so a `.sens` stream always has poses.

use super::buffers::{FrameBuffers, LabelSlot};
use super::error::DatasetError;
use super::pose::pose_from_matrix;
use super::register::ColourCalibration;
use super::sens_io::{inflate_depth, read_blob, HeaderReader};
use super::{check_index, intrinsics_from_matrix, validate_intrinsics, Format, Sequence};
use nalgebra::Matrix4;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use svseg_core::Intrinsics;

const SUPPORTED_VERSION: u32 = 4;
const COLOUR_JPEG: i32 = 2;
const DEPTH_ZLIB_U16: i32 = 1;

/// Where one frame lives in the file.
#[derive(Debug, Clone)]
struct FrameEntry {
    T_W_C: Matrix4<f64>,
    colour_offset: u64,
    colour_bytes: u64,
    depth_bytes: u64,
}

/// An open `.sens` file.
#[derive(Debug)]
pub struct ScanNetSens {
    path: PathBuf,
    file: File,
    frames: Vec<FrameEntry>,
    intrinsics: Intrinsics,
    calibration: ColourCalibration,
    depth_unit_m: f32,
    inflater: flate2::Decompress,
}

impl ScanNetSens {
    /// Opens the file, checks version and compression and indexes every frame.
    pub fn open(path: &Path) -> Result<Self, DatasetError> {
        let io = |e| DatasetError::io(path, e);
        let file = File::open(path).map_err(io)?;
        let file_len = file.metadata().map_err(io)?.len();
        let mut r = HeaderReader {
            path,
            reader: BufReader::new(file.try_clone().map_err(io)?),
            offset: 0,
            part: "header".into(),
        };
        let version = r.u32()?;
        if version != SUPPORTED_VERSION {
            return Err(DatasetError::SensVersion {
                path: path.to_path_buf(),
                found: version,
            });
        }
        let name_len = r.u64()?;
        r.skip(name_len, file_len)?;
        let (k_colour, E_colour, k_depth, E_depth) =
            (r.matrix4()?, r.matrix4()?, r.matrix4()?, r.matrix4()?);
        let (colour, depth) = (r.i32()?, r.i32()?);
        if (colour, depth) != (COLOUR_JPEG, DEPTH_ZLIB_U16) {
            return Err(DatasetError::SensCompression {
                path: path.to_path_buf(),
                colour,
                depth,
            });
        }
        let (w_c, h_c, w_d, h_d) = (r.u32()?, r.u32()?, r.u32()?, r.u32()?);
        let depth_shift = r.f32()?;
        let frame_count = r.u64()?;
        let row_major = |m: &Matrix4<f64>| -> Vec<f64> { m.transpose().iter().copied().collect() };
        let intrinsics = intrinsics_from_matrix(&row_major(&k_depth), 4, w_d, h_d);
        let colour_intrinsics = intrinsics_from_matrix(&row_major(&k_colour), 4, w_c, h_c);
        for k in [&intrinsics, &colour_intrinsics] {
            // Includes the pixel cap, so a corrupt header cannot request a giant buffer.
            validate_intrinsics(path, k)?;
        }
        if !(depth_shift.is_finite() && depth_shift > 0.0) {
            return Err(DatasetError::parse(
                path,
                0,
                format!("depth shift {depth_shift}"),
            ));
        }
        let T_C_D =
            pose_from_matrix(path, &E_colour)?.inverse() * pose_from_matrix(path, &E_depth)?;
        let mut frames = Vec::new();
        for index in 0..frame_count {
            r.part = format!("frame {index}");
            let T_W_C = r.matrix4()?;
            let _timestamps = (r.u64()?, r.u64()?);
            let (colour_bytes, depth_bytes) = (r.u64()?, r.u64()?);
            let colour_offset = r.offset;
            r.skip(colour_bytes, file_len)?;
            r.skip(depth_bytes, file_len)?;
            frames.push(FrameEntry {
                T_W_C,
                colour_offset,
                colour_bytes,
                depth_bytes,
            });
        }
        if frames.is_empty() {
            return Err(DatasetError::Empty {
                path: path.to_path_buf(),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            file,
            frames,
            intrinsics,
            calibration: ColourCalibration {
                intrinsics: colour_intrinsics,
                T_C_D,
            },
            depth_unit_m: 1.0 / depth_shift,
            inflater: flate2::Decompress::new(true),
        })
    }
}

impl Sequence for ScanNetSens {
    fn format(&self) -> Format {
        Format::ScanNetSens
    }

    fn len(&self) -> usize {
        self.frames.len()
    }

    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn depth_unit_m(&self) -> f32 {
        self.depth_unit_m
    }

    fn has_poses(&self) -> bool {
        true
    }

    fn read_frame(&mut self, index: usize, out: &mut FrameBuffers) -> Result<(), DatasetError> {
        check_index(&self.path, index, self.len())?;
        let entry = self.frames[index].clone();
        out.T_W_C = pose_from_matrix(&self.path, &entry.T_W_C)?;
        let depth_offset = entry.colour_offset + entry.colour_bytes;
        let pixel_count = self.intrinsics.pixel_count();
        let (depth, scratch) = out.depth_and_scratch_mut();
        let (path, file) = (&self.path, &mut self.file);
        read_blob(
            path,
            file,
            depth_offset,
            entry.depth_bytes,
            &mut scratch.file,
        )?;
        let (compressed, bytes) = (&scratch.file, &mut scratch.png.pixels);
        inflate_depth(
            &mut self.inflater,
            path,
            index,
            pixel_count,
            compressed,
            bytes,
            depth,
        )?;
        read_blob(
            path,
            file,
            entry.colour_offset,
            entry.colour_bytes,
            &mut scratch.file,
        )?;
        out.finish_depth();
        let calibration = self.calibration;
        out.decode_colour_file_bytes(
            &self.path,
            &self.intrinsics,
            self.depth_unit_m,
            &calibration,
        )?;
        for slot in [LabelSlot::Gt, LabelSlot::TwoD, LabelSlot::Confidence] {
            out.clear_labels(slot);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
