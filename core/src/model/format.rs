//! The svseg weights file: `MAGIC` (8 bytes), then a postcard [`Header`] (format version first),
//! then the postcard [`Layers`] payload whose length and FNV-1a 64 checksum the header records.
//!
//! Everything the forward needs is in the file: layer widths, K, M, the class map to NYU40 ids,
//! the per-channel feature normalisation and the CRF parameters. Dense weights are stored
//! `inputs × outputs` row-major (`weight[i * outputs + o]`) with BatchNorm already folded in.
//! Inputs to the model (see [`super`]): displacement `centroid_0 − centroid_k` in metres (the
//! paper's `sc_0 − sc_k`), and per-neighbour features `[position xyz (m), colour rgb (0..1),
//! normal xyz, label distribution (M)]`. Version 3 adds the [`LabelPath`]; version 2 files
//! still load, as the paper's network (voxel counts, no residual path).

use super::architecture::Architecture;
use super::label_path::LabelPath;
use crate::segment::crf::CrfParams;
use alloc::vec::Vec;
use core::fmt;
use serde::{Deserialize, Serialize};

/// First bytes of every svseg weights file.
pub const MAGIC: [u8; 8] = *b"SVSEGWTS";

/// Version written by this build. Version 2 added [`Precision`], version 3 the [`LabelPath`].
pub const FORMAT_VERSION: u32 = 3;

/// Oldest version this build reads.
pub const OLDEST_READABLE_VERSION: u32 = 2;

/// How dense weights are stored. Biases, normalisation and CRF parameters are always f32.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Precision {
    /// 32-bit floats.
    #[default]
    F32,
    /// IEEE half floats (half the file size; weights are widened to f32 on load, so the forward
    /// is unchanged apart from the rounding of each weight to 11 significant bits).
    F16,
}

/// What can be wrong with a weights file.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum WeightsError {
    /// The bytes end before the header or the payload does.
    Truncated,
    /// The file does not start with [`MAGIC`].
    BadMagic,
    /// The file has a format version this build does not read.
    UnsupportedVersion {
        /// Version in the file.
        found: u32,
        /// Version this build writes (it reads [`OLDEST_READABLE_VERSION`] up to it).
        expected: u32,
    },
    /// A tensor or header field disagrees with the architecture; the string names it.
    ShapeMismatch {
        /// Which field (`"weight_net[2].weight"`, "class_map_nyu40", ...).
        what: &'static str,
        /// Elements the architecture needs.
        expected: usize,
        /// Elements found.
        actual: usize,
    },
    /// The payload checksum differs from the header's.
    BadChecksum {
        /// Checksum in the header.
        expected: u64,
        /// Checksum of the payload bytes.
        actual: u64,
    },
    /// The bytes are not a valid postcard encoding, or the values are out of range (negative or
    /// non-finite std, zero widths); the string says which.
    Malformed(&'static str),
}

impl fmt::Display for WeightsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WeightsError::Truncated => write!(f, "file is truncated"),
            WeightsError::BadMagic => write!(f, "not an svseg weights file (bad magic)"),
            WeightsError::UnsupportedVersion { found, expected } => {
                write!(
                    f,
                    "format version {found}, this build reads {OLDEST_READABLE_VERSION} to {expected}"
                )
            }
            WeightsError::ShapeMismatch {
                what,
                expected,
                actual,
            } => write!(f, "{what} has {actual} elements, expected {expected}"),
            WeightsError::BadChecksum { expected, actual } => {
                write!(
                    f,
                    "payload checksum {actual:#018x} != header {expected:#018x}"
                )
            }
            WeightsError::Malformed(what) => write!(f, "malformed: {what}"),
        }
    }
}

impl core::error::Error for WeightsError {}

/// Per-channel feature normalisation `(x − mean) / std`, applied by the model.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Normalisation {
    /// Mean per feature channel (F = 9 + M values).
    pub mean: Vec<f32>,
    /// Standard deviation per feature channel (positive).
    pub std: Vec<f32>,
}

/// The file header (after the magic).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Header {
    /// [`FORMAT_VERSION`] when written.
    pub version: u32,
    /// Layer widths, K and M.
    pub architecture: Architecture,
    /// NYU40 id of each of the M output classes.
    pub class_map_nyu40: Vec<u8>,
    /// Feature normalisation.
    pub normalisation: Normalisation,
    /// CRF parameters.
    pub crf: CrfParams,
    /// Bytes of the payload that follows the header.
    pub payload_len: u64,
    /// FNV-1a 64 of the payload bytes.
    pub payload_fnv1a64: u64,
    /// Storage of the dense weights in the payload.
    pub precision: Precision,
    /// How the label distribution is weighted and whether the residual path is on.
    pub label_path: LabelPath,
}

