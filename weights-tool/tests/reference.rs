//! The Rust forward against the independent NumPy reference (`reference/numpy_forward.py`),
//! through both convert paths, and the convert → bytes → load → forward round trip.

use std::path::{Path, PathBuf};
use svseg_core::model::{Model, ModelWeights, Workspace};
use svseg_weights::{compare, convert_state_dict, read_tensors, read_vectors, ConvertOptions};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn converted(file: &str) -> ModelWeights {
    let map = read_tensors(&data(file)).unwrap();
    convert_state_dict(&map, &ConvertOptions::default()).unwrap()
}

#[test]
fn forward_matches_numpy_through_safetensors_and_npz() {
    let vectors = read_vectors(&data("small_vectors.npz")).unwrap();
    for file in ["small_state_dict.safetensors", "small_state_dict.npz"] {
        let model = Model::new(&converted(file)).unwrap();
        let cmp = compare(&model, &vectors, &data("small_vectors.npz")).unwrap();
        eprintln!("{file}: {cmp:?}");
        assert_eq!(cmp.rows, 48);
        assert!(cmp.max_relative_error <= 1e-4, "{file}: {cmp:?}");
        assert_eq!(cmp.argmax_mismatches, 0, "{file}");
    }
    // Same tensors in two containers: the converted weights are identical.
    let a = converted("small_state_dict.safetensors");
    assert_eq!(a, converted("small_state_dict.npz"));
    assert_eq!(a.architecture.mlp_widths, [29 * 64, 32, 32, 20]);
    assert_eq!(a.architecture.k_neighbours, 10);
    assert_eq!(a.class_map_nyu40[12..14], [14, 16]);
}

#[test]
fn convert_bytes_load_forward_round_trip_is_exact() {
    let weights = converted("small_state_dict.safetensors");
    let bytes = weights.to_bytes().unwrap();
    let loaded = ModelWeights::from_bytes(&bytes).unwrap();
    assert_eq!(loaded, weights);
    let vectors = read_vectors(&data("small_vectors.npz")).unwrap();
    let run = |model: &Model| {
        let mut ws = Workspace::new(model, 48).unwrap();
        let mut p = vec![0.0f32; 48 * 20];
        model
            .forward(&mut ws, &vectors.displacements, &vectors.features, &mut p)
            .unwrap();
        p
    };
    let direct = run(&Model::new(&weights).unwrap());
    let from_file = run(&Model::from_bytes(&bytes).unwrap());
    assert_eq!(
        direct.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        from_file.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
}

#[test]
fn missing_and_misshapen_tensors_name_file_and_tensor() {
    let path = data("small_state_dict.npz");
    let mut map = read_tensors(&path).unwrap();
    map.tensors.remove("mlp.1.bn.running_var");
    let err = convert_state_dict(&map, &ConvertOptions::default()).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("small_state_dict.npz") && msg.contains("mlp.1.bn.running_var"),
        "{msg}"
    );

    let mut map = read_tensors(&path).unwrap();
    map.tensors.get_mut("feature_std").unwrap().values.pop();
    let msg = convert_state_dict(&map, &ConvertOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("feature_std") && msg.contains("28 values, expected 29"),
        "{msg}"
    );
}
