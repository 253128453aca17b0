use super::*;

fn small() -> ModelWeights {
    let arch = Architecture {
        k_neighbours: 3,
        classes: 4,
        weight_net_widths: alloc::vec![3, 8, 5],
        mlp_widths: alloc::vec![13 * 5, 7, 4],
    };
    ModelWeights::seeded(arch, 11)
}

#[test]
fn bytes_round_trip_exactly() {
    let w = small();
    let bytes = w.to_bytes().unwrap();
    assert_eq!(&bytes[..8], b"SVSEGWTS");
    assert_eq!(bytes[8], 3, "version varint follows the magic");
    assert_eq!(ModelWeights::from_bytes(&bytes).unwrap(), w);
    assert_eq!(
        ModelWeights::read_header(&bytes).unwrap().0.architecture,
        w.architecture
    );
}

#[test]
fn f16_files_are_about_half_the_size_and_round_each_weight_to_half_precision() {
    let arch = Architecture::paper(10, 20);
    let w = ModelWeights::seeded(arch, 5);
    let (full, half) = (
        w.to_bytes().unwrap(),
        w.to_bytes_with(Precision::F16).unwrap(),
    );
    let ratio = half.len() as f64 / full.len() as f64;
    assert!((0.49..0.52).contains(&ratio), "size ratio {ratio}");
    let back = ModelWeights::from_bytes(&half).unwrap();
    assert_eq!(
        ModelWeights::read_header(&half).unwrap().0.precision,
        Precision::F16
    );
    assert_eq!(back.normalisation, w.normalisation);
    let pairs = back.layers.mlp.iter().zip(&w.layers.mlp);
    for (b, a) in pairs {
        assert_eq!(b.bias, a.bias);
        for (&x, &y) in b.weight.iter().zip(&a.weight) {
            // Half floats keep 11 significant bits: relative error ≤ 2^-11 (normal range).
            assert!((x - y).abs() <= y.abs() * 4.9e-4 + 6e-8, "{x} vs {y}");
        }
    }
}

#[test]
fn fnv1a64_known_values() {
    assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
    assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
}

#[test]
fn every_truncation_is_reported_as_truncated() {
    let bytes = small().to_bytes().unwrap();
    for cut in [0, 3, 8, 9, 20, bytes.len() / 2, bytes.len() - 1] {
        assert_eq!(
            ModelWeights::from_bytes(&bytes[..cut]),
            Err(WeightsError::Truncated),
            "cut at {cut}"
        );
    }
}

#[test]
fn corrupt_files_give_their_typed_errors() {
    let w = small();
    let bytes = w.to_bytes().unwrap();

    let mut magic = bytes.clone();
    magic[0] = b'X';
    assert_eq!(
        ModelWeights::from_bytes(&magic),
        Err(WeightsError::BadMagic)
    );
    assert_eq!(
        ModelWeights::from_bytes(b"PK\x03\x04"),
        Err(WeightsError::BadMagic)
    );

    let mut version = bytes.clone();
    version[8] = 1;
    assert_eq!(
        ModelWeights::from_bytes(&version),
        Err(WeightsError::UnsupportedVersion {
            found: 1,
            expected: 3
        })
    );

    let mut flipped = bytes.clone();
    let last = flipped.len() - 1;
    flipped[last] ^= 0x40;
    assert!(matches!(
        ModelWeights::from_bytes(&flipped),
        Err(WeightsError::BadChecksum { .. })
    ));

    let mut trailing = bytes.clone();
    trailing.push(0);
    assert!(matches!(
        ModelWeights::from_bytes(&trailing),
        Err(WeightsError::Malformed(_))
    ));

    let mut short_bias = w.clone();
    short_bias.layers.mlp[1].bias.pop();
    let bad = short_bias.encode_unchecked(Precision::F32).unwrap();
    assert_eq!(
        ModelWeights::from_bytes(&bad),
        Err(WeightsError::ShapeMismatch {
            what: "mlp",
            expected: 4,
            actual: 3
        })
    );
    assert_eq!(
        short_bias.to_bytes(),
        ModelWeights::from_bytes(&bad).map(|_| Vec::new())
    );

    let mut classes = w.clone();
    classes.class_map_nyu40.push(40);
    let bad = classes.encode_unchecked(Precision::F32).unwrap();
    assert_eq!(
        ModelWeights::from_bytes(&bad),
        Err(WeightsError::ShapeMismatch {
            what: "class_map_nyu40",
            expected: 4,
            actual: 5
        })
    );

    let mut std = w;
    std.normalisation.std[2] = 0.0;
    assert!(matches!(std.to_bytes(), Err(WeightsError::Malformed(_))));
}

#[test]
fn label_path_round_trips_and_version_2_files_load_as_the_papers_network() {
    use crate::model::label_path::{LabelPath, LabelWeighting};
    let mut w = small();
    w.label_path = LabelPath {
        weighting: LabelWeighting::FusionWeight,
        residual_alpha: 1.25,
    };
    let bytes = w.to_bytes().unwrap();
    assert_eq!(ModelWeights::from_bytes(&bytes).unwrap(), w);

    // A version 2 file: the same header fields in the same order, without the label path.
    let payload = postcard::to_allocvec(&w.layers).unwrap();
    let v2 = (
        2u32,
        &w.architecture,
        &w.class_map_nyu40,
        &w.normalisation,
        w.crf,
        payload.len() as u64,
        fnv1a64(&payload),
        Precision::F32,
    );
    let mut old = Vec::from(MAGIC);
    old.extend(postcard::to_allocvec(&v2).unwrap());
    old.extend(&payload);
    let read = ModelWeights::from_bytes(&old).unwrap();
    assert_eq!(read.label_path, LabelPath::default());
    assert_eq!(read.layers, w.layers);

    let mut bad = w.clone();
    bad.label_path.residual_alpha = -1.0;
    assert!(matches!(bad.to_bytes(), Err(WeightsError::Malformed(_))));
}