/// The header of format version 2 (no label path), read as [`LabelPath::default`].
#[derive(Deserialize)]
struct HeaderV2 {
    version: u32,
    architecture: Architecture,
    class_map_nyu40: Vec<u8>,
    normalisation: Normalisation,
    crf: CrfParams,
    payload_len: u64,
    payload_fnv1a64: u64,
    precision: Precision,
}

impl From<HeaderV2> for Header {
    fn from(h: HeaderV2) -> Self {
        Header {
            version: h.version,
            architecture: h.architecture,
            class_map_nyu40: h.class_map_nyu40,
            normalisation: h.normalisation,
            crf: h.crf,
            payload_len: h.payload_len,
            payload_fnv1a64: h.payload_fnv1a64,
            precision: h.precision,
            label_path: LabelPath::default(),
        }
    }
}

/// One dense layer with BatchNorm folded in.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Dense {
    /// `inputs × outputs` row-major.
    pub weight: Vec<f32>,
    /// One per output.
    pub bias: Vec<f32>,
}

/// The payload: every layer in forward order.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Layers {
    /// Weight-net layers (all followed by ReLU).
    pub weight_net: Vec<Dense>,
    /// MLP layers (ReLU after all but the last, the classifier).
    pub mlp: Vec<Dense>,
}

/// [`Dense`] with the weights stored as IEEE half floats, two little-endian bytes each (bytes,
/// because postcard would write `u16` as a varint of up to 3 bytes).
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
struct DenseF16 {
    weight_le: Vec<u8>,
    bias: Vec<f32>,
}

/// [`Layers`] in [`Precision::F16`].
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
struct LayersF16 {
    weight_net: Vec<DenseF16>,
    mlp: Vec<DenseF16>,
}

impl LayersF16 {
    fn narrow(layers: &Layers) -> Self {
        let narrow = |d: &Dense| DenseF16 {
            weight_le: d
                .weight
                .iter()
                .flat_map(|&w| half::f16::from_f32(w).to_le_bytes())
                .collect(),
            bias: d.bias.clone(),
        };
        LayersF16 {
            weight_net: layers.weight_net.iter().map(narrow).collect(),
            mlp: layers.mlp.iter().map(narrow).collect(),
        }
    }

    fn widen(self) -> Layers {
        let widen = |d: DenseF16| Dense {
            weight: d
                .weight_le
                .chunks_exact(2)
                .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
                .collect(),
            bias: d.bias,
        };
        Layers {
            weight_net: self.weight_net.into_iter().map(widen).collect(),
            mlp: self.mlp.into_iter().map(widen).collect(),
        }
    }
}

/// A whole weights file in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelWeights {
    /// Layer widths, K and M.
    pub architecture: Architecture,
    /// NYU40 id of each output class.
    pub class_map_nyu40: Vec<u8>,
    /// Feature normalisation.
    pub normalisation: Normalisation,
    /// CRF parameters.
    pub crf: CrfParams,
    /// Label weighting and residual path.
    pub label_path: LabelPath,
    /// The layers.
    pub layers: Layers,
}

/// FNV-1a 64-bit hash (the payload checksum).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn decode_error(e: postcard::Error) -> WeightsError {
    match e {
        postcard::Error::DeserializeUnexpectedEnd => WeightsError::Truncated,
        _ => WeightsError::Malformed("postcard decoding failed"),
    }
}

impl ModelWeights {
    /// Checks every size against the architecture and the value ranges.
    pub fn validate(&self) -> Result<(), WeightsError> {
        let arch = &self.architecture;
        arch.validate()?;
        let f = arch.features();
        shape(
            "class_map_nyu40",
            arch.classes(),
            self.class_map_nyu40.len(),
        )?;
        shape("normalisation.mean", f, self.normalisation.mean.len())?;
        shape("normalisation.std", f, self.normalisation.std.len())?;
        let std_ok = self
            .normalisation
            .std
            .iter()
            .all(|s| s.is_finite() && *s > 0.0);
        if !std_ok || !self.normalisation.mean.iter().all(|m| m.is_finite()) {
            return Err(WeightsError::Malformed(
                "normalisation not finite and positive",
            ));
        }
        self.crf.validate()?;
        self.label_path.validate()?;
        check_layers(
            "weight_net",
            &arch.weight_net_widths,
            &self.layers.weight_net,
        )?;
        check_layers("mlp", &arch.mlp_widths, &self.layers.mlp)
    }

