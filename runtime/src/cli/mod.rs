//! One file per `svseg` subcommand: each has an `Args` (clap) and a `run` that returns a
//! [`CliResult`]; `main.rs` only dispatches.

pub mod collect;
pub mod compare;
pub mod demo;
pub mod eval;
pub mod eval_trajectory;
pub mod fuse;
pub mod render;
pub mod run;
pub mod segmenter_report;
pub mod supervoxels;
pub mod synth;

/// Error of a subcommand; printed by `main` with its source chain.
pub type CliError = Box<dyn std::error::Error + Send + Sync>;

/// Result of a subcommand.
pub type CliResult = Result<(), CliError>;
