//! Training on synthetic samples: learning, agreement with the engine's forward, export round
//! trips, reproducibility and bad input.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::Command;
use svseg_core::model::samples::{SampleHeader, SampleWriter};
use svseg_core::model::{Architecture, LabelWeighting, Model, SamplesError, Workspace};
use svseg_weights::train::{label_distribution_accuracy, train, Dataset, Quiet, TrainOptions};
use svseg_weights::{convert_state_dict, read_tensors, ToolError};

const K: u32 = 4;
const M: u32 = 4;

/// Height (m), colour and normal of each class: learnable from geometry and colour alone.
const HEIGHT_M: [f32; 4] = [0.0, 0.7, 1.5, 2.4];
const COLOUR: [[f32; 3]; 4] = [
    [0.2, 0.2, 0.2],
    [0.8, 0.3, 0.2],
    [0.3, 0.7, 0.3],
    [0.9, 0.9, 0.9],
];
const NORMAL: [[f32; 3]; 4] = [
    [0.0, 0.0, 1.0],
    [1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, -1.0],
];

/// Writes `n` records whose label shows in height, colour and normal, with a noisy label
/// distribution (right class 55 % of the time, unlabelled 10 %) so that its argmax is a weak
/// baseline.
fn write_samples(path: &Path, n: usize, seed: u64, classes: u32) {
    let mut rng = StdRng::seed_from_u64(seed);
    let header = SampleHeader {
        k: K,
        classes,
        class_map_nyu40: (1..=classes as u8).collect(),
        label_weighting: LabelWeighting::FusionWeight,
    };
    let f = header.features();
    let file = std::fs::File::create(path).unwrap();
    let mut w = SampleWriter::new(std::io::BufWriter::new(file), header).unwrap();
    let noise = |rng: &mut StdRng, s: f32| rng.random_range(-s..s);
    for _ in 0..n {
        let y = rng.random_range(0..classes as usize);
        let p0 = [noise(&mut rng, 3.0), noise(&mut rng, 3.0), HEIGHT_M[y % 4]];
        let (mut d, mut x) = (vec![0.0f32; K as usize * 3], vec![0.0f32; K as usize * f]);
        for k in 0..K as usize {
            let c = if k == 0 || rng.random_bool(0.7) {
                y
            } else {
                rng.random_range(0..classes as usize)
            };
            if k > 0 {
                (0..3).for_each(|a| d[k * 3 + a] = noise(&mut rng, 0.3));
            }
            let row = &mut x[k * f..(k + 1) * f];
            for a in 0..3 {
                row[a] = p0[a] - d[k * 3 + a] + noise(&mut rng, 0.15);
                row[3 + a] = (COLOUR[c % 4][a] + noise(&mut rng, 0.15)).clamp(0.0, 1.0);
                row[6 + a] = NORMAL[c % 4][a] + noise(&mut rng, 0.2);
            }
            if rng.random_bool(0.9) {
                let peak = if rng.random_bool(0.55) {
                    c
                } else {
                    rng.random_range(0..classes as usize)
                };
                let dist = &mut row[9..];
                dist.iter_mut()
                    .for_each(|v| *v = rng.random_range(0.0..0.3));
                dist[peak] += 0.5;
                let sum: f32 = dist.iter().sum();
                dist.iter_mut().for_each(|v| *v /= sum);
            }
        }
        w.write(&d, &x, y as u16, rng.random_range(0.5..1.5))
            .unwrap();
    }
    w.finish().unwrap();
}

/// A narrow network of the paper's shape (fast enough for tests).
fn small_architecture() -> Architecture {
    let f = 9 + M;
    Architecture {
        k_neighbours: K,
        classes: M,
        weight_net_widths: vec![3, 8, 16],
        mlp_widths: vec![f * 16, 64, 32, M],
    }
}

fn trained_on(
    n: usize,
    epochs: usize,
) -> (tempfile::TempDir, Dataset, svseg_weights::train::Trained) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.svsmp");
    write_samples(&path, n, 11, M);
    let dataset = Dataset::load(&[path]).unwrap();
    let options = TrainOptions {
        epochs,
        seed: 5,
        ..TrainOptions::default()
    };
    let trained = train(&dataset, &small_architecture(), &options, &mut Quiet).unwrap();
    (dir, dataset, trained)
}

