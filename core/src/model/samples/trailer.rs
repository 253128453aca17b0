//! The trailer of a samples file (see [`super`]) and its running checksum.

use super::{SamplesError, END_MAGIC, TRAILER_LEN};

/// The end of a file: how many records and their checksum.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Trailer {
    /// Records in the file.
    pub count: u64,
    /// FNV-1a 64 of the record bytes.
    pub records_fnv1a64: u64,
}

/// Continues an FNV-1a 64 hash over `bytes` (start from [`super::FNV1A64_EMPTY`]).
pub fn fnv1a64_extend(hash: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(hash, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

impl Trailer {
    /// The trailer bytes.
    pub fn encode(&self) -> [u8; TRAILER_LEN] {
        let mut out = [0u8; TRAILER_LEN];
        out[..8].copy_from_slice(&END_MAGIC);
        out[8..16].copy_from_slice(&self.count.to_le_bytes());
        out[16..].copy_from_slice(&self.records_fnv1a64.to_le_bytes());
        out
    }

    /// Decodes a trailer of exactly [`TRAILER_LEN`] bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, SamplesError> {
        let bytes: &[u8; TRAILER_LEN] = bytes.try_into().map_err(|_| SamplesError::Truncated)?;
        if bytes[..8] != END_MAGIC {
            return Err(SamplesError::BadMagic);
        }
        let word = |at: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[at..at + 8]);
            u64::from_le_bytes(b)
        };
        Ok(Self {
            count: word(8),
            records_fnv1a64: word(16),
        })
    }

    /// Checks this trailer against the records read.
    pub fn check(&self, records: u64, records_fnv1a64: u64) -> Result<(), SamplesError> {
        if self.count != records {
            return Err(SamplesError::CountMismatch {
                trailer: self.count,
                records,
            });
        }
        match self.records_fnv1a64 == records_fnv1a64 {
            true => Ok(()),
            false => Err(SamplesError::BadChecksum {
                expected: self.records_fnv1a64,
                actual: records_fnv1a64,
            }),
        }
    }
}
