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
    /// Score predictions against labelled GT points (ScanNet protocol) and write a report.
    Eval(svseg_runtime::cli::eval::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result: svseg_runtime::cli::CliResult = match cli.command {
        Command::Eval(args) => svseg_runtime::cli::eval::run(&args),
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
