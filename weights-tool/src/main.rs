//! `svseg-weights`: convert a PyTorch `state_dict` (safetensors or `.npz`) of the reference
//! Supervoxel-CNN into svseg's postcard weights file, inspect a file, verify it on test vectors,
//! train a model on samples files.

use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use svseg_core::model::format::Precision;
use svseg_core::model::{Architecture, Model, ModelWeights};
use svseg_weights::train::context::add_context_conflicts;
use svseg_weights::train::{export, label_distribution_accuracy, Dataset, EpochReport};
use svseg_weights::train::{Loss, Progress, TrainOptions};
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
    /// Train the Supervoxel-CNN (the paper's network for the samples' K and M) on samples files.
    Train(TrainArgs),
    /// Set the residual label path's α of a weights file (how far the network defers to its
    /// label input, chosen on validation data), keeping every layer.
    SetAlpha {
        /// Weights file.
        input: PathBuf,
        /// Output weights file.
        #[arg(short, long)]
        output: PathBuf,
        /// α (finite, ≥ 0; 0 turns the residual path off).
        #[arg(long)]
        alpha: f32,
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

/// Arguments of `svseg-weights train` (defaults follow the paper, §4.3).
#[derive(clap::Args)]
struct TrainArgs {
    /// Samples files written by `svseg collect`, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    samples: Vec<PathBuf>,
    /// Output weights file (postcard).
    #[arg(long)]
    out: PathBuf,
    /// Also write a safetensors state_dict (convert.rs's tensor names).
    #[arg(long)]
    safetensors: Option<PathBuf>,
    /// Passes over the training split.
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    /// Records per Adam step.
    #[arg(long, default_value_t = 16)]
    batch: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Loss on the softmax output.
    #[arg(long, value_enum, default_value_t = Loss::Hinge)]
    loss: Loss,
    /// Clamp each gradient element to [-clip, clip].
    #[arg(long, default_value_t = 0.5)]
    clip: f64,
    /// Seed of the split, initialisation, shuffles and rotations.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Fraction of records kept for validation.
    #[arg(long, default_value_t = 0.1)]
    val_fraction: f64,
    /// Directory for a checkpoint `epoch-NN.svw` after each epoch.
    #[arg(long)]
    checkpoint_dir: Option<PathBuf>,
    /// Threads of the tensor kernels (1 makes runs reproducible bit for bit).
    #[arg(long)]
    threads: Option<usize>,
    /// Weight each record by the inverse square root of its class frequency.
    #[arg(long)]
    balance_classes: bool,
    /// Add a context-conflict copy of this fraction of the decisive records (see
    /// `train::context`; for the label-only ablations). 0 adds none.
    #[arg(long, default_value_t = 0.0)]
    context_conflicts: f64,
    /// Keep the epoch with the best validation accuracy (not the last).
    #[arg(long)]
    keep_best: bool,
    /// Train without the residual label path (the paper's network; an ablation).
    #[arg(long)]
    no_residual: bool,
    /// Storage of the dense weights in the output file (f16 halves its size).
    #[arg(long, value_enum, default_value_t = PrecisionArg::F32)]
    precision: PrecisionArg,
}

/// `--precision` values.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum PrecisionArg {
    /// 32-bit floats.
    F32,
    /// IEEE half floats.
    F16,
}

impl From<PrecisionArg> for Precision {
    fn from(p: PrecisionArg) -> Self {
        match p {
            PrecisionArg::F32 => Precision::F32,
            PrecisionArg::F16 => Precision::F16,
        }
    }
}

/// Draws the trainer's progress with indicatif and prints one line per epoch.
struct Bar(ProgressBar);

impl Progress for Bar {
    fn batch(&mut self, epoch: usize, done: usize, total: usize, loss: f32) {
        self.0.set_length(total as u64);
        self.0.set_position(done as u64);
        self.0.set_message(format!("epoch {epoch} loss {loss:.4}"));
    }

    fn epoch(&mut self, r: &EpochReport) {
        // `println` of a hidden bar (output not a terminal) prints nothing; suspend always does.
        self.0.suspend(|| {
            println!(
                "epoch {:>2}: train loss {:.4}, validation accuracy {:.2} %, {:.0} samples/s",
                r.epoch,
                r.train_loss,
                100.0 * r.validation_accuracy,
                r.samples_per_s
            )
        });
    }
}

fn train_command(args: TrainArgs) -> Result<bool> {
    let mut dataset = Dataset::load(&args.samples)?;
    if args.context_conflicts > 0.0 {
        let added = add_context_conflicts(&mut dataset, args.context_conflicts, args.seed);
        println!("{added} context-conflict records added");
    }
    if args.balance_classes {
        let factors = dataset.balance_classes();
        println!("class weights: {factors:.2?}");
    }
    let header = &dataset.header;
    let architecture = Architecture::paper(header.k, header.classes);
    let options = TrainOptions {
        epochs: args.epochs,
        batch: args.batch,
        lr: args.lr,
        loss: args.loss,
        clip: args.clip,
        seed: args.seed,
        val_fraction: args.val_fraction,
        checkpoint_dir: args.checkpoint_dir,
        keep_best: args.keep_best,
        residual: !args.no_residual,
    };
    if let Some(dir) = &options.checkpoint_dir {
        std::fs::create_dir_all(dir).map_err(|source| ToolError::Io {
            path: dir.clone(),
            source,
        })?;
    }
    println!(
        "{} samples, K = {}, M = {}, {} parameters",
        dataset.len(),
        header.k,
        header.classes,
        architecture.parameter_count()
    );
    let style = ProgressStyle::with_template("{bar:40} {pos}/{len} {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    let mut bar = Bar(ProgressBar::new(0).with_style(style));
    let trained = svseg_weights::train::train(&dataset, &architecture, &options, &mut bar)?;
    bar.0.finish_and_clear();
    let baseline = label_distribution_accuracy(&dataset, &trained.validation);
    println!(
        "label-distribution argmax on the validation split: {:.2} %",
        100.0 * baseline
    );
    let bytes = export::write_model(&args.out, &trained.weights, args.precision.into())?;
    println!("{}: {bytes} bytes", args.out.display());
    if let Some(path) = &args.safetensors {
        export::write_safetensors(path, &trained.weights)?;
        println!("{}", path.display());
    }
    Ok(true)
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
        Command::Train(args) => train_command(args),
        Command::SetAlpha {
            input,
            output,
            alpha,
        } => {
            let bytes = read(&input)?;
            let core_error = |e: svseg_core::model::WeightsError| ToolError::Core {
                path: input.clone(),
                source: e.into(),
            };
            let (header, _) = ModelWeights::read_header(&bytes).map_err(core_error)?;
            let mut w = ModelWeights::from_bytes(&bytes).map_err(core_error)?;
            w.label_path.residual_alpha = alpha;
            let written = export::write_model(&output, &w, header.precision)?;
            println!(
                "{}: residual alpha {alpha}, {written} bytes",
                output.display()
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
            println!(
                "label path:    {:?}, residual alpha {}",
                w.label_path.weighting, w.label_path.residual_alpha
            );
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
    let cli = Cli::parse();
    if let Command::Train(TrainArgs {
        threads: Some(n), ..
    }) = &cli.command
    {
        // Before any thread starts: rayon's pool and candle's kernels read this variable.
        std::env::set_var("RAYON_NUM_THREADS", n.to_string());
    }
    match run(cli.command) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("svseg-weights: {e}");
            ExitCode::from(2)
        }
    }
}
