//! The one error type of svseg-core.

use core::fmt;

/// Result alias used by every fallible function of the core.
pub type Result<T> = core::result::Result<T, Error>;

/// Everything that can go wrong in the core. Library code never panics on input data; it returns
/// one of these and leaves the map as it was.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// An image buffer does not have `width * height` elements for the frame's intrinsics.
    ImageSize {
        /// Which image ("depth", "colour", "labels", ...).
        image: &'static str,
        /// Elements expected from the intrinsics.
        expected: usize,
        /// Elements given.
        actual: usize,
    },
    /// Intrinsics with a non-positive or non-finite focal length or an empty image.
    InvalidIntrinsics,
    /// A pose with a NaN or infinite component.
    NonFinitePose,
    /// A configuration value outside its documented range; the string names the field.
    InvalidConfig(&'static str),
    /// The allocator could not provide the fixed-capacity storage asked for at construction.
    OutOfMemory,
    /// The configuration's fixed storage ([`crate::MemoryBudget`]) exceeds
    /// `Config::memory_limit_bytes`; nothing was allocated.
    MemoryBudget {
        /// Bytes the configuration needs.
        needed_bytes: u64,
        /// The limit.
        limit_bytes: u64,
    },
    /// A caller buffer (model input/output, CRF graph) has the wrong number of elements.
    BufferSize {
        /// Which buffer ("displacements", "features", "probabilities", ...).
        buffer: &'static str,
        /// Elements expected from the model's sizes and the batch.
        expected: usize,
        /// Elements given.
        actual: usize,
    },
    /// A batch larger than the workspace was sized for at construction.
    BatchTooLarge {
        /// Rows (supervoxels) asked for.
        batch: usize,
        /// Rows the workspace holds.
        capacity: usize,
    },
    /// A weights file could not be loaded.
    Weights(crate::model::format::WeightsError),
    /// The mode runs the Supervoxel-CNN but no model was given; the string names the mode.
    ModelRequired(&'static str),
    /// The model does not fit the configuration; the string says what differs.
    ModelMismatch(&'static str),
    /// A GPU operation failed after the device was opened (device lost, a mapping or validation
    /// error); the string says which. The map keeps every frame integrated before it; the
    /// failing frame may be partly integrated, so continue with a new engine.
    Gpu(&'static str),
    /// The block store of eviction failed or held a bad record; the string says which.
    /// Policy: a block whose record could not be written stays in the map; a frame reaching a
    /// block that could not be read back is not integrated; nothing in the map or the store is
    /// lost.
    Store(&'static str),
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::ImageSize {
                image,
                expected,
                actual,
            } => write!(
                f,
                "{image} image has {actual} pixels but the intrinsics need {expected}"
            ),
            Error::InvalidIntrinsics => write!(f, "intrinsics are not finite and positive"),
            Error::NonFinitePose => write!(f, "pose has a NaN or infinite component"),
            Error::InvalidConfig(field) => write!(f, "configuration value out of range: {field}"),
            Error::OutOfMemory => write!(f, "could not allocate the fixed-capacity storage"),
            Error::MemoryBudget {
                needed_bytes,
                limit_bytes,
            } => write!(
                f,
                "the configuration needs {needed_bytes} bytes ({:.1} MiB) of fixed storage, above \
                 the limit of {limit_bytes} bytes ({:.1} MiB, Config::memory_limit_bytes): lower \
                 the capacities or raise the limit",
                *needed_bytes as f64 / 1048576.0,
                *limit_bytes as f64 / 1048576.0
            ),
            Error::BufferSize {
                buffer,
                expected,
                actual,
            } => write!(
                f,
                "{buffer} buffer has {actual} elements but {expected} are needed"
            ),
            Error::BatchTooLarge { batch, capacity } => write!(
                f,
                "batch of {batch} supervoxels exceeds the workspace capacity {capacity}"
            ),
            Error::Weights(e) => write!(f, "weights: {e}"),
            Error::ModelRequired(mode) => write!(f, "mode {mode} needs a Supervoxel-CNN model"),
            Error::ModelMismatch(what) => write!(f, "model does not fit the configuration: {what}"),
            Error::Gpu(what) => write!(f, "GPU: {what}"),
            Error::Store(what) => write!(f, "block store: {what}"),
        }
    }
}

impl core::error::Error for Error {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Error::Weights(e) => Some(e),
            _ => None,
        }
    }
}

impl From<crate::model::format::WeightsError> for Error {
    fn from(e: crate::model::format::WeightsError) -> Self {
        Error::Weights(e)
    }
}
