//! ScanNet `.sens` files (version 4): a header with the sensor name, colour and depth
//! calibration, compression ids, image sizes, depth shift and frame count, then per frame a
//! 4x4 f32 camera-to-world pose, two u64 timestamps, two u64 byte counts and the colour (JPEG)
//! and depth (zlib of little-endian u16) blobs. Little-endian throughout.
//!
//! `open` walks the frame headers once to index the blobs, so a file cut short anywhere is
//! refused up front; frames are then read by seeking. IMU data after the frames is ignored.

use super::buffers::{FrameBuffers, LabelSlot};
use super::error::DatasetError;
use super::pose::pose_from_matrix;
use super::register::ColourCalibration;
use super::{check_index, intrinsics_from_matrix, validate_intrinsics, Format, Sequence};
use nalgebra::Matrix4;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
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

/// Little-endian reads that turn a short read into `SensTruncated` for `part`.
struct HeaderReader<'a> {
    path: &'a Path,
    reader: BufReader<File>,
    offset: u64,
    part: String,
}

impl HeaderReader<'_> {
    fn bytes<const N: usize>(&mut self) -> Result<[u8; N], DatasetError> {
        let mut buf = [0; N];
        self.reader
            .read_exact(&mut buf)
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::UnexpectedEof => self.truncated(N as u64),
                _ => DatasetError::io(self.path, e),
            })?;
        self.offset += N as u64;
        Ok(buf)
    }
    fn u32(&mut self) -> Result<u32, DatasetError> {
        Ok(u32::from_le_bytes(self.bytes()?))
    }
    fn i32(&mut self) -> Result<i32, DatasetError> {
        Ok(i32::from_le_bytes(self.bytes()?))
    }
    fn u64(&mut self) -> Result<u64, DatasetError> {
        Ok(u64::from_le_bytes(self.bytes()?))
    }
    fn f32(&mut self) -> Result<f32, DatasetError> {
        Ok(f32::from_le_bytes(self.bytes()?))
    }
    /// A row-major 4x4 f32 matrix.
    fn matrix4(&mut self) -> Result<Matrix4<f64>, DatasetError> {
        let mut values = [0.0; 16];
        for v in &mut values {
            *v = f64::from(self.f32()?);
        }
        Ok(Matrix4::from_row_slice(&values))
    }
    /// Skips `n` bytes that must exist before `file_len`.
    fn skip(&mut self, n: u64, file_len: u64) -> Result<(), DatasetError> {
        if file_len.saturating_sub(self.offset) < n {
            return Err(self.truncated(n));
        }
        let delta = i64::try_from(n).map_err(|_| self.truncated(n))?;
        self.reader
            .seek_relative(delta)
            .map_err(|e| DatasetError::io(self.path, e))?;
        self.offset += n;
        Ok(())
    }
    fn truncated(&self, needed: u64) -> DatasetError {
        DatasetError::SensTruncated {
            path: self.path.to_path_buf(),
            part: self.part.clone(),
            offset: self.offset,
            needed,
        }
    }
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
        validate_intrinsics(path, &intrinsics)?;
        validate_intrinsics(path, &colour_intrinsics)?;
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

/// Reads `len` bytes at `offset` into `buf` (sizes were checked against the file at open).
fn read_blob(
    path: &Path,
    file: &mut File,
    offset: u64,
    len: u64,
    buf: &mut Vec<u8>,
) -> Result<(), DatasetError> {
    let io = |e| DatasetError::io(path, e);
    let len = usize::try_from(len).map_err(|_| io(std::io::ErrorKind::OutOfMemory.into()))?;
    buf.resize(len, 0);
    file.seek(SeekFrom::Start(offset)).map_err(io)?;
    file.read_exact(buf).map_err(io)
}

/// Inflates frame `frame`'s zlib depth blob into `out` as `pixel_count` little-endian u16.
fn inflate_depth(
    inflater: &mut flate2::Decompress,
    path: &Path,
    frame: usize,
    pixel_count: usize,
    compressed: &[u8],
    bytes: &mut Vec<u8>,
    out: &mut Vec<u16>,
) -> Result<(), DatasetError> {
    let expected = pixel_count * 2;
    let bad = |reason: String| DatasetError::SensDepth {
        path: path.to_path_buf(),
        frame,
        reason,
    };
    bytes.resize(expected, 0);
    inflater.reset(true);
    let status = inflater
        .decompress(compressed, bytes, flate2::FlushDecompress::Finish)
        .map_err(|e| bad(e.to_string()))?;
    let produced = inflater.total_out();
    if status != flate2::Status::StreamEnd || produced != expected as u64 {
        return Err(bad(format!(
            "inflates to {produced}+ bytes, expected {expected}"
        )));
    }
    out.clear();
    out.extend(
        bytes
            .chunks_exact(2)
            .map(|b| u16::from_le_bytes([b[0], b[1]])),
    );
    Ok(())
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
        let (compressed, bytes) = (&scratch.file, &mut scratch.pixels);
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
#[path = "sens_tests.rs"]
mod tests;
