//! The one error type of the dataset readers. Every variant names the file it concerns so a
//! failing frame of a long sequence can be found without a debugger.

use std::path::PathBuf;

/// Why a sequence could not be opened or a frame could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// A file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// A PNG image could not be decoded (truncated, corrupt, ...).
    #[error("{path}: PNG decoding failed: {source}")]
    Png {
        /// The image file.
        path: PathBuf,
        /// The decoder's error.
        source: png::DecodingError,
    },
    /// A JPEG image could not be decoded.
    #[error("{path}: JPEG decoding failed: {source}")]
    Jpeg {
        /// The image file (or the `.sens` file holding it).
        path: PathBuf,
        /// The decoder's error.
        source: zune_jpeg::errors::DecodeErrors,
    },
    /// An image has a pixel format the reader does not accept (e.g. 8-bit depth).
    #[error("{path}: expected a {expected} image, found {found}")]
    PixelFormat {
        /// The image file.
        path: PathBuf,
        /// What the reader needs.
        expected: &'static str,
        /// What the file holds.
        found: String,
    },
    /// An image's size disagrees with the intrinsics (or with the sequence's first frame).
    #[error("{path}: image is {}x{}, expected {}x{}", actual.0, actual.1, expected.0, expected.1)]
    ImageSize {
        /// The image file.
        path: PathBuf,
        /// Expected (width, height), pixels.
        expected: (u32, u32),
        /// Found (width, height), pixels.
        actual: (u32, u32),
    },
    /// An image header (or a stream's intrinsics) gives more pixels than the readers decode
    /// (`MAX_IMAGE_PIXELS`); refused before any pixel buffer is allocated.
    #[error(
        "{path}: image is {width}x{height}, more than the {max_pixels} pixels a frame may have"
    )]
    ImageTooLarge {
        /// The image file (or the file giving the stream's size).
        path: PathBuf,
        /// Width from the header, pixels.
        width: u32,
        /// Height from the header, pixels.
        height: u32,
        /// The cap, pixels.
        max_pixels: usize,
    },
    /// A frame has no pose file (or no pose entry in the trajectory).
    #[error("{path}: missing pose")]
    MissingPose {
        /// The pose file that is missing, or the trajectory file lacking the entry.
        path: PathBuf,
    },
    /// A pose holds NaN or infinity (ScanNet writes `-inf` for lost tracking; callers may skip
    /// such frames).
    #[error("{path}: pose is not finite")]
    NonFinitePose {
        /// The pose file.
        path: PathBuf,
    },
    /// A pose whose translation is beyond `MAX_TRANSLATION_M` (no indoor stream spans that
    /// far; larger values are corrupt and would not even fit an f32 pose at 1e39).
    #[error(
        "{path}: pose translation {translation_m:e} m is beyond the {max_m:e} m a stream may span"
    )]
    PoseOutOfRange {
        /// The pose file.
        path: PathBuf,
        /// Largest absolute translation component, metres.
        translation_m: f64,
        /// The bound, metres.
        max_m: f64,
    },
    /// Intrinsics that no camera has: non-finite, a principal point outside the image or a
    /// focal length outside `FOCAL_RANGE_WIDTHS` of the width. An error for the whole stream.
    #[error(
        "{path}: implausible intrinsics fx {} fy {} cx {} cy {} for {}x{}: {reason}",
        intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, intrinsics.width,
        intrinsics.height
    )]
    ImplausibleIntrinsics {
        /// The file giving them.
        path: PathBuf,
        /// What was read.
        intrinsics: svseg_core::Intrinsics,
        /// Which rule failed.
        reason: &'static str,
    },
    /// A pose is not a rigid transform.
    #[error("{path}: pose is not rigid (deviation {deviation:.3e}: {reason})")]
    NonRigidPose {
        /// The pose file.
        path: PathBuf,
        /// Largest deviation found.
        deviation: f64,
        /// Which check failed.
        reason: &'static str,
    },
    /// A text file (matrix, list, trajectory, JSON) could not be parsed.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number, 0 when not line-based.
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// A `.sens` file has a version other than 4.
    #[error("{path}: .sens version {found}, only version 4 is supported")]
    SensVersion {
        /// The `.sens` file.
        path: PathBuf,
        /// Version found in the header.
        found: u32,
    },
    /// A `.sens` file uses a compression this reader does not decode.
    #[error("{path}: .sens compression colour {colour} / depth {depth}; need 2 (jpeg) / 1 (zlib)")]
    SensCompression {
        /// The `.sens` file.
        path: PathBuf,
        /// Colour compression id.
        colour: i32,
        /// Depth compression id.
        depth: i32,
    },
    /// A `.sens` file ends before the header or a frame is complete.
    #[error(
        "{path}: .sens file is truncated in {part} (needed {needed} more bytes at offset {offset})"
    )]
    SensTruncated {
        /// The `.sens` file.
        path: PathBuf,
        /// `"header"` or `"frame N"`.
        part: String,
        /// File offset where the short read started.
        offset: u64,
        /// Bytes that were needed there.
        needed: u64,
    },
    /// A `.sens` depth blob is not a zlib stream of `width * height` 16-bit values.
    #[error("{path}: frame {frame}: bad depth blob: {reason}")]
    SensDepth {
        /// The `.sens` file.
        path: PathBuf,
        /// Frame index.
        frame: usize,
        /// What was wrong (inflate error or size).
        reason: String,
    },
    /// The folder or file matches none of the supported layouts.
    #[error(
        "{path}: not a recognised RGB-D dataset (ScanNet export or .sens, 7-Scenes, ICL-NUIM, TUM)"
    )]
    UnknownFormat {
        /// The path given.
        path: PathBuf,
    },
    /// A sequence holds no frames.
    #[error("{path}: no frames found")]
    Empty {
        /// The sequence path.
        path: PathBuf,
    },
    /// A frame index past the end of the sequence.
    #[error("{path}: frame {index} out of range (sequence has {len})")]
    FrameIndex {
        /// The sequence path.
        path: PathBuf,
        /// Requested index.
        index: usize,
        /// Frame count.
        len: usize,
    },
    /// A 16-bit class-id image read without a label map holds an id above 255 (class ids are
    /// bytes; ScanNet's `label-filt/` ids need `--label-map`).
    #[error("{path}: label id {id} does not fit 0..=255 (a 16-bit id image needs a label map)")]
    LabelOutOfRange {
        /// The label image.
        path: PathBuf,
        /// The first id found above 255.
        id: u16,
    },
    /// A label image holds a ScanNet id the mapping does not know.
    #[error("{path}: label id {id} is not in the ScanNet-to-NYU40 mapping")]
    UnmappedLabel {
        /// The label image.
        path: PathBuf,
        /// The unknown ScanNet id.
        id: u16,
    },
}

impl DatasetError {
    /// True when only this frame's pose is unusable (ScanNet marks lost tracking with `-inf`):
    /// a caller can skip the frame and go on with the next.
    pub fn is_lost_tracking(&self) -> bool {
        matches!(self, DatasetError::NonFinitePose { .. })
    }

    /// Wraps an I/O error with its file.
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        DatasetError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A parse error at `line` of `path`.
    pub(crate) fn parse(path: &std::path::Path, line: usize, message: impl Into<String>) -> Self {
        DatasetError::Parse {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }
}
