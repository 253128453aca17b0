//! Byte-level reading of `.sens` files: little-endian header fields with short reads reported
//! as `SensTruncated`, blob reads by offset and zlib inflation of depth into a reused buffer.

use super::error::DatasetError;
use nalgebra::Matrix4;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

/// Little-endian reads that turn a short read into `SensTruncated` for `part`.
pub(crate) struct HeaderReader<'a> {
    pub(crate) path: &'a Path,
    pub(crate) reader: BufReader<File>,
    /// Bytes consumed so far.
    pub(crate) offset: u64,
    /// `"header"` or `"frame N"`, for errors.
    pub(crate) part: String,
}

impl HeaderReader<'_> {
    pub(crate) fn bytes<const N: usize>(&mut self) -> Result<[u8; N], DatasetError> {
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
    pub(crate) fn u32(&mut self) -> Result<u32, DatasetError> {
        Ok(u32::from_le_bytes(self.bytes()?))
    }
    pub(crate) fn i32(&mut self) -> Result<i32, DatasetError> {
        Ok(i32::from_le_bytes(self.bytes()?))
    }
    pub(crate) fn u64(&mut self) -> Result<u64, DatasetError> {
        Ok(u64::from_le_bytes(self.bytes()?))
    }
    pub(crate) fn f32(&mut self) -> Result<f32, DatasetError> {
        Ok(f32::from_le_bytes(self.bytes()?))
    }
    /// A row-major 4x4 f32 matrix.
    pub(crate) fn matrix4(&mut self) -> Result<Matrix4<f64>, DatasetError> {
        let mut values = [0.0; 16];
        for v in &mut values {
            *v = f64::from(self.f32()?);
        }
        Ok(Matrix4::from_row_slice(&values))
    }
    /// Skips `n` bytes that must exist before `file_len`.
    pub(crate) fn skip(&mut self, n: u64, file_len: u64) -> Result<(), DatasetError> {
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

/// Reads `len` bytes at `offset` into `buf` (sizes were checked against the file at open).
pub(crate) fn read_blob(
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
pub(crate) fn inflate_depth(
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
