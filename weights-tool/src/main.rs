//! `svseg-weights`: convert a PyTorch `state_dict` (safetensors or `.npz`) of the reference
//! Supervoxel-CNN into svseg's postcard weights file, inspect a file, verify it on test vectors.

use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use svseg_core::model::{Model, ModelWeights};
use svseg_weights::{compare, convert_state_dict, read_tensors, read_vectors, ConvertOptions};
use svseg_weights::{Result, ToolError};

/// Command line of `svseg-weights`.
#[derive(Parser)]
#[command(name = "svseg-weights", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Convert a state_dict (.safetensors or .npz) into an svseg weights file.
    Convert {
        /// Input state_dict; the extension selects the reader.
        input: PathBuf,
        /// Output weights file.
        #[arg(short, long)]
        output: PathBuf,
        /// BatchNorm epsilon used in training.
        #[arg(long, default_value_t = 1e-5)]
        bn_eps: f64,
        /// Mean-field CRF iterations to store.
        #[arg(long, default_value_t = 10)]
        crf_iterations: u32,
    },
    /// Print architecture, parameter count, class map and CRF parameters.
    Inspect {
        /// Weights file.
        weights: PathBuf,
    },
    /// Run stored test vectors and compare (exit code 1 on mismatch).
    Verify {
        /// Weights file.
        weights: PathBuf,
        /// Test vectors (.npz with displacements, features, probabilities).
        vectors: PathBuf,
        /// Largest relative error accepted per probability.
        #[arg(long, default_value_t = 1e-4)]
        tolerance: f64,
    },
}

fn read(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|source| ToolError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn load(path: &Path) -> Result<ModelWeights> {
    ModelWeights::from_bytes(&read(path)?).map_err(|e| ToolError::Core {
        path: path.to_path_buf(),
        source: e.into(),
    })
}

fn run(command: Command) -> Result<bool> {
    match command {
        Command::Convert {
            input,
            output,
            bn_eps,
            crf_iterations,
        } => {
            let mut options = ConvertOptions {
                bn_eps,
                ..ConvertOptions::default()
            };
            options.crf.iterations = crf_iterations;
            let weights = convert_state_dict(&read_tensors(&input)?, &options)?;
            let bytes = weights.to_bytes().map_err(|e| ToolError::Core {
                path: output.clone(),
                source: e.into(),
            })?;
            std::fs::write(&output, &bytes).map_err(|source| ToolError::Io {
                path: output.clone(),
                source,
            })?;
            let params = weights.architecture.parameter_count();
            println!(
                "{}: {params} parameters, {} bytes",
                output.display(),
                bytes.len()
            );
            Ok(true)
        }
        Command::Inspect { weights } => {
            let w = load(&weights)?;
            let a = &w.architecture;
            println!("file:          {}", weights.display());
            println!("K neighbours:  {}", a.k_neighbours);
            println!("classes (M):   {}", a.classes);
            println!("weight net:    {:?}", a.weight_net_widths);
            println!("mlp:           {:?}", a.mlp_widths);
            println!("parameters:    {}", a.parameter_count());
            println!("MACs/sv:       {}", a.macs_per_supervoxel());
            println!("class map:     {:?} (NYU40 ids)", w.class_map_nyu40);
            println!("feature mean:  {:?}", w.normalisation.mean);
            println!("feature std:   {:?}", w.normalisation.std);
            println!("crf:           {:?}", w.crf);
            Ok(true)
        }
        Command::Verify {
            weights,
            vectors,
            tolerance,
        } => {
            let model = Model::new(&load(&weights)?).map_err(|source| ToolError::Core {
                path: weights.clone(),
                source,
            })?;
            let cmp = compare(&model, &read_vectors(&vectors)?, &vectors)?;
            let ok = cmp.passes(tolerance);
            println!(
                "{}: {} rows on {}, max relative error {:.3e} (tolerance {tolerance:.1e}), \
                 {} argmax mismatches: {}",
                vectors.display(),
                cmp.rows,
                model.kernel().name(),
                cmp.max_relative_error,
                cmp.argmax_mismatches,
                if ok { "PASS" } else { "FAIL" }
            );
            Ok(ok)
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse().command) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("svseg-weights: {e}");
            ExitCode::from(2)
        }
    }
}
