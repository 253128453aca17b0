//! Errors of the samples format (see [`super`]).

use core::fmt;

/// What can be wrong with a samples file or with a record given to the writer.
#[derive(Debug)]
#[non_exhaustive]
pub enum SamplesError {
    /// The file does not start with [`MAGIC`](crate::model::samples::MAGIC) or the trailer with [`END_MAGIC`](crate::model::samples::END_MAGIC).
    BadMagic,
    /// The file has another format version.
    UnsupportedVersion {
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        expected: u32,
    },
    /// The bytes end inside the header, inside a record or before the trailer.
    Truncated,
    /// The trailer's record count differs from the records read.
    CountMismatch {
        /// Count in the trailer.
        trailer: u64,
        /// Records read.
        records: u64,
    },
    /// The trailer's checksum differs from the records' FNV-1a 64.
    BadChecksum {
        /// Checksum in the trailer.
        expected: u64,
        /// Checksum of the records read.
        actual: u64,
    },
    /// A record's label is not a class index.
    LabelOutOfRange {
        /// The label.
        label: u16,
        /// M.
        classes: u32,
    },
    /// A NaN or infinite value (or a negative weight); the string says where.
    NonFinite(&'static str),
    /// Row 0 of the displacements (the supervoxel itself) is not zero.
    SelfDisplacementNotZero,
    /// A slice given to the encoder or decoder has the wrong length.
    BufferSize {
        /// Which slice.
        buffer: &'static str,
        /// Elements the header needs.
        expected: usize,
        /// Elements given.
        actual: usize,
    },
    /// The header disagrees with itself or with a model architecture; the string names the field.
    HeaderMismatch {
        /// Which field ("K", "M", "F = 9 + M", "class_map_nyu40").
        what: &'static str,
        /// Value expected.
        expected: u64,
        /// Value found.
        actual: u64,
    },
    /// The header is out of range (K or M zero, M above 255) or bytes follow the trailer.
    Malformed(&'static str),
    /// Reading or writing failed.
    #[cfg(feature = "std")]
    Io(std::io::Error),
}

impl fmt::Display for SamplesError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BadMagic => write!(f, "not an svseg samples file (bad magic)"),
            Self::UnsupportedVersion { found, expected } => {
                write!(
                    f,
                    "samples format version {found}, this build reads {expected}"
                )
            }
            Self::Truncated => write!(
                f,
                "samples file is truncated (partial record or no trailer)"
            ),
            Self::CountMismatch { trailer, records } => {
                write!(
                    f,
                    "trailer counts {trailer} records, the file holds {records}"
                )
            }
            Self::BadChecksum { expected, actual } => {
                write!(
                    f,
                    "records checksum {actual:#018x} != trailer {expected:#018x}"
                )
            }
            Self::LabelOutOfRange { label, classes } => {
                write!(f, "label {label} is not below the {classes} classes")
            }
            Self::NonFinite(what) => write!(f, "non-finite or negative value in {what}"),
            Self::SelfDisplacementNotZero => write!(f, "displacement row 0 (self) is not zero"),
            Self::BufferSize {
                buffer,
                expected,
                actual,
            } => write!(
                f,
                "{buffer} has {actual} values, the header needs {expected}"
            ),
            Self::HeaderMismatch {
                what,
                expected,
                actual,
            } => write!(f, "samples header {what} is {actual}, expected {expected}"),
            Self::Malformed(what) => write!(f, "malformed samples file: {what}"),
            #[cfg(feature = "std")]
            Self::Io(e) => write!(f, "{e}"),
        }
    }
}

impl core::error::Error for SamplesError {}
