//! The fuzz harness of the workspace (`tests/fuzz/`) for this crate's readers: safetensors
//! state dicts through `convert` and samples files through `Dataset::load`. Same mutations,
//! allocation cap, case bound and `SVSEG_FUZZ_ITERS` (inputs per parser, default 200); the long
//! run is `SVSEG_FUZZ_ITERS=100000 cargo test --release -p svseg-weights --test fuzz`.

use svseg_test_support::capped_alloc::{self as allocator, CappedAlloc};
use svseg_test_support::mutate;

#[global_allocator]
static ALLOC: CappedAlloc = CappedAlloc;

use allocator::{largest_request_of_this_thread, reset_this_thread, ALLOC_CAP};
use mutate::{case_strategy, Case, Repair};
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use std::path::Path;
use std::time::{Duration, Instant};
use svseg_core::model::samples::{SampleHeader, SampleWriter};
use svseg_core::model::{Architecture, ModelWeights};
use svseg_weights::train::export::write_safetensors;
use svseg_weights::train::Dataset;
use svseg_weights::{convert_state_dict, read_tensors, ConvertOptions};

/// Longest a single input may take before it counts as a hang.
const MAX_CASE: Duration = Duration::from_secs(1);

fn iterations() -> u32 {
    std::env::var("SVSEG_FUZZ_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(200)
}

/// Mutates the seed at `file` and hands the file to `read` (true when it was read in full).
fn fuzz(name: &str, file: &Path, read: impl Fn(&Path) -> bool) {
    let seed = std::fs::read(file).unwrap();
    assert!(
        read(file),
        "{name}: the unmutated seed must read without error"
    );
    let config = Config {
        cases: iterations(),
        failure_persistence: None,
        max_shrink_iters: 4000,
        ..Config::default()
    };
    let started = Instant::now();
    let result = TestRunner::new(config).run(&case_strategy(), |case: Case| {
        std::fs::write(file, mutate::apply(&seed, &case, &[], Repair::None)).unwrap();
        reset_this_thread();
        let t0 = Instant::now();
        let _ = read(file);
        let took = t0.elapsed();
        let largest = largest_request_of_this_thread();
        if largest > ALLOC_CAP {
            let message = format!("{name}: asked for {largest} bytes at once (cap {ALLOC_CAP})");
            return Err(TestCaseError::fail(message));
        }
        if took > MAX_CASE {
            return Err(TestCaseError::fail(format!("{name}: took {took:?}")));
        }
        Ok(())
    });
    eprintln!(
        "fuzz {name}: {} inputs in {:.1} s",
        iterations(),
        started.elapsed().as_secs_f64()
    );
    if let Err(e) = result {
        panic!("{name}: {e}");
    }
}

fn small_weights() -> ModelWeights {
    let arch = Architecture {
        k_neighbours: 3,
        classes: 4,
        weight_net_widths: vec![3, 8, 5],
        mlp_widths: vec![13 * 5, 7, 4],
    };
    ModelWeights::seeded(arch, 11)
}

#[test]
fn safetensors_convert() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    write_safetensors(&path, &small_weights()).unwrap();
    fuzz("safetensors_convert", &path, |p| {
        let map = read_tensors(p).map_err(|e| e.to_string());
        let weights = map.and_then(|m| {
            convert_state_dict(&m, &ConvertOptions::default()).map_err(|e| e.to_string())
        });
        weights.is_ok()
    });
}

#[test]
fn samples_load() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("samples.bin");
    let header = SampleHeader {
        k: 3,
        classes: 4,
        class_map_nyu40: vec![1, 2, 5, 39],
        label_weighting: Default::default(),
    };
    let (d_len, x_len) = (header.displacement_len(), header.feature_len());
    let mut writer = SampleWriter::new(Vec::new(), header).unwrap();
    for r in 0..3 {
        let d: Vec<f32> = (0..d_len)
            .map(|i| (i / 3 * (i + r)) as f32 * 0.01)
            .collect();
        let x: Vec<f32> = (0..x_len).map(|i| (i * r) as f32 * 0.1).collect();
        writer.write(&d, &x, r as u16, 1.0 + r as f32).unwrap();
    }
    std::fs::write(&path, writer.finish().unwrap()).unwrap();
    fuzz("samples_load", &path, |p| {
        let set = Dataset::load(&[p.to_path_buf()]).map_err(|e| e.to_string());
        set.is_ok()
    });
}
