//! Streaming writer and reader of the samples format (see [`super`]), one record in memory.

use super::{fnv1a64_extend, SampleHeader, SamplesError, Trailer, END_MAGIC, FNV1A64_EMPTY};
use super::{FIXED_HEADER_LEN, TRAILER_LEN};
use std::io::{ErrorKind, Read, Write};
use std::vec::Vec;

fn io(e: std::io::Error) -> SamplesError {
    match e.kind() {
        ErrorKind::UnexpectedEof => SamplesError::Truncated,
        _ => SamplesError::Io(e),
    }
}

/// Writes a header, then one record per [`SampleWriter::write`], then the trailer at
/// [`SampleWriter::finish`]. A file without its trailer reads as [`SamplesError::Truncated`].
#[derive(Debug)]
pub struct SampleWriter<W: Write> {
    inner: W,
    header: SampleHeader,
    record: Vec<u8>,
    count: u64,
    hash: u64,
}

impl<W: Write> SampleWriter<W> {
    /// Validates `header` and writes it.
    pub fn new(mut inner: W, header: SampleHeader) -> Result<Self, SamplesError> {
        inner.write_all(&header.encode()?).map_err(io)?;
        Ok(Self {
            record: Vec::with_capacity(header.record_len()),
            inner,
            header,
            count: 0,
            hash: FNV1A64_EMPTY,
        })
    }

    /// The header being written.
    pub fn header(&self) -> &SampleHeader {
        &self.header
    }

    /// Records written so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Appends one record: `displacements_m` K × 3, raw `features` K × F, the class index
    /// `label` and the sample `weight`; checked as [`SampleHeader::encode_record`] does.
    pub fn write(
        &mut self,
        displacements_m: &[f32],
        features: &[f32],
        label: u16,
        weight: f32,
    ) -> Result<(), SamplesError> {
        self.record.clear();
        let record = &mut self.record;
        (self.header).encode_record(displacements_m, features, label, weight, record)?;
        self.inner.write_all(&self.record).map_err(io)?;
        self.hash = fnv1a64_extend(self.hash, &self.record);
        self.count += 1;
        Ok(())
    }

    /// Writes the trailer, flushes and returns the inner writer.
    pub fn finish(mut self) -> Result<W, SamplesError> {
        let trailer = Trailer {
            count: self.count,
            records_fnv1a64: self.hash,
        };
        self.inner.write_all(&trailer.encode()).map_err(io)?;
        self.inner.flush().map_err(io)?;
        Ok(self.inner)
    }
}

/// Reads a header, then records one at a time until the trailer, which it checks.
#[derive(Debug)]
pub struct SampleReader<R: Read> {
    inner: R,
    header: SampleHeader,
    record: Vec<u8>,
    count: u64,
    hash: u64,
    finished: bool,
}

impl<R: Read> SampleReader<R> {
    /// Reads and checks the header.
    pub fn new(mut inner: R) -> Result<Self, SamplesError> {
        let mut bytes = [0u8; FIXED_HEADER_LEN + 255];
        inner
            .read_exact(&mut bytes[..FIXED_HEADER_LEN])
            .map_err(io)?;
        // The fixed part alone decodes far enough to know M (or to reject the file).
        let m = match SampleHeader::decode(&bytes[..FIXED_HEADER_LEN]) {
            Err(SamplesError::Truncated) => {
                u32::from_le_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]) as usize
            }
            Err(e) => return Err(e),
            Ok((header, _)) => header.classes as usize,
        };
        let end = FIXED_HEADER_LEN + m.min(255);
        inner
            .read_exact(&mut bytes[FIXED_HEADER_LEN..end])
            .map_err(io)?;
        let (header, _) = SampleHeader::decode(&bytes[..end])?;
        Ok(Self {
            record: std::vec![0u8; header.record_len()],
            inner,
            header,
            count: 0,
            hash: FNV1A64_EMPTY,
            finished: false,
        })
    }

    /// The file's header.
    pub fn header(&self) -> &SampleHeader {
        &self.header
    }

    /// Records read so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Reads the next record into `displacements_m` (K × 3) and `features` (K × F) and returns
    /// `Some((label, weight))`, or `None` once the trailer has been read and checked.
    pub fn read(
        &mut self,
        displacements_m: &mut [f32],
        features: &mut [f32],
    ) -> Result<Option<(u16, f32)>, SamplesError> {
        if self.finished {
            return Ok(None);
        }
        let (head, rest) = self.record.split_at_mut(END_MAGIC.len());
        self.inner.read_exact(head).map_err(io)?;
        if *head == END_MAGIC {
            return self.read_trailer().map(|()| None);
        }
        self.inner.read_exact(rest).map_err(io)?;
        let labelled = (self.header).decode_record(&self.record, displacements_m, features)?;
        self.hash = fnv1a64_extend(self.hash, &self.record);
        self.count += 1;
        Ok(Some(labelled))
    }

    fn read_trailer(&mut self) -> Result<(), SamplesError> {
        let mut bytes = [0u8; TRAILER_LEN];
        bytes[..END_MAGIC.len()].copy_from_slice(&END_MAGIC);
        self.inner
            .read_exact(&mut bytes[END_MAGIC.len()..])
            .map_err(io)?;
        Trailer::decode(&bytes)?.check(self.count, self.hash)?;
        let mut extra = [0u8; 1];
        match self.inner.read(&mut extra).map_err(io)? {
            0 => {
                self.finished = true;
                Ok(())
            }
            _ => Err(SamplesError::Malformed("bytes after the trailer")),
        }
    }
}