#[test]
fn a_small_run_lowers_the_loss_and_beats_the_label_argmax() {
    let (_dir, dataset, trained) = trained_on(1500, 3);
    let e = &trained.epochs;
    assert_eq!(e.len(), 3);
    assert_eq!(trained.validation.len(), 150);
    assert!(e[2].train_loss < 0.7 * e[0].train_loss, "{e:?}");
    let baseline = label_distribution_accuracy(&dataset, &trained.validation);
    let accuracy = e[2].validation_accuracy;
    eprintln!("validation accuracy {accuracy:.3}, label argmax {baseline:.3}, {e:?}");
    assert!(accuracy > baseline + 0.2, "{accuracy} vs {baseline}");
}

/// The engine's probabilities (`Model::forward` on the postcard file) for records `v`.
fn engine_probabilities(
    dataset: &Dataset,
    weights: &svseg_core::model::ModelWeights,
    v: &[usize],
) -> Vec<f32> {
    let model = Model::from_bytes(&weights.to_bytes().unwrap()).unwrap();
    let (nd, nx) = (
        dataset.header.displacement_len(),
        dataset.header.feature_len(),
    );
    let d: Vec<f32> = v
        .iter()
        .flat_map(|&i| dataset.displacements_m[i * nd..(i + 1) * nd].to_vec())
        .collect();
    let x: Vec<f32> = v
        .iter()
        .flat_map(|&i| dataset.features[i * nx..(i + 1) * nx].to_vec())
        .collect();
    let mut p = vec![0.0; v.len() * dataset.header.classes as usize];
    let mut ws = Workspace::new(&model, v.len()).unwrap();
    model.forward(&mut ws, &d, &x, &mut p).unwrap();
    p
}

#[test]
fn the_engine_forward_matches_the_trainer_on_validation_samples() {
    let (_dir, dataset, trained) = trained_on(400, 1);
    let v = &trained.validation;
    let engine = engine_probabilities(&dataset, &trained.weights, v);
    let trainer = trained.probabilities(&dataset, v).unwrap();
    let worst = engine
        .iter()
        .zip(&trainer)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    eprintln!(
        "max |engine − trainer| = {worst:e} over {} probabilities",
        engine.len()
    );
    assert!(worst < 1e-4, "{worst}");
}

#[test]
fn safetensors_export_converts_back_to_the_same_weights() {
    let (dir, _dataset, trained) = trained_on(200, 1);
    let path = dir.path().join("m.safetensors");
    svseg_weights::train::export::write_safetensors(&path, &trained.weights).unwrap();
    let converted = convert_state_dict(&read_tensors(&path).unwrap(), &Default::default()).unwrap();
    assert_eq!(converted, trained.weights);
}

#[test]
fn mismatched_samples_are_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.svsmp"), dir.path().join("b.svsmp"));
    write_samples(&a, 20, 1, M);
    write_samples(&b, 20, 2, 3);
    let err = Dataset::load(&[a.clone(), b.clone()]).unwrap_err();
    assert!(
        matches!(&err, ToolError::Samples { path, source: SamplesError::HeaderMismatch { what: "M", expected: 4, actual: 3 } } if *path == b),
        "{err}"
    );
    let bytes = std::fs::read(&a).unwrap();
    std::fs::write(&b, &bytes[..bytes.len() - 30]).unwrap();
    let err = Dataset::load(std::slice::from_ref(&b)).unwrap_err();
    assert!(
        matches!(
            err,
            ToolError::Samples {
                source: SamplesError::Truncated,
                ..
            }
        ),
        "{err}"
    );
    let dataset = Dataset::load(&[a]).unwrap();
    let wrong_k = Architecture::paper(K + 1, M);
    let err = train(&dataset, &wrong_k, &TrainOptions::default(), &mut Quiet).unwrap_err();
    assert!(
        matches!(
            err,
            ToolError::Samples {
                source: SamplesError::HeaderMismatch { what: "K", .. },
                ..
            }
        ),
        "{err}"
    );
}

fn cli(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_svseg-weights"))
        .args(args)
        .output()
        .unwrap()
}

fn fnv(bytes: &[u8]) -> u64 {
    svseg_core::model::format::fnv1a64(bytes)
}

