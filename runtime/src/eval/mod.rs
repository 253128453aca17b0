//! Scoring a semantic reconstruction against labelled ground-truth points, the ScanNet way.
//!
//! The stages, one per file: [`classes`] (which ids are scored, their names and colours),
//! [`label_files`] (benchmark txt and npy label arrays), [`predict`] (a label per GT point
//! from a voxel map, a label array or a labelled PLY),
//! [`confusion`] (one matrix over any number of scenes and the figures derived from it),
//! [`report`] (Markdown table, CSV, JSON), [`plots`] (PNG charts), [`raster`] (a software
//! rasteriser for labelled meshes and points) and [`pictures`] (PNG views of the labelled map);
//! [`trajectory`] scores camera trajectories (ATE, RPE).
//!
//! ```no_run
//! use svseg_runtime::eval::{ClassList, Confusion, predict};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let classes = ClassList::scannet20();
//! let gt = svseg_runtime::points::read_points("scene_vert_all.npy".as_ref())?;
//! let pred = predict::read_prediction("scene.txt".as_ref(), &gt, 0.05)?;
//! let mut confusion = Confusion::new(&classes);
//! confusion.accumulate("scene.txt".as_ref(), &gt.labels, &pred)?;
//! println!("mIoU {:.3}", confusion.metrics().miou);
//! # Ok(()) }
//! ```

pub mod classes;
pub mod confusion;
pub mod label_files;
pub mod pictures;
pub mod plots;
pub mod predict;
pub mod raster;
pub mod report;
pub mod trajectory;

pub use classes::{ClassInfo, ClassList, InvalidClass};
pub use confusion::{ClassMetrics, Confusion, Invented, Metrics};

use std::path::PathBuf;

/// Why an evaluation could not be done.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Ground truth or a labelled PLY prediction could not be read.
    #[error(transparent)]
    Points(#[from] crate::points::PointsError),
    /// The prediction has a different number of labels than the ground truth has points.
    #[error("{path}: {pred} predicted labels for {gt} ground-truth points")]
    LengthMismatch {
        /// The prediction file.
        path: PathBuf,
        /// Ground-truth points.
        gt: usize,
        /// Predicted labels.
        pred: usize,
    },
    /// A benchmark txt line that is not one non-negative integer.
    #[error("{path}:{line}: expected one integer label id, found {text:?}")]
    BadLabelLine {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The offending line (trimmed).
        text: String,
    },
    /// A class-list line that cannot be parsed or repeats an id (line 0: the file as a whole).
    #[error("{path}:{line}: bad class-list line: {message}")]
    BadClassLine {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A prediction path of no known kind (npy, txt, ply).
    #[error("{path}: not a known prediction format (.npy, .txt, .ply)")]
    UnknownPredictionFormat {
        /// The path.
        path: PathBuf,
    },
    /// A transfer radius outside `predict::TRANSFER_RADIUS_RANGE_M`.
    #[error("transfer radius {radius_m} m is outside 1e-4..=1 m")]
    InvalidRadius {
        /// The radius given, metres.
        radius_m: f32,
    },
    /// A plot could not be drawn or saved.
    #[error("{path}: cannot draw the plot: {message}")]
    Plot {
        /// The PNG file.
        path: PathBuf,
        /// What plotters said.
        message: String,
    },
}

/// Result of the evaluation stages.
pub type Result<T> = std::result::Result<T, EvalError>;

/// Wraps an I/O error with the file it concerns.
pub(crate) fn io_error(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> EvalError + '_ {
    move |source| EvalError::Io {
        path: path.into(),
        source,
    }
}
