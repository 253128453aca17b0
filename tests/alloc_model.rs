//! Model forward and CRF after load: zero heap allocations (counted by a global allocator, so
//! this binary holds only these tests, serialised by a mutex) and bit-identical results for 1
//! and 2 rayon threads, at the paper's sizes (K = 10, M = 20).

use svseg_core::model::{Architecture, Model, ModelWeights, Workspace};
use svseg_core::segment::crf::{Crf, CrfGraph, CrfParams};

use svseg_test_support::counting_alloc::{self, CountingAlloc};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;
use counting_alloc::{allocations, allocations_of_this_thread, counted_pool, serial};

const N: usize = 300;
const K: usize = 10;
const M: usize = 20;

/// Deterministic inputs: displacements, raw features, and a CRF graph on a line of nodes.
struct Inputs {
    displacements: Vec<f32>,
    features: Vec<f32>,
    neighbours: Vec<u32>,
    centroids: Vec<[f32; 3]>,
    colours: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
}

fn inputs() -> Inputs {
    let f = 9 + M;
    let wave = |i: usize, p: usize| ((i * p % 1009) as f32 / 1009.0) - 0.5;
    let centroids: Vec<[f32; 3]> = (0..N).map(|i| [i as f32 * 0.2, wave(i, 7), 0.0]).collect();
    let neighbours = (0..N)
        .flat_map(|i| (0..K).map(move |k| ((i + k + N - K / 2) % N) as u32))
        .collect();
    Inputs {
        displacements: (0..N * K * 3).map(|i| wave(i, 31) * 0.5).collect(),
        features: (0..N * K * f).map(|i| wave(i, 57) + 0.5).collect(),
        neighbours,
        colours: (0..N).map(|i| [wave(i, 3) + 0.5, 0.5, 0.2]).collect(),
        normals: (0..N).map(|_| [0.0, 1.0, 0.0]).collect(),
        centroids,
    }
}

/// Forward + CRF on a pool of `threads`; returns (allocations during the second run, output).
fn run(threads: usize, model: &Model, x: &Inputs) -> (usize, Vec<u32>) {
    let pool = counted_pool(threads);
    let mut ws = Workspace::new(model, N).unwrap();
    let mut crf = Crf::new(CrfParams::default(), K, M, N).unwrap();
    let (mut probs, mut smoothed) = (vec![0.0f32; N * M], vec![0.0f32; N * M]);
    let graph = CrfGraph {
        neighbours: &x.neighbours,
        centroids_m: &x.centroids,
        colours: &x.colours,
        normals: &x.normals,
    };
    let mut step = || {
        model
            .forward(&mut ws, &x.displacements, &x.features, &mut probs)
            .unwrap();
        crf.refine(&graph, &probs, &mut smoothed).unwrap();
    };
    pool.install(&mut step); // warm-up: rayon's own lazy state
    let before = allocations();
    pool.install(&mut step);
    let allocations = allocations() - before;
    let bits = probs.iter().chain(&smoothed).map(|v| v.to_bits()).collect();
    (allocations, bits)
}

#[test]
fn forward_and_crf_allocate_nothing_and_ignore_the_thread_count() {
    let _serial = serial();
    let model = Model::new(&ModelWeights::seeded(
        Architecture::paper(K as u32, M as u32),
        9,
    ))
    .unwrap();
    let x = inputs();
    let (alloc_1, out_1) = run(1, &model, &x);
    let (alloc_2, out_2) = run(2, &model, &x);
    assert_eq!((alloc_1, alloc_2), (0, 0), "allocations in forward + CRF");
    assert_eq!(out_1, out_2, "1 and 2 threads differ");
    // The CRF changed something (it is not a copy of the forward output).
    assert_ne!(out_1[..N * M], out_1[N * M..]);
}

#[test]
fn the_counter_sees_the_allocations_of_counted_threads_only() {
    let _serial = serial();
    let (before, before_here) = (allocations(), allocations_of_this_thread());
    let v: Vec<Vec<u8>> = (0..64)
        .map(|_| Vec::with_capacity(std::hint::black_box(16)))
        .collect();
    // Exactly the 65 allocations made here are this thread's; the process-wide counter saw
    // them too (and possibly a counted rayon worker's).
    assert_eq!(allocations_of_this_thread() - before_here, 65);
    assert!(allocations() - before >= 65, "{}", allocations() - before);
    drop(v);
    // A thread that is not counted: its 64 allocations are not seen (spawning it allocates a
    // few times on this, counted, thread).
    let before = allocations();
    let (made, seen_there) = std::thread::spawn(|| {
        let v: Vec<Vec<u8>> = (0..64)
            .map(|_| Vec::with_capacity(std::hint::black_box(16)))
            .collect();
        (v.len(), allocations_of_this_thread())
    })
    .join()
    .unwrap();
    assert_eq!((made, seen_there), (64, 0));
    assert!(allocations() - before < 64, "{}", allocations() - before);
    // The workers of a counted pool are counted.
    let pool = counted_pool(1);
    let before = allocations();
    let (v, seen_there) = pool.install(|| {
        let start = allocations_of_this_thread();
        let v: Vec<Vec<u8>> = (0..64)
            .map(|_| Vec::with_capacity(std::hint::black_box(16)))
            .collect();
        (v, allocations_of_this_thread() - start)
    });
    assert_eq!(seen_there, 65);
    assert!(allocations() - before >= 65, "{}", allocations() - before);
    drop(v);
}
