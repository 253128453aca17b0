//! One file per `svseg` subcommand: each has an `Args` (clap) and a `run` that returns a
//! [`CliResult`]; `main.rs` only dispatches.

/// Result of a subcommand; errors are printed by `main` with their source chain.
pub type CliResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

pub mod render;
pub mod synth;
