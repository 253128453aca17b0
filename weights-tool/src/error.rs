//! Errors of the weights tool; each names the file it concerns.

use std::path::PathBuf;

/// Result alias of the weights tool.
pub type Result<T> = std::result::Result<T, ToolError>;

/// What can go wrong while converting, inspecting or verifying weights.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A safetensors file could not be parsed.
    #[error("{path}: not a safetensors file: {message}")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// A tensor is missing, has an unsupported dtype or the wrong shape.
    #[error("{path}: tensor `{name}`: {problem}")]
    Tensor {
        /// The file.
        path: PathBuf,
        /// The tensor name.
        name: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The file extension says neither `.safetensors` nor `.npz`.
    #[error("{0}: unknown input format (expected .safetensors or .npz)")]
    UnknownFormat(PathBuf),
    /// The converted or loaded weights are invalid for svseg-core.
    #[error("{path}: {source}")]
    Core {
        /// The file.
        path: PathBuf,
        /// The core error.
        source: svseg_core::Error,
    },
    /// A samples file is unreadable, truncated, corrupt or does not fit the model.
    #[error("{path}: {source}")]
    Samples {
        /// The file.
        path: PathBuf,
        /// The samples error.
        source: svseg_core::model::SamplesError,
    },
    /// A tensor operation of the trainer failed.
    #[error("training: {0}")]
    Candle(#[from] candle_core::Error),
    /// Training options or data that cannot train a model.
    #[error("training: {0}")]
    InvalidTraining(String),
}