    /// Encodes the file with f32 weights (validated first).
    pub fn to_bytes(&self) -> Result<Vec<u8>, WeightsError> {
        self.to_bytes_with(Precision::F32)
    }

    /// Encodes the file with the dense weights in `precision` (validated first).
    pub fn to_bytes_with(&self, precision: Precision) -> Result<Vec<u8>, WeightsError> {
        self.validate()?;
        self.encode_unchecked(precision)
    }

    /// Encodes without validation (tests write corrupt files with it).
    fn encode_unchecked(&self, precision: Precision) -> Result<Vec<u8>, WeightsError> {
        let payload = match precision {
            Precision::F32 => postcard::to_allocvec(&self.layers),
            Precision::F16 => postcard::to_allocvec(&LayersF16::narrow(&self.layers)),
        }
        .map_err(|_| WeightsError::Malformed("postcard encoding failed"))?;
        let header = Header {
            version: FORMAT_VERSION,
            architecture: self.architecture.clone(),
            class_map_nyu40: self.class_map_nyu40.clone(),
            normalisation: self.normalisation.clone(),
            crf: self.crf,
            payload_len: payload.len() as u64,
            payload_fnv1a64: fnv1a64(&payload),
            precision,
            label_path: self.label_path,
        };
        let mut out = Vec::from(MAGIC);
        out.extend(
            postcard::to_allocvec(&header)
                .map_err(|_| WeightsError::Malformed("postcard encoding failed"))?,
        );
        out.extend(payload);
        Ok(out)
    }

    /// Reads only the header (for inspection) and returns it with the payload bytes.
    pub fn read_header(bytes: &[u8]) -> Result<(Header, &[u8]), WeightsError> {
        let body = match bytes.split_at_checked(MAGIC.len()) {
            Some((magic, body)) if magic == MAGIC => body,
            Some(_) => return Err(WeightsError::BadMagic),
            None if MAGIC.starts_with(bytes) => return Err(WeightsError::Truncated),
            None => return Err(WeightsError::BadMagic),
        };
        let (version, _) = postcard::take_from_bytes::<u32>(body).map_err(decode_error)?;
        match version {
            FORMAT_VERSION => postcard::take_from_bytes::<Header>(body).map_err(decode_error),
            2 => postcard::take_from_bytes::<HeaderV2>(body)
                .map(|(h, payload)| (h.into(), payload))
                .map_err(decode_error),
            found => Err(WeightsError::UnsupportedVersion {
                found,
                expected: FORMAT_VERSION,
            }),
        }
    }

    /// Decodes and validates a file from bytes (no `std` needed).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, WeightsError> {
        let (header, payload) = Self::read_header(bytes)?;
        let len = usize::try_from(header.payload_len).map_err(|_| WeightsError::Truncated)?;
        let payload = match payload.len().cmp(&len) {
            core::cmp::Ordering::Less => return Err(WeightsError::Truncated),
            core::cmp::Ordering::Greater => {
                return Err(WeightsError::Malformed("bytes after the payload"))
            }
            core::cmp::Ordering::Equal => payload,
        };
        let actual = fnv1a64(payload);
        if actual != header.payload_fnv1a64 {
            return Err(WeightsError::BadChecksum {
                expected: header.payload_fnv1a64,
                actual,
            });
        }
        let layers = match header.precision {
            Precision::F32 => postcard::from_bytes::<Layers>(payload).map_err(decode_error)?,
            Precision::F16 => postcard::from_bytes::<LayersF16>(payload)
                .map_err(decode_error)?
                .widen(),
        };
        let weights = ModelWeights {
            architecture: header.architecture,
            class_map_nyu40: header.class_map_nyu40,
            normalisation: header.normalisation,
            crf: header.crf,
            label_path: header.label_path,
            layers,
        };
        weights.validate()?;
        Ok(weights)
    }
}

fn shape(what: &'static str, expected: usize, actual: usize) -> Result<(), WeightsError> {
    if expected == actual {
        Ok(())
    } else {
        Err(WeightsError::ShapeMismatch {
            what,
            expected,
            actual,
        })
    }
}

/// Each layer `i` maps `widths[i]` to `widths[i + 1]`.
fn check_layers(what: &'static str, widths: &[u32], layers: &[Dense]) -> Result<(), WeightsError> {
    shape(what, widths.len().saturating_sub(1), layers.len())?;
    for (pair, layer) in widths.windows(2).zip(layers) {
        let (inputs, outputs) = (pair[0] as usize, pair[1] as usize);
        shape(what, inputs * outputs, layer.weight.len())?;
        shape(what, outputs, layer.bias.len())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests;
