//! The `svseg` command line. Each subcommand lives in `svseg_runtime::cli::<name>`.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// svseg: online 3D semantic segmentation of RGB-D streams.
#[derive(Parser)]
#[command(name = "svseg", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a procedural room (named by a seed) to a labelled RGB-D stream.
    Synth(svseg_runtime::cli::synth::Args),
    /// Render a labelled scan to a labelled RGB-D stream by surfel splatting.
    Render(svseg_runtime::cli::render::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result: svseg_runtime::cli::CliResult = match cli.command {
        Command::Synth(args) => svseg_runtime::cli::synth::run(&args),
        Command::Render(args) => svseg_runtime::cli::render::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("svseg: error: {e}");
            let mut source = e.source();
            while let Some(s) = source {
                eprintln!("  caused by: {s}");
                source = s.source();
            }
            ExitCode::FAILURE
        }
    }
}
