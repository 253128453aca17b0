//! `svseg-weights`: convert trained Supervoxel-CNN weights into svseg's postcard format,
//! inspect and verify them, and train new ones.
//!
//! The weight format and the converters arrive with the SVConv issue; until then the binary
//! builds, parses its command line and says plainly that no subcommand is implemented yet.

use clap::Parser;

/// Command line of `svseg-weights`.
#[derive(Parser)]
#[command(name = "svseg-weights", version, about)]
struct Cli {
    /// Subcommand name (convert, inspect, verify, train).
    command: Option<String>,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let what = cli.command.as_deref().unwrap_or("(none)");
    eprintln!(
        "svseg-weights: '{what}' is not available yet; weight conversion, inspection, \
         verification and training are not implemented in this version."
    );
    std::process::ExitCode::from(2)
}
