//! The training-sample file written by `svseg collect` and read by `svseg-weights train`.
//!
//! All integers and floats little-endian. A file is a header, fixed-size records, a trailer:
//!
//! | part | bytes | content |
//! | --- | --- | --- |
//! | header | 8 | magic `SVSEGSMP` |
//! | | 4 | format version u32 = 2 |
//! | | 4 + 4 + 4 | K u32 (neighbours incl. self), F u32 (= 9 + M), M u32 (classes) |
//! | | 4 | label weighting of P(s) u32: 0 voxel count, 1 fusion weight, 2 posterior ([`LabelWeighting`]) |
//! | | M | NYU40 id of each class index (u8) |
//! | record | 12·K | displacements `centroid_0 − centroid_k` f32 (m), K × 3, row 0 = self = zeros |
//! | | 4·K·F | raw (unnormalised) features f32, K × F, in the model's order `[position xyz (m, world), colour rgb (0..1), normal xyz, label distribution (M; sums to 1, or all zeros when unlabelled)]` |
//! | | 2 | label u16, class index `0..M` |
//! | | 4 | weight f32, finite and ≥ 0 |
//! | trailer | 8 | magic `SVSEGEND` |
//! | | 8 | record count u64 |
//! | | 8 | FNV-1a 64 of all record bytes, in order |
//!
//! Because row 0 of every record's displacements is zero, a record can never begin with the
//! trailer magic, so a reader streams records until it meets the trailer. Encoding and decoding
//! work on byte slices without `std`; [`SampleWriter`] and [`SampleReader`] stream one record at
//! a time over `std::io` with a buffer of one record.

use super::architecture::{Architecture, GEOMETRY_CHANNELS};
use super::label_path::LabelWeighting;
use alloc::vec::Vec;

mod error;
#[cfg(feature = "std")]
mod stream;
mod trailer;

pub use error::SamplesError;
#[cfg(feature = "std")]
pub use stream::{SampleReader, SampleWriter};
pub use trailer::{fnv1a64_extend, Trailer};

/// First bytes of every samples file.
pub const MAGIC: [u8; 8] = *b"SVSEGSMP";
/// First bytes of the trailer.
pub const END_MAGIC: [u8; 8] = *b"SVSEGEND";
/// Version written by this build; reading refuses any other (version 2 added the weighting).
pub const FORMAT_VERSION: u32 = 2;
/// Bytes of the header before the class map.
pub const FIXED_HEADER_LEN: usize = 28;
/// Bytes of the trailer.
pub const TRAILER_LEN: usize = 24;
/// FNV-1a 64 offset basis: the checksum of no records.
pub const FNV1A64_EMPTY: u64 = 0xcbf2_9ce4_8422_2325;

/// Sizes and class map shared by every record of a file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SampleHeader {
    /// Neighbours per supervoxel including itself (K).
    pub k: u32,
    /// Classes (M).
    pub classes: u32,
    /// NYU40 id of each class index (M values).
    pub class_map_nyu40: Vec<u8>,
    /// How the label distributions in the features were weighted.
    pub label_weighting: LabelWeighting,
}

fn u32_at(bytes: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&bytes[at..at + 4]);
    u32::from_le_bytes(b)
}

fn finite(what: &'static str, values: &[f32]) -> Result<(), SamplesError> {
    match values.iter().all(|v| v.is_finite()) {
        true => Ok(()),
        false => Err(SamplesError::NonFinite(what)),
    }
}

fn length(buffer: &'static str, expected: usize, actual: usize) -> Result<(), SamplesError> {
    match expected == actual {
        true => Ok(()),
        false => Err(SamplesError::BufferSize {
            buffer,
            expected,
            actual,
        }),
    }
}

fn mismatch(what: &'static str, expected: usize, actual: usize) -> Result<(), SamplesError> {
    match expected == actual {
        true => Ok(()),
        false => Err(SamplesError::HeaderMismatch {
            what,
            expected: expected as u64,
            actual: actual as u64,
        }),
    }
}

impl SampleHeader {
    /// Feature channels per neighbour, F = 9 + M.
    pub fn features(&self) -> usize {
        GEOMETRY_CHANNELS + self.classes as usize
    }

    /// f32 values of one record's displacements, K × 3.
    pub fn displacement_len(&self) -> usize {
        self.k as usize * 3
    }

    /// f32 values of one record's features, K × F.
    pub fn feature_len(&self) -> usize {
        self.k as usize * self.features()
    }

    /// Bytes of one record.
    pub fn record_len(&self) -> usize {
        4 * (self.displacement_len() + self.feature_len()) + 6
    }

    /// Bytes of the encoded header.
    pub fn encoded_len(&self) -> usize {
        FIXED_HEADER_LEN + self.class_map_nyu40.len()
    }

    /// Checks K, M and the class map length.
    pub fn validate(&self) -> Result<(), SamplesError> {
        if self.k == 0 || self.k > 1 << 16 {
            return Err(SamplesError::Malformed("K is 0 or above 65536"));
        }
        if self.classes == 0 || self.classes > 255 {
            return Err(SamplesError::Malformed("M is 0 or above 255"));
        }
        let m = self.classes as usize;
        mismatch("class_map_nyu40 length", m, self.class_map_nyu40.len())
    }