#[test]
fn cli_training_on_one_thread_is_reproducible_and_checkpoints() {
    let dir = tempfile::tempdir().unwrap();
    let samples = dir.path().join("s.svsmp");
    write_samples(&samples, 240, 3, M);
    let run = |name: &str| -> (PathBuf, std::process::Output) {
        let out = dir.path().join(name);
        let ckpt = dir.path().join(format!("{name}.ckpt"));
        let args = [
            "train",
            "--samples",
            samples.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--epochs",
            "1",
            "--seed",
            "9",
            "--threads",
            "1",
            "--checkpoint-dir",
            ckpt.to_str().unwrap(),
        ];
        let output = cli(&args);
        (out, output)
    };
    let (a, out_a) = run("a.svw");
    assert!(
        out_a.status.success(),
        "{}",
        String::from_utf8_lossy(&out_a.stderr)
    );
    let (b, _) = run("b.svw");
    let (bytes_a, bytes_b) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(fnv(&bytes_a), fnv(&bytes_b));
    let checkpoint = std::fs::read(dir.path().join("a.svw.ckpt/epoch-01.svw")).unwrap();
    assert_eq!(checkpoint, bytes_a);
    let model = Model::from_bytes(&bytes_a).unwrap();
    assert_eq!(model.architecture(), &Architecture::paper(K, M));
    let stdout = String::from_utf8_lossy(&out_a.stdout);
    assert!(stdout.contains("validation accuracy"), "{stdout}");
}

#[test]
fn a_failed_training_leaves_the_existing_model_alone() {
    let dir = tempfile::tempdir().unwrap();
    let samples = dir.path().join("s.svsmp");
    write_samples(&samples, 30, 4, M);
    let bytes = std::fs::read(&samples).unwrap();
    std::fs::write(&samples, &bytes[..bytes.len() - 100]).unwrap();
    let out = dir.path().join("model.svw");
    std::fs::write(&out, b"previous model").unwrap();
    let result = cli(&[
        "train",
        "--samples",
        samples.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(result.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(
        stderr.contains("s.svsmp") && stderr.contains("truncated"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"previous model");
    let entries = std::fs::read_dir(dir.path()).unwrap().count();
    assert_eq!(entries, 2, "no temporary file is left behind");
}

#[test]
fn class_balancing_weights_rare_classes_by_inverse_square_root_frequency() {
    let mut set = Dataset {
        header: SampleHeader {
            k: 1,
            classes: 3,
            class_map_nyu40: vec![1, 2, 3],
            label_weighting: LabelWeighting::FusionWeight,
        },
        displacements_m: vec![0.0; 4 * 3],
        features: vec![0.0; 4 * 12],
        labels: vec![0, 0, 0, 1],
        weights: vec![1.0, 0.5, 1.0, 1.0],
    };
    let factors = set.balance_classes();
    // n = 4 records, 2 classes present: class 0 → √(4 / (2·3)), class 1 → √(4 / 2).
    assert!((factors[0] - (4.0f32 / 6.0).sqrt()).abs() < 1e-6);
    assert!((factors[1] - 2.0f32.sqrt()).abs() < 1e-6);
    assert_eq!(factors[2], 0.0);
    assert!((set.weights[1] - 0.5 * factors[0]).abs() < 1e-6);
    assert!((set.weights[3] - factors[1]).abs() < 1e-6);
}

#[test]
fn keep_best_returns_the_best_validation_epoch() {
    let (dir, dataset, _) = trained_on(600, 1);
    let options = TrainOptions {
        epochs: 3,
        seed: 5,
        keep_best: true,
        ..TrainOptions::default()
    };
    let best = train(&dataset, &small_architecture(), &options, &mut Quiet).unwrap();
    let top = best
        .epochs
        .iter()
        .map(|e| e.validation_accuracy)
        .fold(0.0, f64::max);
    let v = &best.validation;
    let p = engine_probabilities(&dataset, &best.weights, v);
    let m = dataset.header.classes as usize;
    let argmax = |row: &[f32]| (0..m).fold(0, |b, i| if row[i] > row[b] { i } else { b });
    let hits = p
        .chunks_exact(m)
        .zip(v)
        .filter(|(row, &i)| argmax(row) == usize::from(dataset.labels[i]))
        .count();
    let accuracy = hits as f64 / v.len() as f64;
    assert!(
        (accuracy - top).abs() < 1e-9,
        "{accuracy} vs best epoch {top}"
    );
    drop(dir);
}
