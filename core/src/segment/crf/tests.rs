use super::*;
use alloc::vec;

fn params(iterations: u32) -> CrfParams {
    CrfParams {
        iterations,
        ..CrfParams::default()
    }
}

fn softmax(q: &[f32]) -> Vec<f32> {
    let max = q.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = q.iter().map(|v| (v - max).exp()).collect();
    let s: f32 = e.iter().sum();
    e.iter().map(|v| v / s).collect()
}

#[test]
fn one_iteration_on_two_nodes_matches_hand_computation() {
    let p = params(1);
    let centroids = [[0.0, 0.0, 0.0], [0.25, 0.0, 0.0]];
    let colours = [[0.5, 0.5, 0.5], [0.5, 0.5, 0.5]];
    let normals = [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]];
    // K = 2: each node lists itself (skipped) and the other node.
    let neighbours = [0, 1, 1, 0];
    let graph = CrfGraph {
        neighbours: &neighbours,
        centroids_m: &centroids,
        colours: &colours,
        normals: &normals,
    };
    let probs = [0.8, 0.2, 0.3, 0.7];
    let mut crf = Crf::new(p, 2, 2, 4).unwrap();
    let mut out = [0.0; 4];
    crf.refine(&graph, &probs, &mut out).unwrap();
    // d = 0.25 m: spatial exp(-0.5) = normal kernel; bilateral exp(-0.0625/0.5) (same colour).
    let ks = (-0.5f32).exp();
    let kb = (-0.125f32).exp();
    let e_other = 3.0 * ks / (1.0 + ks) + 5.0 * kb / (1.0 + kb) + 3.0 * ks / (1.0 + ks);
    let e_self = 3.0 / (1.0 + ks) + 5.0 / (1.0 + kb) + 3.0 / (1.0 + ks);
    let node = |i: usize, j: usize| -> Vec<f32> {
        let q: Vec<f32> = (0..2)
            .map(|l| probs[i * 2 + l].ln() + e_self * probs[i * 2 + l] + e_other * probs[j * 2 + l])
            .collect();
        softmax(&q)
    };
    let expected = [node(0, 1), node(1, 0)].concat();
    for (a, b) in out.iter().zip(&expected) {
        assert!((a - b).abs() < 1e-6, "{out:?} vs {expected:?}");
    }
}

#[test]
fn an_outlier_surrounded_by_one_label_is_relabelled() {
    // Node 0 says class 0 (0.6), its four close neighbours class 1 (0.9).
    let centroids = [
        [0.0, 0.0, 0.0],
        [0.1, 0.0, 0.0],
        [-0.1, 0.0, 0.0],
        [0.0, 0.1, 0.0],
        [0.0, -0.1, 0.0],
    ];
    let colours = [[0.2, 0.3, 0.4]; 5];
    let normals = [[0.0, 1.0, 0.0]; 5];
    let k = 4;
    let mut neighbours = vec![u32::MAX; 5 * k];
    neighbours[..4].copy_from_slice(&[1, 2, 3, 4]);
    for i in 1..5 {
        neighbours[i * k] = 0;
    }
    let mut probs = [0.1, 0.9].repeat(5);
    probs[0] = 0.6;
    probs[1] = 0.4;
    let graph = CrfGraph {
        neighbours: &neighbours,
        centroids_m: &centroids,
        colours: &colours,
        normals: &normals,
    };
    let mut crf = Crf::new(CrfParams::default(), k, 2, 5).unwrap();
    let mut out = vec![0.0; 10];
    crf.refine(&graph, &probs, &mut out).unwrap();
    assert!(out[1] > out[0], "node 0 stays {:?}", &out[..2]);
    assert!(out
        .chunks(2)
        .all(|q| q[1] > 0.5 && (q[0] + q[1] - 1.0).abs() < 1e-5));
    // Zero iterations return the input exactly.
    let mut crf0 = Crf::new(params(0), k, 2, 5).unwrap();
    crf0.refine(&graph, &probs, &mut out).unwrap();
    assert_eq!(out, probs);
}

#[test]
fn wrong_sizes_and_bad_params_are_typed_errors() {
    let mut crf = Crf::new(CrfParams::default(), 2, 3, 2).unwrap();
    let c = [[0.0; 3]; 2];
    let graph = CrfGraph {
        neighbours: &[1, 0, 0],
        centroids_m: &c,
        colours: &c,
        normals: &c,
    };
    let mut out = [0.0; 6];
    assert_eq!(
        crf.refine(&graph, &[0.5; 6], &mut out),
        Err(Error::BufferSize {
            buffer: "crf neighbours",
            expected: 4,
            actual: 3
        })
    );
    let big = [[0.0; 3]; 3];
    let graph = CrfGraph {
        neighbours: &[0; 6],
        centroids_m: &big,
        colours: &big,
        normals: &big,
    };
    let mut out = [0.0; 9];
    assert!(matches!(
        crf.refine(&graph, &[0.5; 9], &mut out),
        Err(Error::BatchTooLarge {
            batch: 3,
            capacity: 2
        })
    ));
    let bad = CrfParams {
        theta_colour: 0.0,
        ..CrfParams::default()
    };
    assert!(matches!(
        Crf::new(bad, 2, 3, 2),
        Err(Error::Weights(WeightsError::Malformed(_)))
    ));
    assert!(Crf::new(CrfParams::default(), MAX_NEIGHBOURS, 3, 2).is_ok());
    assert!(matches!(
        Crf::new(CrfParams::default(), MAX_NEIGHBOURS + 1, 3, 2),
        Err(Error::InvalidConfig(_))
    ));
}