    /// Checks that records of this file fit `arch` (same K and M).
    pub fn check_architecture(&self, arch: &Architecture) -> Result<(), SamplesError> {
        mismatch("K", arch.k(), self.k as usize)?;
        mismatch("M", arch.classes(), self.classes as usize)
    }

    /// The header bytes (validated first).
    pub fn encode(&self) -> Result<Vec<u8>, SamplesError> {
        self.validate()?;
        let mut out = Vec::with_capacity(self.encoded_len());
        out.extend_from_slice(&MAGIC);
        let weighting = match self.label_weighting {
            LabelWeighting::VoxelCount => 0u32,
            LabelWeighting::FusionWeight => 1,
            LabelWeighting::Posterior => 2,
        };
        let fixed = [
            FORMAT_VERSION,
            self.k,
            self.features() as u32,
            self.classes,
            weighting,
        ];
        for v in fixed {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&self.class_map_nyu40);
        Ok(out)
    }

    /// Decodes a header from the start of `bytes`; returns it and the bytes it used.
    pub fn decode(bytes: &[u8]) -> Result<(Self, usize), SamplesError> {
        let fixed = bytes.get(..FIXED_HEADER_LEN);
        let Some(fixed) = fixed else {
            return Err(
                match MAGIC.starts_with(bytes) || bytes.starts_with(&MAGIC) {
                    true => SamplesError::Truncated,
                    false => SamplesError::BadMagic,
                },
            );
        };
        if fixed[..8] != MAGIC {
            return Err(SamplesError::BadMagic);
        }
        let version = u32_at(fixed, 8);
        if version != FORMAT_VERSION {
            return Err(SamplesError::UnsupportedVersion {
                found: version,
                expected: FORMAT_VERSION,
            });
        }
        let (k, f, classes) = (u32_at(fixed, 12), u32_at(fixed, 16), u32_at(fixed, 20));
        let label_weighting = match u32_at(fixed, 24) {
            0 => LabelWeighting::VoxelCount,
            1 => LabelWeighting::FusionWeight,
            2 => LabelWeighting::Posterior,
            _ => return Err(SamplesError::Malformed("label weighting is not 0, 1 or 2")),
        };
        let m = classes as usize;
        let end = FIXED_HEADER_LEN + m.min(256);
        let class_map = bytes.get(FIXED_HEADER_LEN..end);
        let header = Self {
            k,
            classes,
            class_map_nyu40: class_map.map(<[u8]>::to_vec).unwrap_or_default(),
            label_weighting,
        };
        if classes <= 255 && class_map.is_none() {
            return Err(SamplesError::Truncated);
        }
        header.validate()?;
        mismatch("F = 9 + M", header.features(), f as usize)?;
        Ok((header, end))
    }

    /// Appends one record to `out`, checking lengths, finiteness, label and row 0.
    pub fn encode_record(
        &self,
        displacements_m: &[f32],
        features: &[f32],
        label: u16,
        weight: f32,
        out: &mut Vec<u8>,
    ) -> Result<(), SamplesError> {
        self.check_record(displacements_m, features, label, weight)?;
        for v in displacements_m.iter().chain(features) {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&label.to_le_bytes());
        out.extend_from_slice(&weight.to_le_bytes());
        Ok(())
    }

    /// Decodes one record of exactly [`Self::record_len`] bytes into the caller's slices;
    /// returns `(label, weight)` after the same checks as the encoder.
    pub fn decode_record(
        &self,
        bytes: &[u8],
        displacements_m: &mut [f32],
        features: &mut [f32],
    ) -> Result<(u16, f32), SamplesError> {
        length("record bytes", self.record_len(), bytes.len())?;
        length(
            "displacements",
            self.displacement_len(),
            displacements_m.len(),
        )?;
        length("features", self.feature_len(), features.len())?;
        let mut words = bytes.chunks_exact(4);
        for v in displacements_m.iter_mut().chain(features.iter_mut()) {
            let mut b = [0u8; 4];
            b.copy_from_slice(words.next().unwrap_or(&[0; 4]));
            *v = f32::from_le_bytes(b);
        }
        let tail = &bytes[bytes.len() - 6..];
        let label = u16::from_le_bytes([tail[0], tail[1]]);
        let weight = f32::from_le_bytes([tail[2], tail[3], tail[4], tail[5]]);
        self.check_record(displacements_m, features, label, weight)?;
        Ok((label, weight))
    }

    fn check_record(
        &self,
        displacements_m: &[f32],
        features: &[f32],
        label: u16,
        weight: f32,
    ) -> Result<(), SamplesError> {
        length(
            "displacements",
            self.displacement_len(),
            displacements_m.len(),
        )?;
        length("features", self.feature_len(), features.len())?;
        if u32::from(label) >= self.classes {
            return Err(SamplesError::LabelOutOfRange {
                label,
                classes: self.classes,
            });
        }
        finite("displacements", displacements_m)?;
        finite("features", features)?;
        if !(weight.is_finite() && weight >= 0.0) {
            return Err(SamplesError::NonFinite("weight"));
        }
        match displacements_m.iter().take(3).all(|&d| d == 0.0) {
            true => Ok(()),
            false => Err(SamplesError::SelfDisplacementNotZero),
        }
    }
}

#[cfg(test)]
mod tests;
